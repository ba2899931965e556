//! Information rewards (POMDP-IR): IR factors change only the reward, so each
//! factor's value is chosen on its own, at a belief or for the worst case.
//!
//! Ties go to the factor's *null* value (the one whose reward is the constant
//! 0, `Null` or `none` in the published models): a commit is chosen only when
//! its expected reward is above the null value's, that is above the threshold
//! `beta`, never at it (see [`prefer_null`]).

use add::{Add, AddResult, Manager};

use crate::model::{IrFactor, Model};
use crate::solve::factored::FactoredBelief;

/// Values within this fraction of a factor's largest reward magnitude count as
/// tied (the belief points' rounding: at the uniform belief of a commit with
/// `beta = 1/3`, the commit's expectation is a few `1e-17` from 0).
pub const IR_TIE: f64 = 1e-9;

/// The index of `f`'s null value: the first value whose reward is the constant 0.
pub fn null_value(mgr: &Manager, f: &IrFactor) -> AddResult<Option<usize>> {
    for (v, &r) in f.rewards.iter().enumerate() {
        if mgr.constant_value(r)? == Some(0.0) {
            return Ok(Some(v));
        }
    }
    Ok(None)
}

/// The value to choose among `scores` (one per value of `f`, larger is
/// better): the first largest, unless the null value is within [`IR_TIE`] of
/// it (relative to the factor's largest reward magnitude), then the null value.
pub fn prefer_null(mgr: &mut Manager, f: &IrFactor, scores: &[f64]) -> AddResult<usize> {
    let mut best = (0usize, f64::NEG_INFINITY);
    for (v, &e) in scores.iter().enumerate() {
        if e > best.1 {
            best = (v, e);
        }
    }
    if let Some(n) = null_value(mgr, f)? {
        let mut scale = 0.0f64;
        for &r in &f.rewards {
            scale = scale
                .max(mgr.leaf_min(r)?.abs())
                .max(mgr.leaf_max(r)?.abs());
        }
        if n != best.0 && scores[n] >= best.1 - IR_TIE * scale {
            return Ok(n);
        }
    }
    Ok(best.0)
}

/// IR choices at a belief: per factor the value of largest expected reward
/// (ties to the null value), with the sum of those expectations and the summed
/// reward diagram.
pub(super) fn best_ir(
    model: &mut Model,
    b: &FactoredBelief,
) -> AddResult<(Vec<usize>, f64, Option<Add>)> {
    let mut choice = Vec::with_capacity(model.ir_factors.len());
    let mut total = 0.0;
    let mut diagram: Option<Add> = None;
    for f in 0..model.ir_factors.len() {
        let rewards = model.ir_factors[f].rewards.clone();
        let mut scores = Vec::with_capacity(rewards.len());
        for &r in &rewards {
            scores.push(b.expect(model, r)?);
        }
        let best = prefer_null(&mut model.mgr, &model.ir_factors[f], &scores)?;
        choice.push(best);
        total += scores[best];
        let r = rewards[best];
        diagram = Some(match diagram {
            None => r,
            Some(d) => model.mgr.plus(d, r)?,
        });
    }
    Ok((choice, total, diagram))
}

/// Per IR factor the value of best worst case (largest minimum reward, ties to
/// the null value), the chosen reward diagrams, and the sum of their minima.
pub(super) fn worst_case_ir(model: &mut Model) -> AddResult<(Vec<usize>, Vec<Add>, f64)> {
    let mut choice = Vec::with_capacity(model.ir_factors.len());
    let mut chosen = Vec::with_capacity(model.ir_factors.len());
    let mut total = 0.0;
    for f in 0..model.ir_factors.len() {
        let rewards = model.ir_factors[f].rewards.clone();
        let mut scores = Vec::with_capacity(rewards.len());
        for &r in &rewards {
            scores.push(model.mgr.leaf_min(r)?);
        }
        let best = prefer_null(&mut model.mgr, &model.ir_factors[f], &scores)?;
        choice.push(best);
        chosen.push(rewards[best]);
        total += scores[best];
    }
    Ok((choice, chosen, total))
}
