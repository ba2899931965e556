//! The model of a small POMDP as sparse flat tables over joint states and
//! joint observations, for the dense upper bounds ([`super::upper`]).
//!
//! States and joint observations are numbered row-major over their variables
//! in declaration order (the first most significant), like
//! [`crate::solve::factored::FactoredBelief::joint_support`].

use add::{Add, AddError, AddResult, Var};

use crate::model::Model;

/// Diagram constructions the actions' `T * O` may take in all (about a
/// second), on models above [`DENSE_ENTRIES`], by default.
pub(super) const JOINT_BUILD_BUDGET: u64 = 1 << 22;

/// Models with at most this many dense entries `states^2 * observations`
/// per action were tabled densely before the tables were sparse: they build
/// their joints without a budget, as then, so they keep their tables.
const DENSE_ENTRIES: u128 = 1 << 22;

/// Most joint observations (FIB keeps one sum per observation and action).
const MAX_OBSERVATIONS: u128 = 1 << 16;

/// One action's transitions and observations: per state `s`, the successors
/// `s'` with `T(s'|s,a) > 0`, and per successor the joint observations `o`
/// with `O(o | s, s', a) > 0`.
pub(super) struct ActionTables {
    /// `next[s]`: `(s', T(s'|s,a))`, by ascending `s'`.
    pub(super) next: Vec<Vec<(u32, f64)>>,
    /// `obs[s]`: the `(o, O(o | s, s', a))` of every successor of `s` in
    /// turn, each successor's by ascending `o`; see [`Self::observations`].
    obs: Vec<Vec<(u32, f64)>>,
    /// `obs_at[s][k] .. obs_at[s][k + 1]`: the `k`-th successor's range of `obs[s]`.
    obs_at: Vec<Vec<u32>>,
    /// `R_a(s)`.
    pub(super) reward: Vec<f64>,
    /// The number of joint observations.
    observations_count: usize,
}

/// Most `(o, s')` cells of the dense scratch table of
/// [`ActionTables::posteriors`] (8 MB of sums); larger models sort their terms.
const MAX_SCRATCH_CELLS: usize = 1 << 20;

/// The per-thread scratch table of [`ActionTables::posteriors`]: every cell
/// is 0 and unflagged (`seen` false) between calls.
#[derive(Default)]
struct Scratch {
    sums: Vec<f64>,
    seen: Vec<bool>,
    touched: Vec<u32>,
}

thread_local! {
    static SCRATCH: std::cell::RefCell<Scratch> = std::cell::RefCell::new(Scratch::default());
}

impl ActionTables {
    /// The nonzero `(o, O(o | s, s', a))` of the `k`-th successor `s'` of `s`,
    /// by ascending `o`.
    #[inline]
    pub(super) fn observations(&self, s: usize, k: usize) -> &[(u32, f64)] {
        let at = &self.obs_at[s];
        &self.obs[s][at[k] as usize..at[k + 1] as usize]
    }

    /// The unnormalised posteriors of the sparse belief `b` after this action,
    /// `b^{o}(s') = sum_s b(s) T(s'|s) O(o|s,s')`, for every observation of
    /// positive probability: `(o, posterior)` by ascending `o`, each posterior
    /// sparse by ascending `s'`. Each entry sums its terms in the order of
    /// `b`, then of the successors (as a dense accumulation would).
    pub(super) fn posteriors(&self, b: &[(u32, f64)]) -> Vec<(u32, Vec<(u32, f64)>)> {
        let cells = self.observations_count * self.next.len();
        if cells <= MAX_SCRATCH_CELLS {
            SCRATCH.with(|scratch| self.posteriors_dense(b, &mut scratch.borrow_mut()))
        } else {
            self.posteriors_sorted(b)
        }
    }

    /// [`Self::posteriors`] by accumulating into a dense `(o, s')` scratch
    /// table and reading back only the cells touched (sorted: at most one per
    /// distinct pair, far fewer than the terms on dense models).
    fn posteriors_dense(
        &self,
        b: &[(u32, f64)],
        scratch: &mut Scratch,
    ) -> Vec<(u32, Vec<(u32, f64)>)> {
        let ns = self.next.len();
        let cells = self.observations_count * ns;
        if scratch.sums.len() < cells {
            scratch.sums.resize(cells, 0.0);
            scratch.seen.resize(cells, false);
        }
        let Scratch {
            sums,
            seen,
            touched,
        } = scratch;
        // Where the terms outnumber the cells several times (dense models:
        // the networks' 128 states have 256 terms each), accumulate without
        // tracking the cells touched and read them all back: the same sums in
        // the same order (a cell starts at 0, and `0 + x` is `x`), so the same
        // result. (At only twice, TagAvoid.pomdp's 20 iterations took 8%
        // longer.) Both ways leave every cell at 0.
        let terms: usize = b.iter().map(|&(s, _)| self.obs[s as usize].len()).sum();
        if 4 * cells <= terms {
            let sums = &mut sums[..cells];
            for &(s, p) in b {
                let s = s as usize;
                for (k, &(s2, q)) in self.next[s].iter().enumerate() {
                    let w = p * q;
                    for &(o, x) in self.observations(s, k) {
                        sums[o as usize * ns + s2 as usize] += w * x;
                    }
                }
            }
            let mut out: Vec<(u32, Vec<(u32, f64)>)> = Vec::new();
            for (o, row) in sums.chunks_exact_mut(ns).enumerate() {
                let mut post = Vec::new();
                for (s2, x) in row.iter_mut().enumerate() {
                    if *x > 0.0 {
                        post.push((s2 as u32, *x));
                    }
                    *x = 0.0;
                }
                if !post.is_empty() {
                    out.push((o as u32, post));
                }
            }
            return out;
        }
        touched.clear();
        for &(s, p) in b {
            let s = s as usize;
            for (k, &(s2, q)) in self.next[s].iter().enumerate() {
                let w = p * q;
                for &(o, x) in self.observations(s, k) {
                    let cell = o as usize * ns + s2 as usize;
                    if seen[cell] {
                        sums[cell] += w * x;
                    } else {
                        seen[cell] = true;
                        sums[cell] = w * x;
                        touched.push(cell as u32);
                    }
                }
            }
        }
        touched.sort_unstable();
        let mut out: Vec<(u32, Vec<(u32, f64)>)> = Vec::new();
        for &cell in touched.iter() {
            let cell = cell as usize;
            let x = std::mem::take(&mut sums[cell]);
            seen[cell] = false;
            if x <= 0.0 {
                continue;
            }
            let (o, s2) = ((cell / ns) as u32, (cell % ns) as u32);
            match out.last_mut() {
                Some((lo, post)) if *lo == o => post.push((s2, x)),
                _ => out.push((o, vec![(s2, x)])),
            }
        }
        out
    }

    /// [`Self::posteriors`] by sorting the terms (models whose `(o, s')`
    /// table is too large for a scratch table).
    fn posteriors_sorted(&self, b: &[(u32, f64)]) -> Vec<(u32, Vec<(u32, f64)>)> {
        let mut terms: Vec<(u32, u32, f64)> = Vec::new();
        for &(s, p) in b {
            let s = s as usize;
            for (k, &(s2, q)) in self.next[s].iter().enumerate() {
                let w = p * q;
                for &(o, x) in self.observations(s, k) {
                    terms.push((o, s2, w * x));
                }
            }
        }
        // Stable: equal (o, s') keep the order of their terms.
        terms.sort_by_key(|t| (t.0, t.1));
        let mut out: Vec<(u32, Vec<(u32, f64)>)> = Vec::new();
        for (o, s2, x) in terms {
            match out.last_mut() {
                Some((lo, post)) if *lo == o => match post.last_mut() {
                    Some((ls, acc)) if *ls == s2 => *acc += x,
                    _ => post.push((s2, x)),
                },
                _ => out.push((o, vec![(s2, x)])),
            }
        }
        for (_, post) in &mut out {
            post.retain(|e| e.1 > 0.0);
        }
        out.retain(|(_, post)| !post.is_empty());
        out
    }

    /// Nonzero observation entries in all.
    pub(super) fn entries(&self) -> usize {
        self.obs.iter().map(Vec::len).sum()
    }
}

/// Flat tables of a model.
pub(super) struct FlatTables {
    /// Number of joint states.
    pub(super) states: usize,
    /// Number of joint observations.
    pub(super) observations: usize,
    /// Per action.
    pub(super) actions: Vec<ActionTables>,
    /// `sum_f max_v r_fv(s)`: the information rewards a fully informed agent
    /// collects each step (zero without IR factors).
    pub(super) ir_max: Vec<f64>,
    /// `ir[f][v][s]`: information rewards.
    pub(super) ir: Vec<Vec<Vec<f64>>>,
}

impl FlatTables {
    /// The tables of `model`, or `None` when it has more than `max_states`
    /// joint states or some action's `T * O` has more than `max_entries`
    /// nonzero entries over (states, next states, observations).
    pub(super) fn build(
        model: &mut Model,
        max_states: u128,
        max_entries: usize,
        build_budget: u64,
    ) -> AddResult<Option<FlatTables>> {
        let states = model.state_count();
        let observations = model.joint_observation_count();
        if states > max_states
            || observations > MAX_OBSERVATIONS
            || states.saturating_mul(observations) > u32::MAX as u128
        {
            return Ok(None);
        }
        for a in 0..model.actions.len() {
            if Self::fewest_entries(model, a, states)? > max_entries as u128 {
                return Ok(None);
            }
        }
        let dense = states.saturating_mul(states).saturating_mul(observations) <= DENSE_ENTRIES;
        let limit = (!dense).then(|| model.mgr.built().saturating_add(build_budget));
        let (ns, no) = (states as usize, observations as usize);
        // Level order: cur0 next0 cur1 next1 ... obs0 obs1 ... (the usual
        // order of the diagrams), with the digit positions of each.
        let mut vars: Vec<Var> = Vec::new();
        let mut radix: Vec<usize> = Vec::new();
        for sv in &model.state_vars {
            vars.push(sv.var);
            vars.push(sv.next);
            radix.push(sv.values.len());
            radix.push(sv.values.len());
        }
        for ov in &model.obs_vars {
            vars.push(ov.var);
            radix.push(ov.values.len());
        }
        let nsv = model.state_vars.len();
        let cur = model.current_vars();
        let mut actions = Vec::with_capacity(model.actions.len());
        for a in 0..model.actions.len() {
            let act = model.actions[a].clone();
            let Some(joint) = Self::joint(model, &act.cpts, &act.obs, limit)? else {
                return Ok(None);
            };
            // Row-major over the level order: for one (s, s') pair, the
            // observation digits vary fastest, so its observations are
            // consecutive entries, and the successors of one s ascend.
            let Some(table) = model.mgr.to_sparse(joint, &vars, max_entries)? else {
                return Ok(None);
            };
            let mut next: Vec<Vec<(u32, f64)>> = vec![Vec::new(); ns];
            let mut obs: Vec<Vec<(u32, f64)>> = vec![Vec::new(); ns];
            let mut obs_at: Vec<Vec<u32>> = vec![vec![0]; ns];
            let mut digits = vec![0usize; radix.len()];
            for &(idx, p) in &table {
                let mut rest = idx;
                for (d, &r) in digits.iter_mut().zip(&radix).rev() {
                    *d = rest % r;
                    rest /= r;
                }
                let (mut s, mut s2, mut o) = (0usize, 0usize, 0usize);
                for i in 0..nsv {
                    s = s * radix[2 * i] + digits[2 * i];
                    s2 = s2 * radix[2 * i + 1] + digits[2 * i + 1];
                }
                for (j, d) in digits[2 * nsv..].iter().enumerate() {
                    o = o * radix[2 * nsv + j] + d;
                }
                if next[s].last().map(|e| e.0) != Some(s2 as u32) {
                    next[s].push((s2 as u32, 0.0));
                    obs_at[s].push(obs[s].len() as u32);
                }
                obs[s].push((o as u32, p));
                *obs_at[s].last_mut().expect("pushed") += 1;
            }
            // T(s'|s) = sum_o T O; O = T O / T.
            for s in 0..ns {
                for (k, e) in next[s].iter_mut().enumerate() {
                    let row = &mut obs[s][obs_at[s][k] as usize..obs_at[s][k + 1] as usize];
                    let t: f64 = row.iter().map(|x| x.1).sum();
                    e.1 = t;
                    if t > 0.0 {
                        row.iter_mut().for_each(|x| x.1 /= t);
                    }
                }
            }
            let reward = model.mgr.to_dense(act.reward, &cur)?;
            actions.push(ActionTables {
                next,
                obs,
                obs_at,
                reward,
                observations_count: no,
            });
        }
        let mut ir = Vec::with_capacity(model.ir_factors.len());
        let mut ir_max = vec![0.0; ns];
        for f in model.ir_factors.clone() {
            let mut rows = Vec::with_capacity(f.rewards.len());
            for &r in &f.rewards {
                rows.push(model.mgr.to_dense(r, &cur)?);
            }
            for (s, m) in ir_max.iter_mut().enumerate() {
                *m += rows.iter().map(|r| r[s]).fold(f64::NEG_INFINITY, f64::max);
            }
            ir.push(rows);
        }
        Ok(Some(FlatTables {
            states: ns,
            observations: no,
            actions,
            ir_max,
            ir,
        }))
    }

    /// A lower bound on the nonzero entries of action `a`'s `T * O` over
    /// (states, next states, observations), cheap beside building it: the
    /// `states` times, per factor (each state variable's CPT, each
    /// observation function), the fewest values of its variable with
    /// positive probability under any assignment of its parents (taking the
    /// factors in an order where parents come first, each multiplies the
    /// count of positive entries at least that much). IPPC sysadmin_1 (1024
    /// states, noisy observations of its 10 machines) is rejected this way
    /// at once, where building its joint ran to 65 million constructions
    /// (33 s) before failing.
    fn fewest_entries(model: &mut Model, a: usize, states: u128) -> AddResult<u128> {
        let act = &model.actions[a];
        let factors: Vec<(Add, Var)> = act
            .cpts
            .iter()
            .zip(&model.state_vars)
            .map(|(&f, sv)| (f, sv.next))
            .chain(
                act.obs
                    .iter()
                    .zip(&model.obs_vars)
                    .map(|(&f, ov)| (f, ov.var)),
            )
            .collect();
        let mut n = states;
        for (f, var) in factors {
            let positive = model
                .mgr
                .map_leaves(f, |x| if x > 0.0 { 1.0 } else { 0.0 })?;
            let values = model.mgr.sum_out(positive, &[var])?;
            let fewest = model.mgr.leaf_min(values)?.max(0.0);
            n = n.saturating_mul(fewest as u128);
        }
        Ok(n)
    }

    /// `prod T * prod O` of one action, or `None` once the manager's
    /// constructions pass `limit` or its node limit or memory run out (a
    /// model whose joint is that large has too many entries for the tables
    /// anyway: sysadmin with 10 machines and 2^10 observations passed the
    /// default node limit building it).
    fn joint(
        model: &mut Model,
        cpts: &[Add],
        obs: &[Add],
        limit: Option<u64>,
    ) -> AddResult<Option<Add>> {
        model.mgr.set_build_limit(limit);
        let joint = (|| {
            let mut joint = model.mgr.one();
            for &f in cpts.iter().chain(obs) {
                joint = model.mgr.times(joint, f)?;
            }
            Ok(joint)
        })();
        model.mgr.set_build_limit(None);
        match joint {
            Ok(j) => Ok(Some(j)),
            Err(
                AddError::BuildLimit { .. }
                | AddError::NodeLimit { .. }
                | AddError::OutOfMemory { .. },
            ) => Ok(None),
            Err(e) => Err(e),
        }
    }

    /// The mean number of (successor, observation) entries per state and
    /// action: what one state of a belief costs a posterior computation.
    pub(super) fn fan_out(&self) -> f64 {
        let entries: usize = self.actions.iter().map(ActionTables::entries).sum();
        entries as f64 / (self.states.max(1) * self.actions.len().max(1)) as f64
    }

    /// A diagram over current state variables as a dense vector over states.
    pub(super) fn dense(model: &Model, f: Add) -> AddResult<Vec<f64>> {
        model.mgr.to_dense(f, &model.current_vars())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::rngs::StdRng;
    use rand::{Rng, SeedableRng};

    /// A `.pomdp` model of `n` states whose every transition and observation
    /// has positive probability (as on dense models like the networks).
    fn dense_model(n: usize) -> String {
        let mut t = format!(
            "discount: 0.9\nvalues: reward\nstates: {n}\nactions: a b\nobservations: {n}\n"
        );
        let total = (n * (n + 1) / 2) as f64;
        // Each row is a permutation of 1..n over the total.
        let p = |x: usize| (1 + x % n) as f64 / total;
        for s in 0..n {
            for d in 0..n {
                let (pa, pb, po) = (p(s + d), p(s + 5 * d), p(s + d));
                t += &format!(
                    "T: a : {s} : {d} {pa}\nT: b : {s} : {d} {pb}\nO: * : {s} : {d} {po}\n"
                );
            }
        }
        t + "R: * : 0 : * : * 1.0\n"
    }

    /// The posteriors are the same, bit for bit, whichever way the scratch
    /// table is read (the cells touched, or all of them for beliefs with many
    /// terms) and by sorting the terms, over beliefs of every size in a
    /// random order (so each way follows the other on the same scratch).
    #[test]
    fn posteriors_agree_every_way() {
        let n = 6;
        let mut model = crate::model::flat::load("dense.pomdp", dense_model(n).as_bytes())
            .unwrap_or_else(|d| panic!("{}", d.render()));
        let tables = FlatTables::build(&mut model, 1 << 14, 1 << 22, 1 << 22)
            .unwrap()
            .unwrap();
        let mut rng = StdRng::seed_from_u64(11);
        let (mut few, mut many) = (0, 0);
        for _ in 0..400 {
            let size = rng.gen_range(1..=n);
            let mut states: Vec<u32> = (0..n as u32).collect();
            for i in 0..size {
                let j = rng.gen_range(i..n);
                states.swap(i, j);
            }
            let mut b: Vec<(u32, f64)> = states[..size]
                .iter()
                .map(|&s| (s, rng.gen_range(0.01..1.0)))
                .collect();
            b.sort_unstable_by_key(|e| e.0);
            for act in &tables.actions {
                let terms: usize = b.iter().map(|&(s, _)| act.obs[s as usize].len()).sum();
                if 4 * n * n <= terms {
                    many += 1;
                } else {
                    few += 1;
                }
                assert_eq!(act.posteriors(&b), act.posteriors_sorted(&b), "{b:?}");
            }
        }
        assert!(few > 50 && many > 50, "both ways ran: {few} {many}");
    }
}
