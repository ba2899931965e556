//! The symbolic Bellman backup shared by the MDP solver and QMDP:
//! `Q_a = R_a + gamma * sum_{x'} prod_i P_a(x_i' | ...) * V(x')`.

use add::{Add, AddResult};

use crate::model::Model;

/// `sum_{x'} prod_i P_a(x_i' | ...) * next(x')` for a function `next` of the
/// next-step variables (and possibly current ones). Only the CPTs of next-step
/// variables that `next` mentions, and transitively their synchronic parents, take
/// part (the others sum to 1); variables are eliminated one at a time by the fused
/// multiply-and-sum-out, from the bottom of the variable order up.
pub fn regress(model: &mut Model, action: usize, next: Add) -> AddResult<Add> {
    regress_with(model, &model.actions[action].cpts.clone(), next)
}

/// [`regress`] with explicit CPTs (one per state variable).
pub fn regress_with(model: &mut Model, cpts: &[Add], next: Add) -> AddResult<Add> {
    let next_vars = model.next_vars();
    crate::model::sum_over_next(&mut model.mgr, &[next], cpts, &next_vars)
}

/// `Q_a = R_a + gamma * regress(a, V')` where `v_next` is V over next-step
/// variables.
pub fn q_function(model: &mut Model, action: usize, v_next: Add, gamma: f64) -> AddResult<Add> {
    Ok(q_function_merging(model, action, v_next, gamma, 0.0)?.0)
}

/// Q-values closer than this (relative to the value scale) count as ties.
pub const TIE_TOLERANCE: f64 = 1e-12;

/// [`q_function`] that merges intermediate leaves of the regression within
/// `eps` ([`crate::model::sum_over_next_merging`]); with the sum of the changes
/// made, times `gamma` (the error of `Q_a` when the CPTs have no synchronic arcs).
pub fn q_function_merging(
    model: &mut Model,
    action: usize,
    v_next: Add,
    gamma: f64,
    eps: f64,
) -> AddResult<(Add, f64)> {
    let r = model.actions[action].reward;
    let next_vars = model.next_vars();
    let cpts = model.actions[action].cpts.clone();
    let (e, err) =
        crate::model::sum_over_next_merging(&mut model.mgr, &[v_next], &cpts, &next_vars, eps)?;
    let e = model.mgr.scale(e, gamma)?;
    Ok((model.mgr.plus(r, e)?, gamma * err))
}

/// One full backup: the new value `max_a Q_a` and the greedy policy (leaves are
/// action indices; ties go to the last-declared action, as in SPUDD). Q-values
/// within [`TIE_TOLERANCE`] times the value scale are ties, so that rounding
/// differences in the last bit do not decide between equally good actions.
pub fn bellman(model: &mut Model, v: Add, gamma: f64) -> AddResult<(Add, Add)> {
    let (v, p, _) = bellman_until(model, v, gamma, 0.0, &|| false)?.expect("never stopped");
    Ok((v, p))
}

/// [`bellman`] that checks `stop` before each action's Q-function and gives up
/// (returning `None`) when it says so, so that long backups can be interrupted.
/// With `eps > 0` the regressions merge intermediate leaves within `eps`
/// ([`q_function_merging`]); the third value is the largest error that caused
/// in a Q-function (so in the new value).
pub fn bellman_until(
    model: &mut Model,
    v: Add,
    gamma: f64,
    eps: f64,
    stop: &dyn Fn() -> bool,
) -> AddResult<Option<(Add, Add, f64)>> {
    let prime = model.prime_map();
    let vp = model.mgr.rename(v, &prime)?;
    let scale = model
        .mgr
        .leaf_max(v)?
        .abs()
        .max(model.mgr.leaf_min(v)?.abs())
        .max(1.0);
    let tie = TIE_TOLERANCE * scale;
    let mut best: Option<(Add, Add)> = None;
    let mut err = 0.0f64;
    for a in 0..model.actions.len() {
        if stop() {
            return Ok(None);
        }
        let (q, e) = q_function_merging(model, a, vp, gamma, eps)?;
        err = err.max(e);
        let m = &mut model.mgr;
        best = Some(match best {
            None => (q, m.constant(a as f64)?),
            Some((bv, bp)) => m.max_with_choice(bv, bp, q, a as f64, tie)?,
        });
    }
    let (v, p) = best.expect("a model has at least one action");
    Ok(Some((v, p, err)))
}
