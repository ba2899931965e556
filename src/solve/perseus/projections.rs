//! Back-projections of alpha vectors through each action and observation,
//! `g_ak(s, o) = sum_{s'} T_a(s'|s) O_a(o|s') alpha_k(s')`: computed once per
//! vector and action, as diagrams or (small models) dense tables, and what a
//! point backup asks of them (expectations at a belief, per observation).

use std::collections::hash_map::Entry;
use std::time::Instant;

use add::{Add, AddResult, Roots, Var};

use super::context::Ctx;
use super::profile::{timed, TIMERS};
use crate::model::Model;
use crate::solve::factored::FactoredBelief;
use crate::vectors::Vector;

/// Back-projections `g_ak(s, o)`, computed on demand and kept across iterations
/// for vectors that survive (keyed by action and vector diagram).
pub(crate) struct Projections {
    entries: Vec<Projection>,
    index: std::collections::HashMap<(usize, Add), usize>,
    /// The state then observation variables, when projections are computed as
    /// dense tables over them (`ctx.state_table`); empty otherwise.
    over: Vec<Var>,
    /// Per action, the dense tables of one vector set side by side
    /// ([`Projections::action_matrix`]), with that set's vectors.
    matrices: std::collections::HashMap<usize, (Vec<Add>, std::sync::Arc<Vec<f64>>)>,
    /// Compiled dense projections (see [`project_table`]).
    eliminators: Eliminators,
    /// The set's vectors as dense tables, for table backups ([`super::table_backup`]).
    pub(super) dense: super::table_backup::DenseSet,
    /// Vectors built by predictive backups against the set `built_for`
    /// ([`built`](Self::built)).
    built_for: Vec<Add>,
    built: std::collections::HashMap<BuiltKey, Vec<(Option<Add>, Vector)>>,
}

/// A predictive backup's action, IR choices and strategy tree
/// ([`super::predictive::Tree::skeleton`]).
pub(super) type BuiltKey = (usize, Vec<usize>, super::predictive::Skeleton);

/// Compiled dense projections by action and the support of the vectors
/// projected ([`compile_regression`]): functions of the model only, kept by a
/// worker thread across its jobs ([`Projections::keep_compiled`]).
pub(super) type Eliminators =
    std::collections::HashMap<(usize, Vec<bool>), Option<add::DenseEliminator>>;

thread_local! {
    /// The compiled dense projections a worker thread keeps between jobs (its
    /// replica of the model stays the same for the whole solve).
    static COMPILED: std::cell::RefCell<Eliminators> = Default::default();
}

/// One back-projection `g_a(alpha)` with its compiled frontier (built when first
/// needed; `Some(None)` when the diagram has no frontier below the state
/// variables).
struct Projection {
    action: usize,
    alpha: Add,
    /// The diagram (built from `table` when first needed).
    g: Option<Add>,
    plan: Option<Option<add::FrontierPlan>>,
    /// `g` as a dense table over the state and observation variables (states
    /// major), when `ctx.state_table` is set.
    table: Option<Vec<f64>>,
}

impl Roots for Projections {
    fn for_each_root(&mut self, f: &mut dyn FnMut(&mut Add)) {
        for e in &mut self.entries {
            f(&mut e.alpha);
            if let Some(g) = &mut e.g {
                f(g);
            }
            if let Some(Some(plan)) = &mut e.plan {
                plan.for_each_root(f);
            }
        }
        self.dense.for_each_root(f);
        self.built_for.iter_mut().for_each(&mut *f);
        for (ir, v) in self.built.values_mut().flatten() {
            if let Some(d) = ir {
                f(d);
            }
            f(&mut v.alpha);
            if let Some(s) = &mut v.strategy {
                f(s);
            }
        }
    }
}

impl Projections {
    /// The vector a predictive backup against `set` built for `key` with IR
    /// diagram `ir`, if one did (and [`keep`](Self::keep) kept it). The same
    /// key and diagram build the same vector (the same operations in the same
    /// order), so points whose backups choose the same action and strategy
    /// tree share one construction. (Exact strategies gain little: teresa
    /// `--horizon 10` would reuse 15,268 of 35,000 vectors, saving 0.17 s of
    /// 20 s, and infinite horizons build a vector only where no earlier one
    /// covers the point, so none repeats.)
    pub(super) fn reused(
        &mut self,
        set: &[Vector],
        key: &BuiltKey,
        ir: Option<Add>,
    ) -> Option<Vector> {
        if !self.built_for.iter().eq(set.iter().map(|v| &v.alpha)) {
            self.built.clear();
            self.built_for = set.iter().map(|v| v.alpha).collect();
        }
        let (_, v) = self.built.get(key)?.iter().find(|(d, _)| *d == ir)?;
        TIMERS.with(|x| x.borrow_mut().reused += 1);
        Some(v.clone())
    }

    /// Keeps `v`, built for `key` and `ir` against the set of the last
    /// [`reused`](Self::reused), for later backups.
    pub(super) fn keep(&mut self, key: BuiltKey, ir: Option<Add>, v: &Vector) {
        self.built.entry(key).or_default().push((ir, v.clone()));
    }

    /// Projections as diagrams, or (`dense`) as dense tables over the states and
    /// observations of `model` where they fit.
    pub(super) fn new(model: &Model, dense: bool) -> Self {
        let over = if dense {
            let mut v = model.current_vars();
            v.extend(model.observation_vars());
            v
        } else {
            Vec::new()
        };
        Projections {
            entries: Vec::new(),
            index: Default::default(),
            over,
            matrices: Default::default(),
            eliminators: Default::default(),
            dense: Default::default(),
            built_for: Vec::new(),
            built: Default::default(),
        }
    }

    /// `h(o) = E_b[g_a(alpha)(., o)]` as a linear combination of diagrams over the
    /// observation variables.
    pub(super) fn combination(
        &mut self,
        model: &mut Model,
        ctx: &Ctx,
        a: usize,
        alpha: Add,
        b: &FactoredBelief,
    ) -> AddResult<Vec<(Add, f64)>> {
        let i = self.planned(model, ctx, a, alpha)?;
        match &self.entries[i].plan {
            Some(Some(plan)) => Ok(plan.combination(b.weights())),
            _ => {
                let g = self.get(model, a, alpha)?;
                h_combination(model, ctx, g, b)
            }
        }
    }

    /// `E_b[g_a(alpha)(., o)]` for every joint observation `o` into `out`
    /// (row-major over the observation variables; `ctx.obs_table` entries), from
    /// the tabulated frontier.
    pub(super) fn table_combination(
        &mut self,
        model: &mut Model,
        ctx: &Ctx,
        a: usize,
        alpha: Add,
        b: &FactoredBelief,
        out: &mut [f64],
    ) -> AddResult<()> {
        let i = self.planned(model, ctx, a, alpha)?;
        if let Some(Some(plan)) = &self.entries[i].plan {
            return plan.expect_table(b.weights(), out);
        }
        out.fill(0.0);
        let g = self.get(model, a, alpha)?;
        for (f, w) in h_combination(model, ctx, g, b)? {
            for (o, t) in out.iter_mut().zip(model.mgr.to_dense(f, &ctx.obs)?) {
                *o += w * t;
            }
        }
        Ok(())
    }

    /// The dense tables of `g_a(alpha_k)` for the vectors of `set`, side by side:
    /// row `s` holds `g_a(alpha_k)(s, o)` at `k * j + o` (`j` joint
    /// observations). Kept while the set stays the same.
    pub(super) fn action_matrix(
        &mut self,
        model: &mut Model,
        a: usize,
        set: &[Vector],
        j: usize,
    ) -> AddResult<&[f64]> {
        let fresh = self
            .matrices
            .get(&a)
            .is_some_and(|(alphas, _)| alphas.iter().eq(set.iter().map(|v| &v.alpha)));
        if !fresh {
            let mut rows = Vec::with_capacity(set.len());
            for v in set {
                rows.push(self.tabled(model, a, v.alpha)?);
            }
            let kj = set.len() * j;
            let states = self.entries[rows[0]].table.as_ref().map_or(0, Vec::len) / j;
            let mut data = vec![0.0; states * kj];
            for (k, &i) in rows.iter().enumerate() {
                let t = self.entries[i].table.as_deref().expect("tabled");
                for (s, row) in t.chunks_exact(j).enumerate() {
                    data[s * kj + k * j..s * kj + (k + 1) * j].copy_from_slice(row);
                }
            }
            let alphas = set.iter().map(|v| v.alpha).collect();
            self.matrices.insert(a, (alphas, std::sync::Arc::new(data)));
        }
        Ok(&self.matrices[&a].1)
    }

    /// [`action_matrix`](Self::action_matrix), projected in batches where
    /// missing, shared (for the worker threads).
    pub(super) fn shared_matrix(
        &mut self,
        model: &mut Model,
        a: usize,
        set: &[Vector],
        j: usize,
    ) -> AddResult<std::sync::Arc<Vec<f64>>> {
        self.project_action(model, a, set)?;
        self.action_matrix(model, a, set, j)?;
        Ok(std::sync::Arc::clone(&self.matrices[&a].1))
    }

    /// Adds the [`action_matrix`](Self::action_matrix) of action `a` for
    /// `set`, computed elsewhere.
    pub(super) fn insert_matrix(&mut self, a: usize, set: &[Vector], m: std::sync::Arc<Vec<f64>>) {
        let alphas = set.iter().map(|v| v.alpha).collect();
        self.matrices.insert(a, (alphas, m));
    }

    /// `sum_o g_a(alpha_{choice[o]})(s, o)` as a dense table over the states,
    /// from the action matrix of `set` ([`action_matrix`](Self::action_matrix);
    /// summed over the observations in their order).
    pub(super) fn future_from_matrix(
        &mut self,
        model: &mut Model,
        a: usize,
        set: &[Vector],
        choice: &[usize],
    ) -> AddResult<Vec<f64>> {
        let j = choice.len();
        let kj = set.len() * j;
        let m = self.action_matrix(model, a, set, j)?;
        Ok(m.chunks_exact(kj.max(1))
            .map(|row| {
                let mut x = 0.0;
                for (o, &k) in choice.iter().enumerate() {
                    x += row[k * j + o];
                }
                x
            })
            .collect())
    }

    /// The entry of `g_a(alpha)` with its frontier plan (tabulated over the
    /// observations when `ctx.obs_table` is set).
    fn planned(&mut self, model: &mut Model, ctx: &Ctx, a: usize, alpha: Add) -> AddResult<usize> {
        let i = self.position(model, a, alpha)?;
        if self.entries[i].plan.is_none() {
            let g = self.get(model, a, alpha)?;
            let mut plan = model.mgr.frontier_plan(g, &ctx.cur)?;
            if let Some(p) = &mut plan {
                if ctx.obs_table > 0 {
                    p.tabulate(&model.mgr, &ctx.obs)?;
                }
            }
            self.entries[i].plan = Some(plan);
        }
        Ok(i)
    }

    /// The diagram `g_a(alpha)`.
    pub(super) fn get(&mut self, model: &mut Model, a: usize, alpha: Add) -> AddResult<Add> {
        let i = self.position(model, a, alpha)?;
        let e = &mut self.entries[i];
        if let Some(g) = e.g {
            return Ok(g);
        }
        let t = e.table.as_deref().expect("a projection or its table");
        let g = model.mgr.from_dense(&self.over, t)?;
        e.g = Some(g);
        Ok(g)
    }

    /// Projects, as dense tables and in batches (one per action and vector
    /// support, [`add::Manager::run_dense_batch`]), every vector of `set` not
    /// projected yet through every action. A no-op unless tabled.
    pub(super) fn project_batches(&mut self, model: &mut Model, set: &[Vector]) -> AddResult<()> {
        for a in 0..model.actions.len() {
            self.project_action(model, a, set)?;
        }
        Ok(())
    }

    /// [`project_batches`](Self::project_batches) through action `a` only.
    pub(super) fn project_action(
        &mut self,
        model: &mut Model,
        a: usize,
        set: &[Vector],
    ) -> AddResult<()> {
        if self.over.is_empty() {
            return Ok(());
        }
        let t = Instant::now();
        {
            // Missing vectors by the state variables they depend on.
            let mut groups: Vec<(SupportKey, Vec<Add>)> = Vec::new();
            for v in set {
                if self.index.contains_key(&(a, v.alpha))
                    || groups.iter().any(|(_, g)| g.contains(&v.alpha))
                {
                    continue;
                }
                let key = SupportKey::of(model, v.alpha)?;
                match groups.iter_mut().find(|(k, _)| k.mask == key.mask) {
                    Some((_, g)) => g.push(v.alpha),
                    None => groups.push((key, vec![v.alpha])),
                }
            }
            for (key, alphas) in groups {
                let mut tables = Vec::with_capacity(alphas.len());
                for &alpha in &alphas {
                    tables.push(model.mgr.to_dense(alpha, &key.cur)?);
                }
                let Some(e) = self.eliminator(model, a, &key)? else {
                    continue;
                };
                let refs: Vec<&[f64]> = tables.iter().map(Vec::as_slice).collect();
                let out = model.mgr.run_dense_batch(e, &refs)?;
                for (alpha, table) in alphas.into_iter().zip(out) {
                    TIMERS.with(|x| x.borrow_mut().projected += 1);
                    self.index.insert((a, alpha), self.entries.len());
                    self.entries.push(Projection {
                        action: a,
                        alpha,
                        g: None,
                        plan: None,
                        table: Some(table),
                    });
                }
            }
        }
        TIMERS.with(|x| x.borrow_mut().projections += t.elapsed().as_secs_f64());
        Ok(())
    }

    /// The compiled dense projection through action `a` of vectors with the
    /// support `key` ([`compile_regression`], once per action and support).
    fn eliminator(
        &mut self,
        model: &mut Model,
        a: usize,
        key: &SupportKey,
    ) -> AddResult<Option<&add::DenseEliminator>> {
        let e = match self.eliminators.entry((a, key.mask.clone())) {
            Entry::Occupied(o) => o.into_mut(),
            Entry::Vacant(v) => {
                let obs = model.actions[a].obs.clone();
                v.insert(compile_regression(model, a, &key.next, &obs, &self.over)?)
            }
        };
        Ok(e.as_ref())
    }

    /// `g_a(alpha)` as a dense table over the states and observations, not
    /// kept, computed on arrays without building diagrams (`None` when
    /// projections are not tabled or some table of the elimination would
    /// exceed [`add::DENSE_TABLE_LIMIT`] entries).
    pub(super) fn project_table(
        &mut self,
        model: &mut Model,
        a: usize,
        alpha: Add,
    ) -> AddResult<Option<Vec<f64>>> {
        if self.over.is_empty() {
            return Ok(None);
        }
        let key = SupportKey::of(model, alpha)?;
        let at = model.mgr.to_dense(alpha, &key.cur)?;
        match self.eliminator(model, a, &key)? {
            Some(e) => Ok(Some(model.mgr.run_dense(e, &at)?)),
            None => Ok(None),
        }
    }

    /// The entry of `g_a(alpha)` with its dense table (tabled projections only).
    pub(super) fn tabled(&mut self, model: &mut Model, a: usize, alpha: Add) -> AddResult<usize> {
        let i = self.position(model, a, alpha)?;
        let e = &mut self.entries[i];
        if e.table.is_none() {
            let g = e.g.expect("a projection or its table");
            e.table = Some(model.mgr.to_dense(g, &self.over)?);
        }
        Ok(i)
    }

    /// The entry of `g_a(alpha)`, projected if it is not there yet (as a dense
    /// table when the projections are tabled and it fits).
    pub(super) fn position(&mut self, model: &mut Model, a: usize, alpha: Add) -> AddResult<usize> {
        if let Some(&i) = self.index.get(&(a, alpha)) {
            return Ok(i);
        }
        let (g, table) = timed(
            |t| &mut t.projections,
            || -> AddResult<(Option<Add>, Option<Vec<f64>>)> {
                if let Some(t) = self.project_table(model, a, alpha)? {
                    return Ok((None, Some(t)));
                }
                Ok((Some(project(model, a, alpha)?), None))
            },
        )?;
        TIMERS.with(|x| x.borrow_mut().projected += 1);
        let i = self.entries.len();
        self.index.insert((a, alpha), i);
        self.entries.push(Projection {
            action: a,
            alpha,
            g,
            plan: None,
            table,
        });
        Ok(i)
    }

    /// Takes the compiled dense projections this thread kept (for a worker
    /// thread, whose model never changes during a solve).
    pub(super) fn reuse_compiled(&mut self) {
        COMPILED.with(|c| self.eliminators = std::mem::take(&mut *c.borrow_mut()));
    }

    /// Keeps this one's compiled dense projections for the thread's next
    /// [`reuse_compiled`](Self::reuse_compiled).
    pub(super) fn keep_compiled(&mut self) {
        COMPILED.with(|c| *c.borrow_mut() = std::mem::take(&mut self.eliminators));
    }

    /// Whether `g_a(alpha)` is there.
    pub(super) fn has(&self, a: usize, alpha: Add) -> bool {
        self.index.contains_key(&(a, alpha))
    }

    /// Adds `g = g_a(alpha)` computed elsewhere (on a worker thread).
    pub(super) fn insert(&mut self, a: usize, alpha: Add, g: Add) {
        TIMERS.with(|x| x.borrow_mut().projected += 1);
        self.index.insert((a, alpha), self.entries.len());
        self.entries.push(Projection {
            action: a,
            alpha,
            g: Some(g),
            plan: None,
            table: None,
        });
    }

    /// Forgets projections of vectors not in `keep`, and rebuilds the index (after
    /// a garbage collection renumbered the handles).
    pub(super) fn retain(&mut self, keep: &[Vector]) {
        let alive: std::collections::HashSet<Add> = keep.iter().map(|v| v.alpha).collect();
        self.entries.retain(|e| alive.contains(&e.alpha));
        self.index = self
            .entries
            .iter()
            .enumerate()
            .map(|(i, e)| ((e.action, e.alpha), i))
            .collect();
    }
}

/// `sum_{s'} prod_i T_a(s_i'|..) prod_j O_a(o_j|s', s) alpha(s')`, a function of
/// current state and observation variables.
pub(super) fn project(model: &mut Model, a: usize, alpha: Add) -> AddResult<Add> {
    let prime = model.prime_map();
    let ap = model.mgr.rename(alpha, &prime)?;
    let mut factors = vec![ap];
    factors.extend_from_slice(&model.actions[a].obs);
    let next = model.next_vars();
    let cpts = model.actions[a].cpts.clone();
    crate::model::sum_over_next(&mut model.mgr, &factors, &cpts, &next)
}

/// The state variables a vector depends on: as a mask over the state
/// variables (in declaration order), and their current and next variables.
struct SupportKey {
    mask: Vec<bool>,
    cur: Vec<Var>,
    next: Vec<Var>,
}

impl SupportKey {
    fn of(model: &mut Model, alpha: Add) -> AddResult<SupportKey> {
        let sup = model.mgr.support_mask(alpha)?;
        let mask: Vec<bool> = model
            .state_vars
            .iter()
            .map(|v| sup[v.var.index()])
            .collect();
        let (cur, next) = model
            .state_vars
            .iter()
            .filter(|v| sup[v.var.index()])
            .map(|v| (v.var, v.next))
            .unzip();
        Ok(SupportKey { mask, cur, next })
    }
}

/// The dense elimination of `sum_{s'} prod T_a * prod factors * input(next)`
/// through action `a`, for an input table over the next-state variables `next`
/// and fixed `factors` (the observation functions, for a back-projection), as a
/// table over `over`; `None` when it does not fit [`add::DENSE_TABLE_LIMIT`].
pub(super) fn compile_regression(
    model: &mut Model,
    a: usize,
    next: &[Var],
    factors: &[Add],
    over: &[Var],
) -> AddResult<Option<add::DenseEliminator>> {
    let mut sups = Vec::with_capacity(1 + factors.len());
    let mut mask = vec![false; model.mgr.var_count()];
    for v in next {
        mask[v.index()] = true;
    }
    sups.push(mask);
    for &f in factors {
        sups.push(model.mgr.support_mask(f)?);
    }
    let all_next = model.next_vars();
    let cpts = model.actions[a].cpts.clone();
    let Some((needed, order)) =
        crate::model::next_elimination(&mut model.mgr, sups, &cpts, &all_next)?
    else {
        return Ok(None);
    };
    let mut all = factors.to_vec();
    all.extend(needed.iter().map(|&i| cpts[i]));
    model
        .mgr
        .dense_eliminator(Some(next), &all, &order, Some(over), add::DENSE_TABLE_LIMIT)
}

/// `h(o) = E_b[g(., o)]` as a linear combination of diagrams over observation
/// variables (the weighted frontier of `g` below the state variables).
fn h_combination(
    model: &mut Model,
    ctx: &Ctx,
    g: Add,
    b: &FactoredBelief,
) -> AddResult<Vec<(Add, f64)>> {
    match model.mgr.weighted_frontier(g, &ctx.cur, b.weights())? {
        Some(c) => Ok(c),
        None => Ok(vec![(
            model.mgr.weighted_sum_out(g, &ctx.cur, b.weights())?,
            1.0,
        )]),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A vector over the current variables `vars` with distinct values.
    fn distinct(model: &mut Model, vars: &[Var], seed: f64) -> Add {
        let n: usize = vars.iter().map(|&v| model.mgr.arity(v)).product();
        let t: Vec<f64> = (0..n)
            .map(|i| (i as f64 * 0.71 + seed).sin() * 5.0)
            .collect();
        model.mgr.from_dense(vars, &t).unwrap()
    }

    /// Dense-table projections (single and batched) equal the diagram
    /// projections up to rounding, for vectors of full and partial support.
    fn tables_match_diagrams(path: &std::path::Path) {
        let mut model = Model::load(path).unwrap_or_else(|d| panic!("{}", d.render()));
        let cur = model.current_vars();
        let mut alphas = vec![
            distinct(&mut model, &cur, 0.3),
            distinct(&mut model, &cur, 1.9),
        ];
        alphas.push(distinct(&mut model, &cur[..1], 0.7));
        alphas.push(distinct(&mut model, &cur[cur.len() - 1..], 2.2));
        alphas.extend(model.actions.iter().map(|a| a.reward).collect::<Vec<_>>());
        let mut tabled = Projections::new(&model, true);
        let mut over = cur.clone();
        over.extend(model.observation_vars());
        let set: Vec<Vector> = alphas
            .iter()
            .map(|&alpha| Vector {
                alpha,
                action: 0,
                ir: Vec::new(),
                strategy: None,
            })
            .collect();
        let mut batched = Projections::new(&model, true);
        batched.project_batches(&mut model, &set).unwrap();
        let mut checked = 0;
        for a in 0..model.actions.len() {
            for &alpha in &alphas {
                let what = format!("{} action {a}", path.display());
                // On diagrams only (multiply_sum_out would go dense too).
                model.mgr.set_dense_range(0, 0);
                let g = project(&mut model, a, alpha).unwrap();
                model
                    .mgr
                    .set_dense_range(add::DENSE_TABLE_MIN, add::DENSE_TABLE_LIMIT);
                let want = model.mgr.to_dense(g, &over).unwrap();
                let got = tabled
                    .project_table(&mut model, a, alpha)
                    .unwrap()
                    .unwrap_or_else(|| panic!("{what}: fits a table"));
                assert_eq!(got.len(), want.len(), "{what}");
                for (x, y) in got.iter().zip(&want) {
                    assert!(
                        (x - y).abs() <= 1e-9 * y.abs().max(1.0),
                        "{what}: {x} vs {y}"
                    );
                }
                let i = batched.index[&(a, alpha)];
                let b = batched.entries[i].table.as_deref().expect("batched table");
                let bits = |v: &[f64]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
                assert_eq!(bits(b), bits(&got), "{what}: batched");
                checked += 1;
            }
        }
        assert_eq!(checked, model.actions.len() * alphas.len());
    }

    #[test]
    fn dense_projections_match_diagrams_on_patrol_ir() {
        tables_match_diagrams(std::path::Path::new(concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/spudd_models/patrol-ir.sp"
        )));
    }

    #[test]
    fn dense_projections_match_diagrams_on_coffee3po() {
        let p = std::path::Path::new(concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/../shared/models/symbolic-perseus/coffee/coffee3po.txt"
        ));
        if !p.exists() {
            println!("skipped: ../shared/models not found");
            return;
        }
        tables_match_diagrams(p);
    }

    /// Built vectors are kept per key and IR diagram against one set: the
    /// same pair is built once, another diagram or key builds again, a new
    /// set forgets them all, and a collection keeps them.
    #[test]
    fn built_vectors_are_reused_for_the_same_key_and_set() {
        let path = concat!(env!("CARGO_MANIFEST_DIR"), "/spudd_models/tiger.sp");
        let mut model = Model::load(std::path::Path::new(path)).unwrap();
        let cur = model.current_vars();
        let vector = |alpha| Vector {
            alpha,
            action: 0,
            ir: Vec::new(),
            strategy: None,
        };
        let a = distinct(&mut model, &cur, 0.3);
        let b = distinct(&mut model, &cur, 1.1);
        let mut proj = Projections::new(&model, false);
        let key = |k: usize| (0, Vec::new(), vec![(k, None)]);
        let mut builds = 0;
        // The vector kept for (key k, IR diagram ir) against `set`, or `out`
        // built.
        let mut get = |proj: &mut Projections, set: &[Vector], k, ir, out| {
            if let Some(v) = proj.reused(set, &key(k), ir) {
                return v.alpha;
            }
            builds += 1;
            proj.keep(key(k), ir, &vector(out));
            out
        };
        let set = vec![vector(a)];
        let one = model.mgr.one();
        assert_eq!(get(&mut proj, &set, 0, None, b), b);
        assert_eq!(get(&mut proj, &set, 0, None, a), b);
        assert_eq!(get(&mut proj, &set, 0, Some(one), a), a);
        assert_eq!(get(&mut proj, &set, 1, None, a), a);
        let mut kept = (set, vec![a, b]);
        model
            .gc(&mut (&mut proj, &mut kept.0, &mut kept.1))
            .unwrap();
        let (set, [a, b]) = (kept.0, [kept.1[0], kept.1[1]]);
        assert_eq!(get(&mut proj, &set, 0, None, a), b);
        let other = vec![vector(b)];
        assert_eq!(get(&mut proj, &other, 0, None, a), a);
        assert_eq!(builds, 4);
    }
}
