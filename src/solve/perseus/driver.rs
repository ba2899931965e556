//! The solve driver: the QMDP bound, the backup context and the worker threads,
//! then the rounds of an infinite- or a finite-horizon solve.

use add::{Add, AddError};
use rand::rngs::StdRng;
use rand::SeedableRng;

use super::backup_workers::BackupWorkers;
use super::compliance::allowed_tables;
use super::context::Ctx;
use super::finite::finite;
use super::infinite::infinite;
use super::options::*;
use super::predictive;
use super::profile::{timed, TIMERS};
use super::projections::project;
use super::projectors::Projectors;
use super::qmdp::{qmdp_bound, Qmdp};
use super::solution::PerseusSolution;
use crate::model::Model;
use crate::solve::factored::FactoredBelief;
use crate::solve::{Clock, Limits, ProgressEvent, SolveError};

/// Runs Symbolic Perseus. `on_iteration` receives every intermediate solution
/// (to write the policy after each iteration). A model with action constraints
/// is solved by constraint-compliant Perseus ([`super::compliance`]), unless
/// `opts.ignore_constraints`.
pub fn solve(
    model: &mut Model,
    opts: &PerseusOptions,
    limits: &Limits,
    progress: &mut dyn FnMut(&ProgressEvent),
    on_iteration: &mut dyn FnMut(&mut Model, &PerseusSolution),
) -> Result<PerseusSolution, SolveError> {
    if !opts.ignore_constraints || model.constraints.is_none() {
        return solve_model(model, opts, limits, progress, on_iteration);
    }
    // Solve as if unconstrained; the constraints' diagrams stay roots of the
    // model's collections by going back before any of the callbacks sees it.
    let mut kept = model.constraints.take();
    let r = {
        let mut keep = |m: &mut Model, s: &PerseusSolution| {
            std::mem::swap(&mut m.constraints, &mut kept);
            on_iteration(m, s);
            std::mem::swap(&mut m.constraints, &mut kept);
        };
        solve_model(model, opts, limits, progress, &mut keep)
    };
    model.constraints = kept;
    r
}

/// The share of the node limit that what the QMDP phase keeps may fill before
/// [`make_room`] gives up its Q-functions.
const QMDP_NODE_SHARE: f64 = 0.5;

/// Makes room for the point backups after the QMDP phase. An MDP solve stopped
/// by the node limit leaves its last step's intermediate diagrams in the
/// manager, and what it keeps can fill most of the limit (IPPC sysadmin_3's
/// values do not compress): the solve that followed could then build nothing,
/// and failed instead of writing a policy. So this collects garbage, and where
/// the kept diagrams still pass [`QMDP_NODE_SHARE`] of the limit it gives up,
/// in turn, the anytime floor's per-step Q-functions (`q_by_step`: those
/// decisions then reuse the longest set solved), the Q-value bounds of the
/// backups (`q`: only pruning is lost), and all but the first decision's
/// sampling policy (each decision then samples by that one).
fn make_room(
    model: &mut Model,
    policies: &mut Vec<Add>,
    q: &mut Vec<Add>,
    q_by_step: &mut Vec<Option<Vec<Add>>>,
) -> Result<(), SolveError> {
    let Some(limit) = model.mgr.node_limit() else {
        return Ok(());
    };
    let over = |model: &Model| {
        let s = model.mgr.stats();
        (s.nodes + s.leaves) as f64 > QMDP_NODE_SHARE * limit as f64
    };
    for stage in 0..4 {
        match stage {
            0 => {}
            1 => q_by_step.iter_mut().for_each(|q| *q = None),
            2 => q.clear(),
            _ => policies.truncate(1),
        }
        model.gc(&mut (&mut *policies, &mut *q, &mut *q_by_step))?;
        if !over(model) {
            break;
        }
    }
    Ok(())
}

fn solve_model(
    model: &mut Model,
    opts: &PerseusOptions,
    limits: &Limits,
    progress: &mut dyn FnMut(&ProgressEvent),
    on_iteration: &mut dyn FnMut(&mut Model, &PerseusSolution),
) -> Result<PerseusSolution, SolveError> {
    if !model.is_pomdp() {
        return Err(SolveError::Options(
            "the model has no observations: solve it as an MDP".into(),
        ));
    }
    let (gamma, horizon) = crate::solve::discount_and_horizon(model, opts.discount, opts.horizon)?;
    let tol = opts.tolerance.unwrap_or(model.tolerance);
    let mut clock = Clock::start(limits.clone());
    if horizon.is_some() && super::prefix::applies(model) {
        // A finite solve cut short computes a lower bound after its backups,
        // and chooses the fill of the decisions they did not reach.
        clock.reserve(
            super::prefix::PREFIX_TIME_SHARE + super::selection::SELECTION_TIME_SHARE,
            super::prefix::PREFIX_MOST_TIME + super::selection::SELECTION_MOST_TIME,
        );
    }
    let Qmdp {
        policies: mut qmdp,
        value_range: (lo, hi),
        q: mut qmdp_q,
        upper_at_b0,
        upper_cut,
        mut q_by_step,
    } = timed(
        |t| &mut t.qmdp,
        || qmdp_bound(model, gamma, horizon, tol, opts.threads, limits),
    )?;
    make_room(model, &mut qmdp, &mut qmdp_q, &mut q_by_step)?;
    let upper_fib = match horizon {
        Some(h) => {
            // Only a bound: a node limit leaves the solve without it.
            let u = match timed(
                |t| &mut t.fib,
                || {
                    super::upper::finite_fib(
                        model,
                        (gamma, h),
                        opts.threads,
                        clock.time_left(),
                        &|| clock.interrupted().is_some(),
                    )
                },
            ) {
                Ok(u) => u,
                Err(AddError::NodeLimit { .. } | AddError::BuildLimit { .. }) => None,
                Err(e) => return Err(e.into()),
            };
            // The tables' joint diagrams are garbage now.
            model.gc(&mut (&mut qmdp, &mut qmdp_q, &mut q_by_step))?;
            u
        }
        None => None,
    };
    let merge_eps = opts.merge * (hi - lo).abs().max(1e-12);
    let mut ctx = Ctx {
        start: None,
        min_gain: tol * super::context::MIN_GAIN_FRACTION,
        lookahead: add::FlatSet::default(),
        fixed: add::FlatSet::default(),
        predictor: None,
        span: 0.0,
        flat: add::FlatSet::default(),
        gamma,
        cur: model.current_vars(),
        obs: model.observation_vars(),
        obs_table: match model.joint_observation_count() {
            j if j <= TABLE_OBSERVATIONS => j as usize,
            _ => 0,
        },
        state_table: model.joint_observation_count() <= TABLE_OBSERVATIONS
            && model.joint_observation_count() * model.state_count() <= TABLE_ENTRIES,
        merge_eps,
        predictive: match opts.strategy_search {
            StrategySearch::Exact | StrategySearch::Tables => false,
            StrategySearch::Predictive => {
                if model.constraints.is_some() {
                    return Err(SolveError::Options(
                        "--strategy-search predictive cannot follow action constraints (its \
                         strategy trees choose successors for partial observations, and a \
                         constraint depends on the whole observation): use exact"
                            .into(),
                    ));
                }
                if !predictive::applicable(model)? {
                    return Err(SolveError::Options(
                        "--strategy-search predictive needs observation functions of (a few) \
                         next-state variables only and CPTs without synchronic arcs"
                            .into(),
                    ));
                }
                true
            }
            StrategySearch::Auto => {
                let (j, n) = (model.joint_observation_count(), model.state_count());
                (j > AUTO_PREDICTIVE_OBSERVATIONS
                    || (n >= AUTO_PREDICTIVE_STATES && n.saturating_mul(j) > AUTO_EXACT_ENTRIES))
                    && model.constraints.is_none()
                    && predictive::applicable(model)?
            }
        },
        tabled: false,
        allowed_obs: None,
        upper_qmdp: upper_at_b0,
        upper_cut,
        upper_fib,
        sawtooth: None,
        opts,
    };
    if horizon.is_none() {
        let q: Vec<Vec<f64>> = qmdp_q
            .iter()
            .map(|&f| model.mgr.to_dense(f, &model.current_vars()))
            .collect::<Result<_, _>>()
            .unwrap_or_default();
        ctx.sawtooth = timed(
            |t| &mut t.fib,
            || super::upper::Sawtooth::new(model, gamma, &q, (tol, opts.threads)),
        )?;
    }
    if opts.strategy_search == StrategySearch::Tables {
        if ctx.sawtooth.is_none() || model.constraints.is_some() {
            return Err(SolveError::Options(
                "--strategy-search tables needs an infinite horizon, flat tables (at most 16,384 \
                 joint states and 2^22 nonzero entries of T * O per action) and no action \
                 constraints: use auto"
                    .into(),
            ));
        }
        ctx.tabled = true;
    } else if super::table_backup::applicable(model, &ctx) {
        ctx.tabled = true;
        ctx.predictive = false;
    }
    if ctx.obs_table > 0 {
        ctx.allowed_obs = allowed_tables(model)?;
    }
    let mut fixed: Vec<Add> = model.actions.iter().map(|a| a.reward).collect();
    fixed.extend_from_slice(&qmdp_q);
    ctx.fixed = model.mgr.flatten(&fixed)?;
    if ctx.predictive {
        ctx.predictor = Some(predictive::Predictor::new(model)?);
    }
    // The anytime floor (finite horizons): QMDP's vectors for the decisions the
    // point backups do not reach. IR choices and action constraints need plans
    // that the floor's vectors are not, so those models keep the last set.
    let mut floor = match horizon {
        Some(_) if model.ir_factors.is_empty() && model.constraints.is_none() => {
            super::floor::qmdp_sets(&q_by_step, 0)
        }
        _ => Vec::new(),
    };
    drop(q_by_step);
    // `max_a E_b0[Q_h^a]` bounds V*(b0) as `E_b0[V_h]` does, and is tighter.
    if let (Some(u), Some(set)) = (ctx.upper_qmdp, horizon.and_then(|h| floor.get(h as usize))) {
        if !set.is_empty() {
            ctx.upper_qmdp = Some(u.min(crate::vectors::initial_value(model, set)?));
        }
    }
    let b0 = FactoredBelief::from_joint(model, model.init)?;
    let mut rng = StdRng::seed_from_u64(opts.seed);
    if let Some(p) = &opts.resume {
        ctx.start = Some(
            p.vectors(model)
                .map_err(|e| SolveError::Options(format!("cannot resume: {e}")))?,
        );
    }
    clock.arm(model);
    let r = std::thread::scope(|scope| {
        let projectors = if opts.threads > 1 && !ctx.predictive && !ctx.tabled && horizon.is_none()
        {
            Some(Projectors::start(
                scope,
                model,
                opts.threads,
                &clock,
                project,
            )?)
        } else {
            None
        };
        // Finite horizons back up every point of a step independently: on
        // worker threads too.
        let backers = if opts.threads > 1
            && !ctx.tabled
            && (ctx.predictive || ctx.state_table)
            && horizon.is_some()
        {
            Some(BackupWorkers::start(
                scope,
                model,
                opts.threads,
                &clock,
                opts,
            )?)
        } else {
            None
        };
        match horizon {
            Some(h) => finite(
                model,
                &mut ctx,
                h,
                &b0,
                &mut rng,
                (&mut qmdp, &mut floor),
                (&clock, backers.as_ref()),
                progress,
                on_iteration,
            ),
            None => infinite(
                model,
                &mut ctx,
                tol,
                &b0,
                &mut rng,
                &mut qmdp,
                (&clock, projectors.as_ref()),
                progress,
                on_iteration,
            ),
        }
    });
    model.mgr.set_interrupt(None, None);
    if std::env::var_os("SPERSEUS_PROFILE").is_some() {
        TIMERS.with(|x| eprintln!("profile: {:?}, total {:.3}s", x.borrow(), clock.elapsed()));
    }
    r
}
