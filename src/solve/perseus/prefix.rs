//! A lower bound on the optimum of a finite-horizon solve cut short.
//!
//! When only the last `k` of `H` steps to go were backed up, the sets solved
//! hold plans for `k` steps; their value at `b0` bounds nothing about `H`
//! steps (the first `H - k` decisions are missing, and their rewards may be
//! negative). A plan for all `H` steps that costs no point backup: take one
//! action `a` at each of the first `H - k` decisions whatever is observed,
//! then follow a plan `alpha` of the `k`-step set. Its value is
//! `v_{H-k}` with `v_0 = alpha` and `v_j = R_a + gamma T_a v_{j-1}` (an MDP
//! backup of one function through one action, as the QMDP solve does), and
//! `max` over the actions tried is a lower bound on the `H`-step optimum.
//!
//! The plans tried are those of the `k`-step set's vector best at `b0`, for
//! each action in turn, within a budget of diagram constructions and, when the
//! solve has a time limit, of time (the point backups stop
//! [`PREFIX_TIME_SHARE`] of the limit early, at most [`PREFIX_MOST_TIME`], to
//! leave it), both shared equally by the actions. An action whose chain passes
//! its share gets the bound that needs no diagram:
//! `sum_j gamma^j min R_a + gamma^{H-k} min alpha`. So the number is always a
//! lower bound; how tight it is depends on how much an open-loop start loses.
//! It is not the value of the policy written, whose first decisions act as
//! QMDP does (the anytime floor): `simulate` measures that.

use std::sync::atomic::AtomicBool;
use std::sync::Arc;
use std::time::{Duration, Instant};

use add::{AddError, AddResult};

use crate::model::Model;
use crate::solve::backup::q_function;
use crate::vectors::{initial_value, Vector};

/// The share of a finite-horizon solve's time limit kept back for this bound
/// (the point backups stop that much earlier).
pub(super) const PREFIX_TIME_SHARE: f64 = 0.05;

/// The most time kept back for this bound.
pub(super) const PREFIX_MOST_TIME: Duration = Duration::from_secs(3);

/// Diagram constructions the chains may take in all, shared equally by the
/// actions (deterministic, unlike a time budget; a second or two here).
pub(super) const PREFIX_BUILD_BUDGET: u64 = 16_000_000;

/// The bound of the module's documentation for a solve with `extra`
/// unsolved first decisions and `solved` the set with the most steps to go.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PrefixBound {
    /// The lower bound on the optimum at `b0`.
    pub value: f64,
    /// The action repeated at the first decisions by the best plan.
    pub action: usize,
    /// How many first decisions repeat it.
    pub decisions: u32,
    /// Whether its value was computed exactly (else the reward-minimum bound).
    pub exact: bool,
}

/// Whether a cut finite-horizon solve of `model` gets this bound: not with
/// information rewards or action constraints, whose plans cannot simply
/// repeat an action.
pub(super) fn applies(model: &Model) -> bool {
    model.ir_factors.is_empty() && model.constraints.is_none()
}

/// The best open-loop-prefix plan's value at `b0` (see the module's
/// documentation) within `time` (if given) and [`PREFIX_BUILD_BUDGET`], and
/// until `stop` is set (a stop request, the memory cap);
/// `solved` must be non-empty and `extra` at least 1. The manager's interrupt
/// is cleared on return.
pub(super) fn prefix_bound(
    model: &mut Model,
    solved: &[Vector],
    extra: u32,
    gamma: f64,
    (time, stop): (Option<Duration>, Arc<AtomicBool>),
) -> AddResult<PrefixBound> {
    let end = time.map(|t| Instant::now() + t);
    // The plan best at b0 starts after the prefix.
    let mut start = &solved[0];
    let mut start_value = f64::NEG_INFINITY;
    for v in solved {
        let x = initial_value(model, std::slice::from_ref(v))?;
        if x > start_value {
            start = v;
            start_value = x;
        }
    }
    let alpha = start.alpha;
    let alpha_min = model.mgr.leaf_min(alpha)?;
    let prime = model.prime_map();
    let actions = model.actions.len();
    let share = PREFIX_BUILD_BUDGET / actions.max(1) as u64;
    let mut best: Option<PrefixBound> = None;
    for a in 0..actions {
        // This action's share of the time left.
        let deadline = end.map(|e| {
            let left = e.saturating_duration_since(Instant::now());
            Instant::now() + left / (actions - a) as u32
        });
        let chain = (|| -> AddResult<f64> {
            let limit = model.mgr.built().saturating_add(share);
            model.mgr.set_build_limit(Some(limit));
            model.mgr.set_interrupt(deadline, Some(stop.clone()));
            let mut v = alpha;
            for _ in 0..extra {
                let vp = model.mgr.rename(v, &prime)?;
                v = q_function(model, a, vp, gamma)?;
            }
            let plan = Vector {
                alpha: v,
                ..start.clone()
            };
            initial_value(model, std::slice::from_ref(&plan))
        })();
        model.mgr.set_build_limit(None);
        model.mgr.set_interrupt(None, None);
        let (value, exact) = match chain {
            Ok(x) => (x, true),
            // The node limit too: a solve stopped by it still writes its policy.
            Err(
                AddError::BuildLimit { .. } | AddError::NodeLimit { .. } | AddError::Interrupted,
            ) => {
                let r_min = model.mgr.leaf_min(model.actions[a].reward)?;
                let mut total = 0.0;
                let mut g = 1.0;
                for _ in 0..extra {
                    total += g * r_min;
                    g *= gamma;
                }
                (total + g * alpha_min, false)
            }
            Err(e) => return Err(e),
        };
        if best.is_none_or(|b| value > b.value) {
            best = Some(PrefixBound {
                value,
                action: a,
                decisions: extra,
                exact,
            });
        }
    }
    Ok(best.expect("a model has at least one action"))
}
