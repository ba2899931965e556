//! Belief points by simulation from the initial belief (or from the model's
//! extra initial beliefs, `adjunct init...`, when it has some): episodes that
//! follow QMDP at a sampled true state or the current vectors, with random
//! exploration.

use add::{Add, AddResult};
use rand::rngs::StdRng;
use rand::Rng;

use super::compliance::allowed_actions;
use super::options::PerseusOptions;
use crate::model::Model;
use crate::solve::factored::{sample_state, sample_step, sampling_order, FactoredBelief};
use crate::solve::{unless_interrupted, Clock};
use crate::vectors::Vector;

/// Sampling episodes in a row without a new point that end the sampling.
const BARREN_EPISODES: usize = 200;

/// Best vector index at a belief and its value.
pub(super) fn best_at(
    model: &mut Model,
    b: &FactoredBelief,
    set: &[Vector],
) -> AddResult<(usize, f64)> {
    let mut best = (0usize, f64::NEG_INFINITY);
    for (k, v) in set.iter().enumerate() {
        let x = b.expect(model, v.alpha)?;
        if x > best.1 {
            best = (k, x);
        }
    }
    Ok(best)
}

/// [`best_at`] among the vectors whose action is in `allowed` (value `-inf`
/// when there is none).
fn best_allowed_at(
    model: &mut Model,
    b: &FactoredBelief,
    set: &[Vector],
    allowed: &[usize],
) -> AddResult<(usize, f64)> {
    let mut best = (0usize, f64::NEG_INFINITY);
    for (k, v) in set.iter().enumerate() {
        if !allowed.contains(&v.action) {
            continue;
        }
        let x = b.expect(model, v.alpha)?;
        if x > best.1 {
            best = (k, x);
        }
    }
    Ok(best)
}

/// Samples belief points by simulation from the initial belief, following the
/// model's action constraints.
#[allow(clippy::too_many_arguments)]
pub(super) fn sample_beliefs(
    model: &mut Model,
    rng: &mut StdRng,
    b0: &FactoredBelief,
    set: Option<&[Vector]>,
    qmdp: &[Add],
    opts: &PerseusOptions,
    episode_length: usize,
    clock: &Clock,
) -> AddResult<Vec<FactoredBelief>> {
    let mut points = vec![b0.clone()];
    // An interruption (time limit, Ctrl-C, node limit) ends the sampling with the
    // points so far; the caller sees the clock and stops.
    let orders = match unless_interrupted(
        (0..model.actions.len())
            .map(|a| sampling_order(model, a))
            .collect::<AddResult<Vec<_>>>(),
    )? {
        Some(o) => o,
        None => return Ok(points),
    };
    let na = model.actions.len();
    let far =
        |points: &[FactoredBelief], b: &FactoredBelief| points.iter().all(|p| p.distance(b) > 1e-3);
    // Extra initial beliefs (`adjunct init...`, e.g. one per known value of a
    // constant variable, where b0 leaves it uncertain): points of their own,
    // and episodes start from each of them in turn (b0 stays the first point).
    // Without them every episode starts from b0.
    let mut starts = Vec::with_capacity(model.extra_inits.len());
    for (_, f) in model.extra_inits.clone() {
        let Some(b) = unless_interrupted(FactoredBelief::from_joint(model, f))? else {
            return Ok(points);
        };
        if points.len() < opts.beliefs && far(&points, &b) {
            points.push(b.clone());
        }
        starts.push(b);
    }
    if starts.is_empty() {
        starts.push(b0.clone());
    }
    let mut episodes = 0;
    // Episodes in a row that found no new point (a model with few reachable
    // beliefs, like Tiger's, stops early).
    let mut barren = 0;
    while points.len() < opts.beliefs
        && episodes < 20 * opts.beliefs.max(1)
        && barren < BARREN_EPISODES
        && clock.interrupted().is_none()
    {
        episodes += 1;
        barren += 1;
        let found = points.len();
        let follow_qmdp = set.is_none() || rng.gen::<f64>() < opts.qmdp_episodes;
        let start = &starts[(episodes - 1) % starts.len()];
        let mut s = sample_state(rng, start);
        let mut b = start.clone();
        // The last action and observation: with action constraints, what may
        // follow them.
        let mut last: Option<(usize, Vec<usize>)> = None;
        for t in 0..episode_length {
            let allowed = allowed_actions(model, last.as_ref().map(|(a, o)| (*a, o.as_slice())));
            let a = if rng.gen::<f64>() < opts.explore {
                allowed[rng.gen_range(0..allowed.len())]
            } else if follow_qmdp {
                let pol = qmdp[t.min(qmdp.len() - 1)];
                let mut assign = vec![0usize; model.mgr.var_count()];
                for (i, sv) in model.state_vars.iter().enumerate() {
                    assign[sv.var.index()] = s[i];
                }
                let q = model.mgr.eval(pol, &assign)? as usize;
                if allowed.len() == na || allowed.contains(&q) {
                    q
                } else {
                    allowed[0]
                }
            } else {
                let set = set.expect("alpha policy");
                let best = if allowed.len() == na {
                    best_at(model, &b, set)
                } else {
                    best_allowed_at(model, &b, set, &allowed)
                };
                match unless_interrupted(best)? {
                    Some((k, x)) if x > f64::NEG_INFINITY => set[k].action,
                    Some(_) => allowed[0],
                    None => return Ok(points),
                }
            };
            let Some((s2, o)) = unless_interrupted(sample_step(model, rng, &s, a, &orders[a]))?
            else {
                return Ok(points);
            };
            let Some(next) = unless_interrupted(b.update(model, a, &o))? else {
                return Ok(points);
            };
            let Some((b2, _)) = next else {
                break;
            };
            if model.constraints.is_some() {
                last = Some((a, o.clone()));
            }
            if far(&points, &b2) {
                points.push(b2.clone());
            }
            if follow_qmdp && points.len() < opts.beliefs {
                let pure = FactoredBelief::point(model, &s2);
                if far(&points, &pure) {
                    points.push(pure);
                }
            }
            if points.len() >= opts.beliefs {
                break;
            }
            s = s2;
            b = b2;
        }
        if points.len() > found {
            barren = 0;
        }
    }
    Ok(points)
}
