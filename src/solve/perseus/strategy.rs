//! Exact observation strategies: for an action at a belief, the best vector of
//! the next set for every joint observation, on dense tables over the joint
//! observations (small models) or on diagrams over the observation variables.

use std::time::Instant;

use add::{Add, AddResult};

use super::compliance::mask_successor;
use super::context::Ctx;
use super::profile::{timed, TIMERS};
use super::projections::Projections;
use super::table_backup;
use crate::model::Model;
use crate::solve::factored::FactoredBelief;
use crate::vectors::Vector;

/// The best observation strategy for action `a` at `b` on dense tables over the
/// joint observations: `sum_o max_k E_b[g_ak(., o)]` and the argmax as a diagram
/// over the observation variables (the first vector on ties).
pub(super) fn table_strategy(
    model: &mut Model,
    ctx: &Ctx,
    a: usize,
    set: &[Vector],
    proj: &mut Projections,
    (b, joint): (&FactoredBelief, &mut Option<Vec<(usize, f64)>>),
) -> AddResult<(f64, Add)> {
    let j = ctx.obs_table;
    let t_c = Instant::now();
    let mut h = vec![0.0; set.len() * j];
    if ctx.state_table {
        let m = proj.action_matrix(model, a, set, j)?;
        let kj = h.len();
        for &(s, w) in joint.get_or_insert_with(|| b.joint_support()).iter() {
            for (x, &g) in h.iter_mut().zip(&m[s * kj..(s + 1) * kj]) {
                *x += w * g;
            }
        }
    } else {
        for (v, out) in set.iter().zip(h.chunks_exact_mut(j)) {
            proj.table_combination(model, ctx, a, v.alpha, b, out)?;
        }
    }
    TIMERS.with(|x| x.borrow_mut().combinations += t_c.elapsed().as_secs_f64());
    timed(
        |t| &mut t.strategy,
        || {
            let mut sum = 0.0;
            let mut choice = vec![0.0; j];
            for (o, c) in choice.iter_mut().enumerate() {
                let mut best = (0usize, f64::NEG_INFINITY);
                for k in 0..set.len() {
                    if let Some(t) = &ctx.allowed_obs {
                        if !t[a][set[k].action][o] {
                            continue;
                        }
                    }
                    let v = h[k * j + o];
                    if v > best.1 {
                        best = (k, v);
                    }
                }
                sum += best.1;
                *c = best.0 as f64;
            }
            Ok((sum, model.mgr.from_dense(&ctx.obs, &choice)?))
        },
    )
}

/// The best observation strategy for action `a` at `b` on diagrams:
/// `sum_o max_k E_b[g_ak(., o)]` and the argmax as a diagram over the
/// observation variables, by an observation decision tree that splits only
/// where the diagrams do ([`add::Manager::sum_of_max_combination`]).
pub(super) fn diagram_strategy(
    model: &mut Model,
    ctx: &Ctx,
    a: usize,
    set: &[Vector],
    proj: &mut Projections,
    b: &FactoredBelief,
) -> AddResult<(f64, Add)> {
    let t_c = Instant::now();
    let mut combos = Vec::with_capacity(set.len());
    for v in set {
        let c = proj.combination(model, ctx, a, v.alpha, b)?;
        combos.push(mask_successor(model, a, v.action, c)?);
    }
    TIMERS.with(|x| x.borrow_mut().combinations += t_c.elapsed().as_secs_f64());
    timed(
        |t| &mut t.strategy,
        || model.mgr.sum_of_max_combination(&combos, &ctx.obs),
    )
}

/// `b`'s nonzero joint probabilities, computed at most once per belief for
/// the searches that read them (by index, and as the flat tables' `u32`s).
pub(super) type JointSupport = (Option<Vec<(usize, f64)>>, Option<Vec<(u32, f64)>>);

/// The best observation strategy for action `a` at `b` by the search the
/// model's backups take: on the flat tables (table backups), on dense tables
/// over the joint observations, or on diagrams. `sum_o max_k E_b[g_ak(., o)]`
/// and the argmax as a diagram over the observation variables.
pub(super) fn exact_strategy(
    model: &mut Model,
    ctx: &Ctx,
    a: usize,
    set: &[Vector],
    proj: &mut Projections,
    b: &FactoredBelief,
    joint: &mut JointSupport,
) -> AddResult<(f64, Add)> {
    if ctx.tabled {
        table_backup::strategy(model, ctx, a, (set, &mut proj.dense), b, &mut joint.1)
    } else if ctx.obs_table > 0 {
        table_strategy(model, ctx, a, set, proj, (b, &mut joint.0))
    } else {
        diagram_strategy(model, ctx, a, set, proj, b)
    }
}
