//! Belief points toward the initial belief by the bounds (as HSVI and SARSOP
//! explore): trials from `b0` that follow the action of largest upper-bound
//! Q-value (or, every other trial, the lower bound's policy) and the
//! observation of largest weighted gap `P(o | b, a) (U - L)(b^{a,o})`, until
//! the discounted gap is below the tolerance. The sawtooth bound backs up each
//! trial's beliefs, last first, so the next trial goes where the gap is left.
//!
//! Deterministic (no random choice; ties go to the first action and
//! observation). Only models with an upper bound over belief points (flat
//! tables), no action constraints and no information rewards explore (on
//! patrol-ir, trials lowered V(b0) of the snapshot solve from 4.453 to
//! 4.132), and of those the small ones (at most [`MAX_STATES`] states and
//! [`MAX_JOINT_OBSERVATIONS`] joint observations) and the sparse ones (at
//! most [`MAX_FAN_OUT`] successor-observation pairs per state and action).

use add::AddResult;

use super::upper::Sawtooth;
use crate::model::Model;
use crate::solve::factored::FactoredBelief;
use crate::solve::Clock;
use crate::vectors::Vector;

/// Most joint observations of a model of at most [`MAX_STATES`] states for
/// trials (larger models: see [`MAX_FAN_OUT`]).
pub(super) const MAX_JOINT_OBSERVATIONS: u128 = 64;

/// Most joint states for trials on any model: each step computes the upper
/// bound's Q-values (all actions, all successors), too slow above this for the
/// gain on densely connected models (measured, default options: cycle4 (16
/// states) V(b0) 43.6214 without, 43.6231 with a quarter of the points from
/// trials; cycle7 (128 states, 256 successor-observation pairs per state and
/// action) 61.297 in 3.8 s without, 61.395 in 6.0 s with).
pub(super) const MAX_STATES: u128 = 64;

/// Larger models explore when their flat tables have at most this many
/// (successor, observation) pairs per state and action on average
/// ([`FlatTables::fan_out`](super::flat_tables::FlatTables::fan_out)): a
/// trial step then costs about the belief's support times this, not states
/// squared (TagAvoid, 870 states, fan-out 2.1: V(b0) -7.371 without trials,
/// -6.579 with, in 27 s).
pub(super) const MAX_FAN_OUT: f64 = 8.0;

/// A round's trials add at most its belief count divided by this.
pub(super) const SHARE: usize = 4;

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
    let Some(st) = sawtooth else {
        return false;
    };
    let small = model.state_count() <= MAX_STATES
        && model.joint_observation_count() <= MAX_JOINT_OBSERVATIONS;
    model.constraints.is_none()
        && model.ir_factors.is_empty()
        && (small || st.tables().fan_out() <= MAX_FAN_OUT)
}

/// Runs trials from `b0` and returns the new points (each farther than `1e-3`
/// from `known` and from each other). The trials follow exact joint
/// posteriors (on the model's flat tables); a point is the product of the
/// marginals of one, and the posterior itself becomes a point of the sawtooth
/// bound.
#[allow(clippy::too_many_arguments)]
pub(super) fn explore(
    model: &mut Model,
    sawtooth: &mut Sawtooth,
    gamma: f64,
    set: &[Vector],
    known: &[FactoredBelief],
    limits: &Trials,
    clock: &Clock,
) -> AddResult<Vec<FactoredBelief>> {
    let cur = model.current_vars();
    let mut alphas = Vec::with_capacity(set.len());
    for v in set {
        alphas.push(model.mgr.to_dense(v.alpha, &cur)?);
    }
    let radix: Vec<usize> = model.state_vars.iter().map(|v| v.values.len()).collect();
    let lower = |b: &[(u32, f64)]| -> (usize, f64) {
        let mut best = (0, f64::NEG_INFINITY);
        for (k, al) in alphas.iter().enumerate() {
            let x: f64 = b.iter().map(|&(s, p)| p * al[s as usize]).sum();
            if x > best.1 {
                best = (k, x);
            }
        }
        best
    };
    let far =
        |points: &[FactoredBelief], b: &FactoredBelief| points.iter().all(|p| p.distance(b) > 1e-3);
    let b0: Vec<(u32, f64)> = model
        .mgr
        .to_dense(model.init, &cur)?
        .into_iter()
        .enumerate()
        .filter(|&(_, p)| p > 0.0)
        .map(|(s, p)| (s as u32, p))
        .collect();
    let mut added: Vec<FactoredBelief> = Vec::new();
    let mut barren = 0;
    let mut trial = 0usize;
    while added.len() < limits.points && barren < BARREN_TRIALS && clock.interrupted().is_none() {
        let by_upper = trial % 2 == 0 || set.is_empty();
        trial += 1;
        let before = added.len();
        let mut path: Vec<Vec<(u32, f64)>> = Vec::new();
        let mut b = b0.clone();
        let mut discount = 1.0;
        for _ in 0..limits.depth {
            let low = if set.is_empty() {
                f64::NEG_INFINITY
            } else {
                lower(&b).1
            };
            if discount * (sawtooth.value_of(&b) - low) <= limits.epsilon {
                break;
            }
            let action = if by_upper {
                argmax(&sawtooth.q_values_of(&b))
            } else {
                set[lower(&b).0].action
            };
            // Unnormalised posteriors per observation.
            let act = &sawtooth.tables().actions[action];
            let mut next: Option<(Vec<(u32, f64)>, f64)> = None;
            for (_, un) in act.posteriors(&b) {
                // Homogeneous bounds: P(o) (U - L)(b^{a,o}) at the unnormalised posterior.
                let l = if set.is_empty() { 0.0 } else { lower(&un).1 };
                let score = sawtooth.value_of(&un) - l;
                if next.as_ref().is_none_or(|(_, sc)| score > *sc) {
                    next = Some((un, score));
                }
            }
            let Some((un, _)) = next else {
                break;
            };
            let total: f64 = un.iter().map(|x| x.1).sum();
            let b2: Vec<(u32, f64)> = un.into_iter().map(|(s, p)| (s, p / total)).collect();
            let point = FactoredBelief::new(model, marginals(&b2, &radix));
            if far(known, &point) && far(&added, &point) && added.len() < limits.points {
                added.push(point);
                path.push(b2.clone());
            }
            b = b2;
            discount *= gamma;
        }
        let from = sawtooth.len();
        for p in path {
            sawtooth.add_joint(p);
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

/// The marginals of a sparse joint belief (row-major over the state
/// variables, the first most significant).
fn marginals(b: &[(u32, f64)], radix: &[usize]) -> Vec<Vec<f64>> {
    let mut out: Vec<Vec<f64>> = radix.iter().map(|&n| vec![0.0; n]).collect();
    for &(s, p) in b {
        let mut rest = s as usize;
        for (i, &n) in radix.iter().enumerate().rev() {
            out[i][rest % n] += p;
            rest /= n;
        }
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
