//! Point backups on sparse flat tables ([`FlatTables`]), for models too large
//! for dense back-projections whose transitions and observations are sparse
//! (TagAvoid: 870 states, about 2 successor-observation pairs per state and
//! action; RockSample_7_8: 12,545 states, 1.6). A backup at `b` computes the
//! unnormalised posteriors `b^{a,o}` of `b`'s support, every vector's value at
//! each, and the best vector per observation (an exact strategy, as
//! `--strategy-search exact` finds); the new vector
//! `R_a + IR + gamma sum_{s', o} T O alpha_sigma(o)(s')` is summed on the
//! tables and stored as a diagram (see [`applicable`] for the models that
//! use them). No back-projection diagram is built, so a
//! backup costs about `|b| * fan-out + sum_o |b^{a,o}| * |set|` per action
//! instead of diagram products over the joint state and its successor.

use add::{Add, AddResult, Roots};

use super::context::Ctx;
use super::flat_tables::{ActionTables, FlatTables};
use super::options::StrategySearch;
use crate::model::Model;
use crate::solve::factored::FactoredBelief;
use crate::vectors::Vector;

/// Most successor-observation pairs per state and action (on average) for
/// table backups; denser models keep diagram back-projections, which share
/// the factored structure (the networks: fan-out 188).
pub(super) const MAX_FAN_OUT: f64 = 8.0;

/// Whether `model`'s backups run on its flat tables by default: where the
/// automatic strategy search chose predictive strategies (`ctx.predictive`),
/// the model has flat tables (`ctx.sawtooth`) that are sparse, and neither
/// action constraints nor information rewards. On a model of one state
/// variable and one observation variable (a `.pomdp` file) the predictive
/// tree's beliefs are exact and it splits the observation fully: table
/// backups find the same vectors (TagAvoid.pomdp: byte-identical policies,
/// 3.4x faster). On factored models they find exact strategies at the
/// product-of-marginals points, which the trees approximate: with the points
/// of every round kept (the default on these models), measured with default
/// options and `--time-limit 60`, TagAvoid.pomdpx V(b0) -6.068 in 5.4 s
/// against -6.168 at the time limit, RockSample_7_8 20.507 in 53 s against
/// 18.846 at the time limit. (With fresh points each round, the trees did
/// better at 100 points: -6.242 against -6.971, 18.30 against 17.71.)
pub(super) fn applicable(model: &Model, ctx: &Ctx) -> bool {
    ctx.opts.strategy_search == StrategySearch::Auto
        && ctx.predictive
        && model.constraints.is_none()
        && model.ir_factors.is_empty()
        && ctx
            .sawtooth
            .as_ref()
            .is_some_and(|st| st.tables().fan_out() <= MAX_FAN_OUT)
}

/// The dense tables over the joint states of one vector set, kept while the
/// set stays the same.
#[derive(Default)]
pub(crate) struct DenseSet {
    alphas: Vec<Add>,
    tables: Vec<Vec<f64>>,
}

impl Roots for DenseSet {
    fn for_each_root(&mut self, f: &mut dyn FnMut(&mut Add)) {
        self.alphas.iter_mut().for_each(f);
    }
}

impl DenseSet {
    /// The tables of `set`'s vectors, in order.
    pub(super) fn of(&mut self, model: &Model, set: &[Vector]) -> AddResult<&[Vec<f64>]> {
        if !self.alphas.iter().eq(set.iter().map(|v| &v.alpha)) {
            let cur = model.current_vars();
            self.tables = set
                .iter()
                .map(|v| model.mgr.to_dense(v.alpha, &cur))
                .collect::<AddResult<_>>()?;
            self.alphas = set.iter().map(|v| v.alpha).collect();
        }
        Ok(&self.tables)
    }
}

/// The flat tables of a solve whose backups are tabled.
fn tables<'c>(ctx: &'c Ctx) -> &'c FlatTables {
    ctx.sawtooth
        .as_ref()
        .expect("table backups need the flat tables")
        .tables()
}

/// `sum_o max_k E_{b^{a,o}}[alpha_k]` for action `a` at the sparse joint
/// belief `joint`, and the best vector per joint observation (the first on
/// ties). Observations of probability zero at `b` get the vector best at the
/// successor belief before observing, `sum_o b^{a,o}` (their choice does not
/// change the value at `b`; this one generalises, as the predictive tree's
/// unsplit branches do, where vector 0 made the vector poor elsewhere).
fn best_per_observation(
    act: &ActionTables,
    joint: &[(u32, f64)],
    dense: &[Vec<f64>],
    observations: usize,
) -> (f64, Vec<usize>) {
    let posteriors = act.posteriors(joint);
    let first_best = |post: &[(u32, f64)]| {
        let mut best = (0usize, f64::NEG_INFINITY);
        for (k, alpha) in dense.iter().enumerate() {
            let v: f64 = post.iter().map(|&(s, p)| p * alpha[s as usize]).sum();
            if v > best.1 {
                best = (k, v);
            }
        }
        best
    };
    let mut choice = vec![usize::MAX; observations];
    let mut sum = 0.0;
    for (o, post) in &posteriors {
        let best = first_best(post);
        sum += best.1;
        choice[*o as usize] = best.0;
    }
    if posteriors.len() < observations {
        let mut before: Vec<(u32, f64)> = posteriors.into_iter().flat_map(|(_, p)| p).collect();
        before.sort_by_key(|e| e.0);
        before.dedup_by(|x, y| {
            let same = x.0 == y.0;
            if same {
                y.1 += x.1;
            }
            same
        });
        let fallback = first_best(&before).0;
        for c in &mut choice {
            if *c == usize::MAX {
                *c = fallback;
            }
        }
    }
    (sum, choice)
}

/// The best strategy of action `a` at `b` against `set`: its value
/// `sum_o max_k E_{b^{a,o}}[alpha_k]` and the choice as a diagram over the
/// observation variables. `joint` caches `b`'s sparse joint support.
pub(super) fn strategy(
    model: &mut Model,
    ctx: &Ctx,
    a: usize,
    (set, dense): (&[Vector], &mut DenseSet),
    b: &FactoredBelief,
    joint: &mut Option<Vec<(u32, f64)>>,
) -> AddResult<(f64, Add)> {
    let t = tables(ctx);
    let joint = joint.get_or_insert_with(|| {
        b.joint_support()
            .into_iter()
            .map(|(s, p)| (s as u32, p))
            .collect()
    });
    let d = dense.of(model, set)?;
    let (sum, choice) = best_per_observation(&t.actions[a], joint, d, t.observations);
    let choice: Vec<f64> = choice.into_iter().map(|k| k as f64).collect();
    Ok((sum, model.mgr.from_dense(&ctx.obs, &choice)?))
}

/// `sum_{s', o} T(s'|s,a) O(o|s,s',a) next(o)(s')` for every state `s`, each
/// sum in the order of the successors, then of their observations.
fn project(act: &ActionTables, next: impl Fn(usize) -> usize, dense: &[Vec<f64>]) -> Vec<f64> {
    (0..act.next.len())
        .map(|s| {
            let mut x = 0.0;
            for (k, &(s2, p)) in act.next[s].iter().enumerate() {
                for &(o, q) in act.observations(s, k) {
                    x += p * q * dense[next(o as usize)][s2 as usize];
                }
            }
            x
        })
        .collect()
}

/// The new vector `R_a + gamma * sum_{s', o} T O alpha_sigma(o) + IR` (the
/// sums of `finish_vector`, in its order) as a dense table over the states.
pub(super) fn vector_table(
    model: &mut Model,
    ctx: &Ctx,
    a: usize,
    (set, dense): (&[Vector], &mut DenseSet),
    sigma: Add,
    ir: Option<Add>,
) -> AddResult<Vec<f64>> {
    let t = tables(ctx);
    let choice: Vec<usize> = model
        .mgr
        .to_dense(sigma, &ctx.obs)?
        .into_iter()
        .map(|k| k as usize)
        .collect();
    let d = dense.of(model, set)?;
    let act = &t.actions[a];
    let future = project(act, |o| choice[o], d);
    let mut out: Vec<f64> = act
        .reward
        .iter()
        .zip(&future)
        .map(|(r, f)| r + ctx.gamma * f)
        .collect();
    if let Some(ir) = ir {
        for (x, y) in out.iter_mut().zip(model.mgr.to_dense(ir, &ctx.cur)?) {
            *x += y;
        }
    }
    Ok(out)
}

/// Per action `sum_{s', o} T_a O_a U(s')` with `U = max_k alpha_k` pointwise
/// (the lookahead bound of `prepare_backups`), as diagrams over the states.
pub(super) fn lookahead_bounds(
    model: &mut Model,
    ctx: &Ctx,
    (set, dense): (&[Vector], &mut DenseSet),
) -> AddResult<Vec<Add>> {
    let t = tables(ctx);
    let d = dense.of(model, set)?;
    let mut u = vec![f64::NEG_INFINITY; t.states];
    for alpha in d {
        for (x, &y) in u.iter_mut().zip(alpha) {
            *x = x.max(y);
        }
    }
    let u = [u];
    let mut out = Vec::with_capacity(t.actions.len());
    for act in &t.actions {
        let bound = project(act, |_| 0, &u);
        out.push(model.mgr.from_dense(&ctx.cur, &bound)?);
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::super::projections::project as project_diagram;
    use super::*;
    use rand::rngs::StdRng;
    use rand::{Rng, SeedableRng};

    /// A `.pomdp` corridor of `n` cells: moves that may slip, a sensor that
    /// reads the cell or a neighbour, a reward at the right end.
    fn corridor(n: usize) -> String {
        let mut t = format!(
            "discount: 0.95\nvalues: reward\nstates: {n}\nactions: left right stay\nobservations: {n}\n"
        );
        for s in 0..n {
            let (l, r) = (s.saturating_sub(1), (s + 1).min(n - 1));
            // At the ends, the mass of a move off the corridor stays put.
            let row = |t: &mut String, head: &str, to: &[(usize, f64)]| {
                let mut m = std::collections::BTreeMap::new();
                for &(x, p) in to {
                    *m.entry(x).or_insert(0.0) += p;
                }
                for (x, p) in m {
                    *t += &format!("{head} : {x} {p}\n");
                }
            };
            row(&mut t, &format!("T: left : {s}"), &[(l, 0.8), (s, 0.2)]);
            row(&mut t, &format!("T: right : {s}"), &[(r, 0.7), (s, 0.3)]);
            row(&mut t, &format!("T: stay : {s}"), &[(s, 1.0)]);
            row(
                &mut t,
                &format!("O: * : {s}"),
                &[(s, 0.6), (l, 0.2), (r, 0.2)],
            );
        }
        t += &format!("R: * : {} : * : * 1.0\n", n - 1);
        t
    }

    /// Strategies and vectors on the tables equal those from the diagram
    /// back-projections `g_ak(s, o)` up to rounding, at random sparse beliefs
    /// against random vectors; observations the belief cannot produce take the
    /// vector best before observing.
    #[test]
    fn table_backups_match_diagram_projections() {
        let text = corridor(12);
        let mut model = crate::model::flat::load("corridor.pomdp", text.as_bytes())
            .unwrap_or_else(|d| panic!("{}", d.render()));
        let tables = FlatTables::build(&mut model, 1 << 14, 1 << 22, 1 << 22)
            .unwrap()
            .unwrap();
        let (ns, no) = (tables.states, tables.observations);
        let cur = model.current_vars();
        let mut over = cur.clone();
        over.extend(model.observation_vars());
        let mut rng = StdRng::seed_from_u64(7);
        let dense: Vec<Vec<f64>> = (0..5)
            .map(|_| (0..ns).map(|_| rng.gen_range(-3.0..5.0)).collect())
            .collect();
        let mut checked_fallback = 0;
        for a in 0..model.actions.len() {
            // g[k][s * no + o]
            let g: Vec<Vec<f64>> = dense
                .iter()
                .map(|d| {
                    let alpha = model.mgr.from_dense(&cur, d).unwrap();
                    let p = project_diagram(&mut model, a, alpha).unwrap();
                    model.mgr.to_dense(p, &over).unwrap()
                })
                .collect();
            for trial in 0..20 {
                let mut joint: Vec<(u32, f64)> = Vec::new();
                let lo = rng.gen_range(0..ns - 3);
                for s in lo..lo + 1 + trial % 3 {
                    joint.push((s as u32, rng.gen_range(0.1..1.0)));
                }
                let total: f64 = joint.iter().map(|e| e.1).sum();
                joint.iter_mut().for_each(|e| e.1 /= total);
                let (sum, choice) = best_per_observation(&tables.actions[a], &joint, &dense, no);
                let mut want = 0.0;
                let mut before = vec![0.0; dense.len()];
                for o in 0..no {
                    let vals: Vec<f64> = g
                        .iter()
                        .map(|gk| {
                            joint
                                .iter()
                                .map(|&(s, p)| p * gk[s as usize * no + o])
                                .sum()
                        })
                        .collect();
                    for (b, v) in before.iter_mut().zip(&vals) {
                        *b += v;
                    }
                    let possible = joint.iter().any(|&(s, _)| {
                        tables.actions[a].next[s as usize]
                            .iter()
                            .enumerate()
                            .any(|(k, _)| {
                                tables.actions[a]
                                    .observations(s as usize, k)
                                    .iter()
                                    .any(|&(x, _)| x as usize == o)
                            })
                    });
                    if possible {
                        let best = vals.iter().cloned().fold(f64::NEG_INFINITY, f64::max);
                        want += best;
                        assert!((vals[choice[o]] - best).abs() < 1e-9, "a {a} o {o}");
                    }
                }
                assert!((sum - want).abs() < 1e-9, "a {a}: {sum} vs {want}");
                let top = before.iter().cloned().fold(f64::NEG_INFINITY, f64::max);
                for o in 0..no {
                    let possible = joint
                        .iter()
                        .any(|&(s, _)| g.iter().any(|gk| gk[s as usize * no + o] != 0.0));
                    if !possible {
                        assert!(
                            (before[choice[o]] - top).abs() < 1e-9,
                            "fallback a {a} o {o}"
                        );
                        checked_fallback += 1;
                    }
                }
                // The new vector's future part: sum_o g_{choice(o)}(s, o).
                let future = project_table(&tables.actions[a], &choice, &dense);
                for s in 0..ns {
                    let want: f64 = (0..no).map(|o| g[choice[o]][s * no + o]).sum();
                    assert!((future[s] - want).abs() < 1e-9, "a {a} s {s}");
                }
            }
        }
        assert!(checked_fallback > 0);
    }

    fn project_table(act: &ActionTables, choice: &[usize], dense: &[Vec<f64>]) -> Vec<f64> {
        project(act, |o| choice[o], dense)
    }
}
