//! Infinite-horizon solving: rounds of belief sampling and Perseus iterations
//! on one vector set carried over, with a stated stopping rule; the final
//! strategies recomputed against the final set.

use std::panic::resume_unwind;

use add::{Add, AddResult};
use rand::rngs::StdRng;

use super::compliance::uncovered;
use super::context::Ctx;
use super::exploration::{self, explore, Trials};
use super::initial::{constant_bounds, pure_strategies};
use super::iteration::perseus_iteration;
use super::joint_phase;
use super::point_backup::{predictive_tree, value_span};
use super::point_values::PointValues;
use super::profile::{timed, TIMERS};
use super::projections::Projections;
use super::projectors::Projectors;
use super::sampling::{best_at, sample_beliefs};
use super::solution::{without_strategies, PerseusSolution, RoundSummary};
use super::strategy::{exact_strategy, JointSupport};
use super::upper::best;
use crate::model::Model;
use crate::solve::factored::FactoredBelief;
use crate::solve::{unless_interrupted, Clock, ProgressEvent, SolveError, StopReason};
use crate::vectors::{initial_value, Vector};

#[allow(clippy::too_many_arguments)]
pub(super) fn infinite(
    model: &mut Model,
    ctx: &mut Ctx,
    tol: f64,
    b0: &FactoredBelief,
    rng: &mut StdRng,
    qmdp: &mut Vec<Add>,
    (clock, projectors): (&Clock, Option<&Projectors>),
    progress: &mut dyn FnMut(&ProgressEvent),
    on_iteration: &mut dyn FnMut(&mut Model, &PerseusSolution),
) -> Result<PerseusSolution, SolveError> {
    let opts = ctx.opts;
    let resumed = ctx.start.take();
    let was_resumed = resumed.is_some();
    let mut set = match resumed {
        Some(v) if !v.is_empty() => v,
        _ => match unless_interrupted(timed(
            |t| &mut t.pure,
            || {
                let gamma = ctx.gamma;
                let tables = ctx
                    .sawtooth
                    .as_ref()
                    .filter(|_| ctx.tabled)
                    .map(|s| s.tables());
                pure_strategies(model, gamma, tol, clock, (&mut *qmdp, tables))
            },
        ))? {
            Some(v) => v,
            None => {
                // Stopped already: constant lower bounds, one per action.
                model.mgr.set_interrupt(None, None);
                let v = constant_bounds(model, ctx.gamma)?;
                clock.arm(model);
                v
            }
        },
    };
    // A resumed set that does not cover what the action constraints require
    // gets constant lower bounds of those actions.
    if let Some(c) = model.constraints.clone() {
        let missing: Vec<Vec<usize>> = uncovered(&c, &set)
            .into_iter()
            .map(<[usize]>::to_vec)
            .collect();
        if !missing.is_empty() {
            let bounds = constant_bounds(model, ctx.gamma)?;
            for s in missing {
                set.push(bounds[s[0]].clone());
            }
        }
    }
    let mut it = 0u64;
    let mut improvement = f64::INFINITY;
    let mut reason = StopReason::Converged;
    let mut points = Vec::new();
    let mut proj = Projections::new(model, ctx.state_table);
    let explorable = exploration::applicable(model, ctx.sawtooth.as_ref());
    let mut rounds: Vec<RoundSummary> = Vec::new();
    let mut started = 0usize;
    let mut last_value = f64::NEG_INFINITY;
    // SARSOP keeps every belief it samples; Symbolic Perseus samples a new
    // set each round. Kept, a round backs up its points and every earlier
    // round's (measured, default options otherwise, V(b0) fresh / kept:
    // Hallway.pomdp 0.9514 / 0.9972 in 14 / 35 s, TagAvoid.pomdp -6.473 /
    // -6.244 in 5 / 8 s, cycle4 43.6259 / 43.6276; on models without trials
    // the values rise too, but the time grows 2-7x: cppo3 15.317 / 15.817 in
    // 1.4 / 10.8 s, coffee3po 10.970 / 11.027 in 2.5 / 6.3 s, so they do not
    // keep them by default).
    let keep = opts.keep_points.unwrap_or(explorable);
    'rounds: for round in 0..opts.rounds.max(1) {
        if let Some(r) = clock.interrupted() {
            reason = r;
            break;
        }
        // The rounds before's points (the last round's set holds them all).
        let earlier = if keep {
            std::mem::take(&mut points)
        } else {
            Vec::new()
        };
        points = timed(
            |t| &mut t.sampling,
            || {
                sample_beliefs(
                    model,
                    rng,
                    b0,
                    if round == 0 && !was_resumed {
                        None
                    } else {
                        Some(&set)
                    },
                    qmdp,
                    opts,
                    opts.episode_length,
                    clock,
                )
            },
        )?;
        if keep {
            let mut all = earlier;
            all.extend(points);
            points = all;
        }
        if let Some(st) = ctx.sawtooth.as_mut() {
            timed(|t| &mut t.add_points, || st.add_points(&points));
        }
        if explorable && opts.trials != Some(0) {
            let st = ctx.sawtooth.as_mut().expect("explorable");
            let trials = Trials {
                points: opts
                    .trials
                    .unwrap_or(opts.beliefs.div_ceil(exploration::SHARE)),
                depth: opts.episode_length,
                epsilon: tol,
            };
            let extra = timed(
                |t| &mut t.explore,
                || explore(model, st, ctx.gamma, &set, &points, &trials, clock),
            )?;
            points.extend(extra);
        }
        // Values at the points of this round.
        let mut pv = PointValues::new(model, &points, ctx.state_table);
        let rounds_left = (opts.rounds.max(1) - round) as u64;
        let budget = (opts.iterations.saturating_sub(it)).div_ceil(rounds_left);
        let mut quiet = 0u64;
        started += 1;
        for _ in 0..budget {
            if let Some(r) = clock.interrupted() {
                reason = r;
                break 'rounds;
            }
            // The sawtooth's refinement reads neither the vectors nor the
            // manager: with threads to spare it runs beside the iteration
            // (the same refinements in the same order, so the same bound).
            let aside = if opts.threads > 1 && !ctx.tabled {
                ctx.sawtooth.take()
            } else {
                None
            };
            let (step, aside) = std::thread::scope(|s| {
                let refining = aside.map(|mut st| {
                    s.spawn(move || {
                        timed(|t| &mut t.upper, || st.refine());
                        let spent = TIMERS.with(|x| x.borrow().upper);
                        (st, spent)
                    })
                });
                let step = perseus_iteration(
                    model,
                    ctx,
                    &points,
                    &mut set,
                    rng,
                    &mut proj,
                    (clock, projectors),
                    &mut pv,
                    &mut *qmdp,
                );
                let refined = refining.map(|h| h.join().unwrap_or_else(|e| resume_unwind(e)));
                (step, refined)
            });
            let refined_aside = aside.is_some();
            if let Some((st, spent)) = aside {
                ctx.sawtooth = Some(st);
                TIMERS.with(|x| x.borrow_mut().upper += spent);
            }
            let Some(Some((new_set, imp))) = unless_interrupted(step)? else {
                reason = clock.cut_reason();
                break 'rounds;
            };
            set = new_set;
            it += 1;
            improvement = imp;
            if !refined_aside {
                if let Some(st) = ctx.sawtooth.as_mut() {
                    timed(|t| &mut t.upper, || st.refine());
                }
            }
            let upper = best(ctx.upper_qmdp, ctx.sawtooth.as_ref());
            // A checkpoint: the set's strategies index the previous iteration's
            // set, which is not stored, so the checkpoint keeps none (the final
            // file recomputes them against the final set, `with_strategies`).
            let sol = PerseusSolution {
                steps: vec![without_strategies(&set)],
                iterations: it,
                improvement,
                stop_reason: StopReason::Checkpoint,
                initial_value: unless_interrupted(initial_value(model, &set))?.unwrap_or(f64::NAN),
                belief_points: points.len(),
                steps_solved: None,
                qmdp_decisions: 0,
                selection: None,
                completion: None,
                prefix: None,
                rounds: Vec::new(),
                discount: ctx.gamma,
                horizon: None,
                upper_bound: upper,
                written_value: None,
            };
            last_value = sol.initial_value;
            let nodes = model
                .mgr
                .node_count_many(&set.iter().map(|v| v.alpha).collect::<Vec<_>>())?;
            progress(&ProgressEvent {
                iteration: it,
                bellman_error: improvement,
                value_nodes: nodes,
                policy_nodes: set.len(),
                elapsed: clock.elapsed(),
                value: Some(sol.initial_value),
                note: format!(
                    "round {}  vectors {}  V(b0) {:.6}{}",
                    round + 1,
                    set.len(),
                    sol.initial_value,
                    gap_note(&sol)
                ),
                initial_value: Some(sol.initial_value),
            });
            timed(|t| &mut t.writing, || on_iteration(model, &sol));
            proj.retain(&set);
            pv.retain(&set, &[]);
            model.gc(&mut (&mut set, &mut *qmdp, &mut proj, &mut pv))?;
            proj.retain(&set);
            pv.retain(&set, &[]);
            if let (Some(target), Some(gap)) = (opts.target_gap, sol.gap()) {
                if target.met(gap) {
                    reason = StopReason::TargetGap;
                    break 'rounds;
                }
            }
            if improvement < tol {
                quiet += 1;
                if quiet >= opts.patience {
                    break;
                }
            } else {
                quiet = 0;
            }
        }
        rounds.push(RoundSummary::after(
            &rounds,
            (points.len(), it, last_value),
            quiet >= opts.patience,
            tol,
        ));
        if it >= opts.iterations {
            reason = if improvement < tol {
                StopReason::Converged
            } else {
                StopReason::IterationLimit
            };
            break;
        }
    }
    if rounds.len() < started {
        // A round cut by a limit or the target gap.
        rounds.push(RoundSummary::after(
            &rounds,
            (points.len(), it, last_value),
            false,
            tol,
        ));
    }
    // The rest must finish: no more interruptions, and room beyond the node limit
    // (after a collection) to build the final strategies.
    model.mgr.set_interrupt(None, None);
    model.gc(&mut (&mut set, &mut *qmdp, &mut proj))?;
    proj.retain(&set);
    if !matches!(reason, StopReason::Converged | StopReason::IterationLimit) {
        // Stopped from outside (time limit, interrupt, node limit): no more work.
    } else if let Some(st) = ctx.sawtooth.as_ref() {
        if joint_phase::applicable(model, st.tables()) {
            set = timed(
                |t| &mut t.joint,
                || {
                    joint_phase::joint_phase(
                        model,
                        st.tables(),
                        ctx.gamma,
                        set,
                        (tol, opts.threads),
                    )
                },
            )?;
        }
    }
    clock.arm(model);
    let set = with_strategies(model, ctx, set, &points, &mut proj)?;
    model.mgr.set_interrupt(None, None);
    let limit = model.mgr.node_limit();
    model.mgr.set_node_limit(None);
    let v0 = initial_value(model, &set)?;
    model.mgr.set_node_limit(limit);
    Ok(PerseusSolution {
        initial_value: v0,
        steps: vec![set],
        iterations: it,
        improvement,
        stop_reason: reason,
        belief_points: points.len(),
        steps_solved: None,
        qmdp_decisions: 0,
        selection: None,
        completion: None,
        prefix: None,
        rounds,
        discount: ctx.gamma,
        horizon: None,
        upper_bound: {
            if let Some(st) = ctx.sawtooth.as_mut() {
                timed(|t| &mut t.finish, || st.finish());
            }
            best(ctx.upper_qmdp, ctx.sawtooth.as_ref())
        },
        written_value: None,
    })
}

/// `  UB u  gap g%` for a progress line (empty without an upper bound).
pub(super) fn gap_note(sol: &PerseusSolution) -> String {
    match (sol.upper_bound, sol.gap()) {
        (Some((u, k)), Some((_, rel))) => {
            format!("  UB {u:.6} ({})  gap {:.3}%", k.name(), 100.0 * rel)
        }
        _ => String::new(),
    }
}

/// Recomputes each vector's observation strategy against the final set itself
/// (at the belief point where it is best), so the stored policy graph refers to
/// vectors of the stored set.
///
/// Missing back-projections are computed while the solve's time limit allows
/// (the manager's interrupt is armed by the caller); once it is reached, the
/// remaining vectors keep no strategy, so this final step cannot overrun the limit.
pub(super) fn with_strategies(
    model: &mut Model,
    ctx: &Ctx,
    set: Vec<Vector>,
    points: &[FactoredBelief],
    proj: &mut Projections,
) -> AddResult<Vec<Vector>> {
    if ctx.obs.is_empty() || set.is_empty() {
        return Ok(set);
    }
    let mut witness: Vec<Option<usize>> = vec![None; set.len()];
    let mut best_value = Vec::with_capacity(points.len());
    for (i, b) in points.iter().enumerate() {
        let (k, x) = best_at(model, b, &set)?;
        witness[k].get_or_insert(i);
        best_value.push(x);
    }
    // A vector best at no point (one of the joint phase's, best at an exact
    // joint belief only) is witnessed where it is closest to the best.
    for (k, w) in witness.iter_mut().enumerate() {
        if w.is_some() || points.is_empty() {
            continue;
        }
        let mut nearest = (0, f64::NEG_INFINITY);
        for (i, b) in points.iter().enumerate() {
            let (_, x) = best_at(model, b, std::slice::from_ref(&set[k]))?;
            if x - best_value[i] > nearest.1 {
                nearest = (i, x - best_value[i]);
            }
        }
        *w = Some(nearest.0);
    }
    // Strategies from the backups index the previous set: none survives, so a
    // vector this loop does not reach (interrupted) has no strategy.
    let mut out = set.clone();
    for v in &mut out {
        v.strategy = None;
    }
    let (span, flat) = if ctx.predictive {
        let alphas: Vec<Add> = set.iter().map(|v| v.alpha).collect();
        (
            value_span(model, &set)?,
            model.mgr.flatten(&alphas)?.with_dependents(),
        )
    } else {
        (0.0, add::FlatSet::default())
    };
    for (k, v) in out.iter_mut().enumerate() {
        let Some(i) = witness[k] else {
            continue;
        };

        let b = &points[i];
        if ctx.predictive {
            let predictor = ctx.predictor.as_ref().expect("predictive");
            let tree = match unless_interrupted(predictor.predict(v.action, b))? {
                Some(m) => {
                    unless_interrupted(predictive_tree(model, ctx, m, &flat, v.action, span))?
                }
                None => None,
            };
            let sigma = match tree {
                Some(t) => unless_interrupted(t.strategy(model))?,
                None => None,
            };
            match sigma {
                Some(s) => v.strategy = Some(s),
                None => return Ok(out),
            }
            continue;
        }
        // As the backups search.
        let mut joint = JointSupport::default();
        let found = exact_strategy(model, ctx, v.action, &set, proj, b, &mut joint);
        match unless_interrupted(found)? {
            Some((_, sigma)) => v.strategy = Some(sigma),
            None => return Ok(out),
        }
    }
    Ok(out)
}
