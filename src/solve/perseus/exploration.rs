//! Belief points toward the initial belief by the bounds (as HSVI and SARSOP
//! explore): trials from `b0` that follow the action of largest upper-bound
//! Q-value (or, every other trial, the lower bound's policy) and the
//! observation of largest weighted gap `P(o | b, a) (U - L)(b^{a,o})`, until
//! the discounted gap is below the tolerance. The sawtooth bound backs up each
//! trial's beliefs, last first, so the next trial goes where the gap is left.
//!
//! Deterministic (no random choice; ties go to the first action and
//! observation). Only models with an upper bound over belief points (flat
//! tables), at most [`MAX_JOINT_OBSERVATIONS`] joint observations and no action
//! constraints explore.

use add::AddResult;

use super::sampling::best_at;
use super::upper::Sawtooth;
use crate::model::Model;
use crate::solve::factored::FactoredBelief;
use crate::solve::{unless_interrupted, Clock};
use crate::vectors::Vector;

/// Most joint observations for which trials enumerate them at every step.
pub(super) const MAX_JOINT_OBSERVATIONS: u128 = 64;

/// Trials in a row that add no point end an exploration.
const BARREN_TRIALS: usize = 4;

/// What an exploration may add and how deep a trial goes.
pub(super) struct Trials {
    /// Most new points.
    pub(super) points: usize,
    /// Most steps of a trial.
    pub(super) depth: usize,
    /// A trial ends where the discounted gap `gamma^t (U - L)(b)` is below this.
    pub(super) epsilon: f64,
}

/// Whether the model can be explored (see the module's documentation).
pub(super) fn applicable(model: &Model, sawtooth: Option<&Sawtooth>) -> bool {
    sawtooth.is_some()
        && model.constraints.is_none()
        && model.joint_observation_count() <= MAX_JOINT_OBSERVATIONS
}

/// Runs trials from `b0` and returns the new points (each farther than `1e-3`
/// from `known` and from each other), adding them to the sawtooth bound.
#[allow(clippy::too_many_arguments)]
pub(super) fn explore(
    model: &mut Model,
    sawtooth: &mut Sawtooth,
    gamma: f64,
    set: &[Vector],
    b0: &FactoredBelief,
    known: &[FactoredBelief],
    limits: &Trials,
    clock: &Clock,
) -> AddResult<Vec<FactoredBelief>> {
    let observations = joint_observations(model);
    let far = |points: &[FactoredBelief], b: &FactoredBelief| {
        points.iter().all(|p| p.distance(b) > 1e-3)
    };
    let mut added: Vec<FactoredBelief> = Vec::new();
    let mut barren = 0;
    let mut trial = 0usize;
    while added.len() < limits.points && barren < BARREN_TRIALS && clock.interrupted().is_none()
    {
        let by_upper = trial % 2 == 0;
        trial += 1;
        let before = added.len();
        let from = sawtooth.len();
        let mut b = b0.clone();
        let mut discount = 1.0;
        for _ in 0..limits.depth {
            let Some((_, low)) = unless_interrupted(best_at(model, &b, set))? else {
                return Ok(added);
            };
            if discount * (sawtooth.value_at(&b) - low) <= limits.epsilon {
                break;
            }
            let q = sawtooth.q_values_at(&b);
            let action = if by_upper || set.is_empty() {
                argmax(&q)
            } else {
                let Some((k, _)) = unless_interrupted(best_at(model, &b, set))? else {
                    return Ok(added);
                };
                set[k].action
            };
            let mut next: Option<(FactoredBelief, f64)> = None;
            for o in &observations {
                let Some(u) = unless_interrupted(b.update(model, action, o))? else {
                    return Ok(added);
                };
                let Some((b2, p)) = u else {
                    continue;
                };
                let Some((_, l2)) = unless_interrupted(best_at(model, &b2, set))? else {
                    return Ok(added);
                };
                let score = p * (sawtooth.value_at(&b2) - l2);
                if next.as_ref().is_none_or(|(_, s)| score > *s) {
                    next = Some((b2, score));
                }
            }
            let Some((b2, _)) = next else {
                break;
            };
            if far(known, &b2) && far(&added, &b2) && added.len() < limits.points {
                sawtooth.add_points(std::slice::from_ref(&b2));
                added.push(b2.clone());
            }
            b = b2;
            discount *= gamma;
        }
        sawtooth.refine_from(from);
        if added.len() == before {
            barren += 1;
        } else {
            barren = 0;
        }
    }
    Ok(added)
}

/// Every joint observation (a value per observation variable), the last
/// variable fastest.
fn joint_observations(model: &Model) -> Vec<Vec<usize>> {
    let mut out = vec![Vec::new()];
    for v in &model.obs_vars {
        let n = v.values.len();
        out = out
            .into_iter()
            .flat_map(|o| {
                (0..n).map(move |j| {
                    let mut o = o.clone();
                    o.push(j);
                    o
                })
            })
            .collect();
    }
    out
}

/// The first index of the largest value.
fn argmax(q: &[f64]) -> usize {
    let mut best = 0;
    for (i, &x) in q.iter().enumerate() {
        if x > q[best] {
            best = i;
        }
    }
    best
}
