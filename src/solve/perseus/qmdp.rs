//! The QMDP bound: the value of the fully observable MDP. Its policies guide
//! belief sampling, (infinite horizons) its Q-functions bound every action's
//! Q-value from above, so backups skip actions that cannot win, and its value
//! at the initial belief is an upper bound on the POMDP's. With information
//! rewards, the fully informed agent collects the best of each IR factor at
//! every state (`IRmax(s) = sum_f max_v r_fv(s)`), added to every reward.

use add::{Add, AddError, AddResult};

use crate::model::Model;
use crate::solve::backup::q_function;
use crate::solve::dense_backup::BackupMode;
use crate::solve::mdp::{self, MdpOptions, MdpSolution};
use crate::solve::{Limits, SolveError, StopReason};

/// QMDP's tolerance relative to the solve's.
const QMDP_TOLERANCE_FACTOR: f64 = 100.0;

/// What a solve takes from the fully observable MDP.
pub(super) struct Qmdp {
    /// The MDP's policy diagrams (leaves: action indices), one per decision
    /// step (one for an infinite horizon).
    pub(super) policies: Vec<Add>,
    /// The smallest and largest MDP value (scales the merge tolerance).
    pub(super) value_range: (f64, f64),
    /// Per action an upper bound on its Q-value, future IR rewards included
    /// (infinite horizons whose MDP solve converged; else empty).
    pub(super) q: Vec<Add>,
    /// An upper bound on the POMDP's optimal value at the initial belief
    /// (`E_b0[max_a q_a]`, or the finite horizon's first value), when the MDP
    /// solve finished.
    pub(super) upper_at_b0: Option<f64>,
    /// A finite horizon whose MDP solve was cut after `k` steps to go: an
    /// upper bound at the initial belief all the same ([`cut_upper`]).
    pub(super) upper_cut: Option<f64>,
    /// Finite horizons: every action's Q-function of each decision step
    /// (`None` where the MDP solve dropped them or did not get that far), for
    /// the anytime floor ([`super::floor`]); empty for infinite horizons.
    pub(super) q_by_step: Vec<Option<Vec<Add>>>,
}

/// The share of a finite-horizon solve's time limit the MDP solve may take: the
/// rest is the point backups' (IPPC traffic's MDP does not finish in 60 s).
/// Only recon_3, sysadmin_3 and traffic of the IPPC POMDP instances reach it
/// (the others' MDP solves take at most 7 s); on recon_3, half of 60 s left
/// time for 8 point-backup steps, a quarter for 13.
const FINITE_QMDP_TIME_SHARE: f64 = 0.25;

/// Solves the model's MDP for [`Qmdp`] (within the solve's time limit and
/// memory cap; a stop request stops it too).
pub(super) fn qmdp_bound(
    model: &mut Model,
    gamma: f64,
    horizon: Option<u32>,
    tol: f64,
    threads: usize,
    limits: &Limits,
) -> Result<Qmdp, SolveError> {
    // The iteration limit is Perseus's, not the MDP's; a finite horizon's MDP
    // gets a share of the time.
    let limits = &Limits {
        max_iterations: None,
        time_limit: match horizon {
            Some(_) => limits.time_limit.map(|t| t.mul_f64(FINITE_QMDP_TIME_SHARE)),
            None => limits.time_limit,
        },
        ..limits.clone()
    };
    // QMDP (the MDP solution) guides the sampling.
    // QMDP only guides the sampling and bounds the Q-values for pruning (its
    // error bound is added to the bound), so it needs less precision than the
    // solve: on tiger, patrol, cppo3, 3legs4 and sysadmin_1 the results are the
    // same with 1x, 10x and 100x the tolerance; on sysadmin_1 (discount 0.95) it
    // takes 2.3 s instead of 4.5 s.
    let qmdp_tol = tol * QMDP_TOLERANCE_FACTOR;
    let mdp_opts = MdpOptions {
        discount: Some(gamma),
        horizon: Some(horizon),
        tolerance: Some(qmdp_tol),
        max_error: None,
        merge_inside: false,
        threads,
        // The bound only guides sampling; diagrams keep it as it was.
        backups: BackupMode::Diagrams,
        kept_value_nodes: None,
        // A finite horizon's values are needed only where the decision steps
        // can be (on IPPC recon_1 the MDP solve takes 6 s instead of over 20 s;
        // the layers are given up past a budget where they cost too much).
        reachable: horizon.is_some(),
        q_functions: horizon.is_some()
            && model.ir_factors.is_empty()
            && model.constraints.is_none(),
    };
    // The fully informed agent's IR rewards, added to every action's reward
    // for the MDP solve (and put back after the Q-functions).
    let Some(m) = ir_max(model)? else {
        return with_rewards(model, &mdp_opts, limits, horizon, gamma);
    };
    // The MDP solve collects garbage with the model's diagrams as roots: the
    // original rewards wait among the adjuncts (renumbered with them).
    let n = model.adjuncts.len();
    for a in 0..model.actions.len() {
        let r = model.actions[a].reward;
        model.adjuncts.push((String::new(), r));
        model.actions[a].reward = model.mgr.plus(r, m)?;
    }
    let r = with_rewards(model, &mdp_opts, limits, horizon, gamma);
    for (a, (_, r)) in model.adjuncts.split_off(n).into_iter().enumerate() {
        model.actions[a].reward = r;
    }
    r
}

/// `sum_f max_v r_fv`, or `None` without IR factors.
fn ir_max(model: &mut Model) -> AddResult<Option<Add>> {
    let mut total: Option<Add> = None;
    for f in model.ir_factors.clone() {
        let mut best = f.rewards[0];
        for &r in &f.rewards[1..] {
            best = model.mgr.max(best, r)?;
        }
        total = Some(match total {
            None => best,
            Some(t) => model.mgr.plus(t, best)?,
        });
    }
    Ok(total)
}

/// [`qmdp_bound`] with the model's rewards as they are (IR included).
fn with_rewards(
    model: &mut Model,
    mdp_opts: &MdpOptions,
    limits: &Limits,
    horizon: Option<u32>,
    gamma: f64,
) -> Result<Qmdp, SolveError> {
    let mdp_sol = mdp::solve(model, mdp_opts, limits, &mut |_| {})?;
    let policies: Vec<Add> = mdp_sol.steps.iter().map(|s| s.1).collect();
    // Value range for the merge tolerance.
    let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
    for &(v, _) in &mdp_sol.steps {
        if let Some(v) = v {
            lo = lo.min(model.mgr.leaf_min(v)?);
            hi = hi.max(model.mgr.leaf_max(v)?);
        }
    }
    // QMDP Q-functions (infinite horizon only: the MDP's value is a fixed point).
    let mut qmdp_q = Vec::new();
    if horizon.is_none() && mdp_sol.converged() {
        let v = mdp_sol.steps[0]
            .0
            .ok_or(AddError::Invalid("no QMDP value".into()))?;
        let vp = model.mgr.rename(v, &model.prime_map())?;
        // The MDP value is within its error bound of V*: add it so Q stays an upper bound.
        let slack = mdp_sol.error_bound.unwrap_or(0.0);
        for a in 0..model.actions.len() {
            let q = q_function(model, a, vp, gamma)?;
            let q = model.mgr.add_const(q, gamma * slack)?;
            qmdp_q.push(q);
        }
    }
    let cur = model.current_vars();
    let upper_at_b0 = if horizon.is_none() {
        match qmdp_q.split_first() {
            Some((&first, rest)) => {
                let mut env = first;
                for &q in rest {
                    env = model.mgr.max(env, q)?;
                }
                let e = model.mgr.mul_sum_out(model.init, env, &cur)?;
                model.mgr.constant_value(e)?
            }
            None => None,
        }
    } else if mdp_sol.stop_reason == StopReason::HorizonReached {
        match mdp_sol.steps.first().and_then(|s| s.0) {
            Some(v) => {
                let e = model.mgr.mul_sum_out(model.init, v, &cur)?;
                model.mgr.constant_value(e)?
            }
            None => None,
        }
    } else {
        None
    };
    let upper_cut = match horizon {
        // Only a bound: an interruption (the solve's own deadline) or a node
        // limit (the MDP solve may have stopped at it) leaves it out, as it
        // does the finite FIB.
        Some(h) if upper_at_b0.is_none() => match cut_upper(model, &mdp_sol, h, gamma) {
            Ok(u) => u,
            Err(
                AddError::Interrupted | AddError::NodeLimit { .. } | AddError::BuildLimit { .. },
            ) => None,
            Err(e) => return Err(e.into()),
        },
        _ => None,
    };
    Ok(Qmdp {
        policies,
        value_range: (lo, hi),
        q: qmdp_q,
        upper_at_b0,
        upper_cut,
        q_by_step: mdp_sol.q,
    })
}

/// An upper bound on the `h`-step optimum at the initial belief from an MDP
/// solve cut after `k < h` steps to go, whose longest value `V_k` holds on
/// the states reachable at its decision (`longest_care`): no policy collects
/// more than the greatest reward `r_t` at each of the first `h - k`
/// decisions (the greatest `R_a(s)` over the states reachable at `t`,
/// `first_cares`, plus each information factor's greatest reward),
/// nor more than `max V_k` over those states after them, so
/// `sum_{t < h-k} gamma^t r_t + gamma^(h-k) max V_k` bounds the fully
/// observable value and so the POMDP's. Loose where `h - k` is large, but
/// never missing. `None` when the first step has no value.
fn cut_upper(model: &mut Model, sol: &MdpSolution, h: u32, gamma: f64) -> AddResult<Option<f64>> {
    let Some(v) = sol.steps.first().and_then(|s| s.0) else {
        return Ok(None);
    };
    let k = (sol.iterations as u32).min(h);
    let rewards: Vec<Add> = model.actions.iter().map(|a| a.reward).collect();
    let mut ir = 0.0;
    for f in model.ir_factors.clone() {
        ir += mdp::greatest_on(model, &f.rewards, None)?;
    }
    // Per decision before the k steps: the greatest reward where it can be.
    let first: Vec<f64> = if sol.first_cares.len() == (h - k) as usize {
        sol.first_cares
            .iter()
            .map(|&care| mdp::greatest_on(model, &rewards, care))
            .collect::<AddResult<_>>()?
    } else {
        vec![mdp::greatest_on(model, &rewards, None)?; (h - k) as usize]
    };
    let v_max = mdp::greatest_on(model, &[v], sol.longest_care)?;
    let first: f64 = first
        .iter()
        .enumerate()
        .map(|(t, r)| gamma.powi(t as i32) * (r + ir))
        .sum();
    Ok(Some(first + gamma.powi((h - k) as i32) * v_max))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Tiger's MDP solve of horizon 8 cut after 3 steps to go: the cut bound
    /// is at least the complete solve's QMDP value at b0 (so at least the
    /// POMDP's optimum), and at most the bound of the greatest rewards alone,
    /// which a solve cut before any step gives.
    #[test]
    fn a_cut_mdp_solve_still_bounds_the_optimum() {
        let path = concat!(env!("CARGO_MANIFEST_DIR"), "/spudd_models/tiger.sp");
        let mut model = Model::load(path.as_ref()).unwrap();
        let (h, gamma) = (8, model.discount);
        let opts = MdpOptions {
            horizon: Some(Some(h)),
            reachable: true,
            ..Default::default()
        };
        let run = |model: &mut Model, iterations| {
            let limits = Limits {
                max_iterations: iterations,
                ..Default::default()
            };
            mdp::solve(model, &opts, &limits, &mut |_| {}).unwrap()
        };
        let full = run(&mut model, None);
        assert_eq!(full.stop_reason, StopReason::HorizonReached);
        let cur = model.current_vars();
        let v = full.steps[0].0.unwrap();
        let e = model.mgr.mul_sum_out(model.init, v, &cur).unwrap();
        let qmdp = model.mgr.constant_value(e).unwrap().unwrap();
        let cut = run(&mut model, Some(3));
        assert_eq!(cut.iterations, 3);
        let u = cut_upper(&mut model, &cut, h, gamma).unwrap().unwrap();
        // Tiger's greatest reward is 10 (the right door).
        let rewards_only: f64 = (0..h).map(|t| gamma.powi(t as i32) * 10.0).sum();
        assert!(u >= qmdp - 1e-9, "{u} below QMDP's {qmdp}");
        // (The fully informed agent opens the right door at every step, so
        // here the two are equal.)
        assert!(u <= rewards_only + 1e-9, "{u} above {rewards_only}");
        // Cut before any step: the greatest rewards alone.
        let none = run(&mut model, Some(0));
        let u0 = cut_upper(&mut model, &none, h, gamma).unwrap().unwrap();
        assert!(
            (u0 - rewards_only).abs() < 1e-9,
            "{u0} against {rewards_only}"
        );
    }
}
