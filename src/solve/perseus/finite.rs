//! Finite-horizon solving: one vector set per step to go, every point backed up
//! at every step, rounds that keep the best complete solution.

use add::{Add, AddResult};
use rand::rngs::StdRng;

use super::backup_workers::BackupWorkers;
use super::completion::{complete, floor_episodes, FloorEpisodes, COMPLETION_EPISODES};
use super::context::Ctx;
use super::initial::myopic_set;
use super::point_backup::{backup_among, prepare_backups};
use super::prefix::{prefix_bound, PrefixBound};
use super::projections::Projections;
use super::sampling::{best_at, sample_beliefs};
use super::selection::{select, stored_steps, Fill};
use super::solution::{Completion, PerseusSolution};
use super::upper::{smaller, UpperKind};
use crate::model::Model;
use crate::solve::factored::FactoredBelief;
use crate::solve::{unless_interrupted, Clock, ProgressEvent, SolveError, StopReason};
use crate::vectors::{initial_value, Vector};

#[allow(clippy::too_many_arguments)]
pub(super) fn finite(
    model: &mut Model,
    ctx: &mut Ctx,
    h: u32,
    b0: &FactoredBelief,
    rng: &mut StdRng,
    (qmdp, floor): (&mut Vec<Add>, &mut Vec<Vec<Vector>>),
    (clock, workers): (&Clock, Option<&BackupWorkers>),
    progress: &mut dyn FnMut(&ProgressEvent),
    on_iteration: &mut dyn FnMut(&mut Model, &PerseusSolution),
) -> Result<PerseusSolution, SolveError> {
    let opts = ctx.opts;
    // The floor's episodes, for a completion if the solve is cut short.
    let episodes = if opts.complete_cut && super::completion::applies(model) && h >= 2 {
        // At most EPISODES_TIME_SHARE of the time limit.
        let share = clock
            .grace()
            .map(|t| std::time::Instant::now() + t.mul_f64(EPISODES_TIME_SHARE));
        let deadline = match (share, clock.deadline()) {
            (Some(a), Some(b)) => Some(a.min(b)),
            (a, b) => a.or(b),
        };
        model.mgr.set_interrupt(deadline, Some(clock.stop_flag()));
        let f = floor_episodes(model, (opts.seed, ctx.gamma, h as usize), b0, (floor, qmdp));
        clock.arm(model);
        Some(f?)
    } else {
        None
    };
    let mut best: Option<PerseusSolution> = None;
    let mut it = 0u64;
    let mut reason = StopReason::HorizonReached;
    // How long the last round took, when it was complete.
    let mut last_round: Option<std::time::Duration> = None;
    // How long the last step's backups took (the workers take a share of a
    // step only when the last one took at least `opts.shared_step`).
    let mut last_step: Option<std::time::Duration> = None;
    for round in 0..opts.rounds.max(1) {
        if clock.interrupted().is_some() || it >= opts.iterations {
            break;
        }
        if let (Some(t), Some(left)) = (last_round, clock.time_left()) {
            if left < t {
                // A round like the last would not finish, and a later round
                // cut short is dropped: leave the time to what follows.
                reason = StopReason::TimeLimit;
                break;
            }
        }
        let round_start = std::time::Instant::now();
        let prev = best.as_ref().map(|b| b.steps[0].clone());
        let points = sample_beliefs(
            model,
            rng,
            b0,
            prev.as_deref(),
            qmdp,
            opts,
            opts.episode_length.min(h as usize).max(1),
            clock,
        )?;
        // by_togo[k]: set with k steps to go; 0 steps: the zero vector.
        let zero = Vector {
            alpha: model.mgr.zero(),
            action: 0,
            ir: vec![0; model.ir_factors.len()],
            strategy: None,
        };
        // With action constraints, every action has a zero-step vector (zero
        // steps to go are worth nothing whatever the action).
        let zeros = match model.constraints {
            Some(_) => (0..model.actions.len())
                .map(|a| Vector {
                    action: a,
                    ..zero.clone()
                })
                .collect(),
            None => vec![zero],
        };
        let mut by_togo: Vec<Vec<Vector>> = vec![zeros];
        let mut interrupted = None;
        // Seconds per point backup of the last step (for the completion's time).
        let mut per_point: Option<f64> = None;
        for k in 1..=h {
            if let Some(r) = clock.interrupted() {
                interrupted = Some(r);
                break;
            }
            if let Some(e) = &episodes {
                if leaves_no_time_to_complete(clock, (per_point, points.len()), e, (h - k, h)) {
                    interrupted = Some(StopReason::TimeLimit);
                    break;
                }
            }
            if it >= opts.iterations {
                // The budget counts backed-up steps, also within a round (a
                // partial round keeps its steps, like an interrupted one).
                interrupted = Some(StopReason::IterationLimit);
                break;
            }
            let prev_set = by_togo[k as usize - 1].clone();
            let mut proj = Projections::new(model, ctx.state_table);
            let mut set: Vec<Vector> = Vec::new();
            match unless_interrupted(prepare_backups(model, ctx, &prev_set, &mut proj))? {
                Some(()) => {}
                None => {
                    interrupted = Some(clock.cut_reason());
                    break;
                }
            }
            let t_step = std::time::Instant::now();
            // Action constraints (CC-Perseus): every restricted set of allowed
            // actions gets its own backups at every point, so that the
            // successors a constraint forces are this step's best of those
            // actions (see `compliance`).
            let required = model.constraints.as_ref().map(|c| c.required.clone());
            let mut passes: Vec<Option<&[usize]>> = vec![None];
            passes.extend(required.iter().flatten().map(|r| Some(r.as_slice())));
            let shared = workers.filter(|_| last_step.is_some_and(|d| d >= opts.shared_step));
            let r = step_backups(
                model,
                ctx,
                (shared, clock),
                &points,
                &prev_set,
                &mut proj,
                &passes,
            )?;
            let Some(mut by_pass) = r else {
                // This step is unfinished: keep the steps done so far.
                interrupted = Some(clock.cut_reason());
                break;
            };
            last_step = Some(t_step.elapsed());
            let backups = points.len() * passes.len();
            // Per backup on one thread (the completion's backups run on one).
            let threads = shared.map_or(1, BackupWorkers::threads);
            per_point =
                Some(t_step.elapsed().as_secs_f64() * threads as f64 / backups.max(1) as f64);
            let mut restricted = by_pass.split_off(1).into_iter();
            for v in by_pass.pop().expect("the pass over every action") {
                if !set
                    .iter()
                    .any(|x| x.alpha == v.alpha && x.action == v.action)
                {
                    set.push(v);
                }
            }
            if set.len() > opts.max_vectors {
                set = best_at_most_points(model, &points, set, opts.max_vectors)?;
            }
            for vs in restricted.by_ref() {
                let mut own: Vec<Vector> = Vec::new();
                for v in vs {
                    if !own
                        .iter()
                        .chain(&set)
                        .any(|x| x.alpha == v.alpha && x.action == v.action)
                    {
                        own.push(v);
                    }
                }
                if own.len() > opts.max_vectors {
                    own = best_at_most_points(model, &points, own, opts.max_vectors)?;
                }
                set.extend(own);
            }
            it += 1;
            by_togo.push(set);
            let v0 = unless_interrupted(initial_value(model, by_togo.last().expect("set")))?
                .unwrap_or(f64::NAN);
            progress(&ProgressEvent {
                iteration: it,
                bellman_error: 0.0,
                value_nodes: 0,
                policy_nodes: by_togo.last().map_or(0, Vec::len),
                elapsed: clock.elapsed(),
                value: Some(v0),
                note: format!("round {}  {k} of {h} steps to go  V(b0) {v0:.6}", round + 1),
                initial_value: Some(v0),
            });
            let mut roots = (&mut by_togo, &mut *qmdp, &mut best, &mut *floor);
            model.gc(&mut roots)?;
        }
        // Finish the round without interruptions (nor the node limit), then re-arm.
        model.mgr.set_interrupt(None, None);
        let limit = model.mgr.node_limit();
        model.mgr.set_node_limit(None);
        if by_togo.len() == 1 {
            // Stopped before the first backup: fall back on the myopic policy
            // (one vector per action: its immediate reward), so a policy is written.
            let myopic = myopic_set(model);
            by_togo.push(myopic);
        }
        let completion = match &episodes {
            Some(e) if by_togo.len() <= h as usize => {
                let mut roots = (&mut *qmdp, &mut best, &mut *floor);
                complete_cut(model, ctx, (&mut by_togo, &mut roots), (h, b0), e, clock)?
            }
            _ => None,
        };
        let done = by_togo.len() - 1;
        if best.is_some() && done < h as usize {
            // A later round cut short is dropped for the complete solution
            // before it (so no bound is computed for it).
            model.mgr.set_node_limit(limit);
            reason = interrupted.unwrap_or(reason);
            break;
        }
        let selection = if done < h as usize && opts.select_fill && super::selection::applies(model)
        {
            let deadline = clock
                .grace()
                .map(|t| std::time::Instant::now() + t.saturating_sub(clock_prefix_share(clock)));
            select(
                model,
                (opts.seed, ctx.gamma, opts.threads),
                (&by_togo, floor, h as usize),
                (deadline, clock.stop_flag()),
            )?
        } else {
            None
        };
        let fill = selection.as_ref().map_or(Fill::Floor, |s| s.chosen);
        let steps = stored_steps(&by_togo, h as usize, floor, fill);
        let (value, prefix) = cut_value(model, &by_togo[done], (done, h), ctx.gamma, clock)?;
        let sol = PerseusSolution {
            // The point backups' plans (the floor's vectors are no plans).
            initial_value: value,
            prefix,
            rounds: Vec::new(),
            qmdp_decisions: match fill {
                Fill::Floor => qmdp_decisions(floor, done, h),
                Fill::Reuse(_) => 0,
                Fill::Switch(k) => qmdp_decisions(floor, k as usize, h),
            },
            completion,
            selection,
            steps,
            iterations: it,
            improvement: 0.0,
            stop_reason: interrupted.unwrap_or(StopReason::HorizonReached),
            belief_points: points.len(),
            // The point backups' steps (the completion's are told apart).
            steps_solved: Some(completion.map_or(done as u32, |c| c.solved)),
            discount: ctx.gamma,
            horizon: Some(h),
            upper_bound: finite_upper(ctx),
            written_value: None,
        };
        if let Some(r) = interrupted {
            reason = r;
        }
        let better = best
            .as_ref()
            .is_none_or(|b| sol.initial_value > b.initial_value || !b.converged());
        if done as u32 == h {
            last_round = Some(round_start.elapsed());
        }
        if better && (done as u32 == h || best.is_none()) {
            on_iteration(model, &sol.as_checkpoint());
            best = Some(sol);
        }
        model.mgr.set_node_limit(limit);
        if interrupted.is_some() {
            break;
        }
        clock.arm(model);
    }
    model.mgr.set_interrupt(None, None);
    let mut sol = match best {
        Some(sol) => sol,
        None => {
            // Stopped before any round: the myopic policy (each action's reward as
            // its vector, the exact one-step-to-go set) where the floor is not.
            reason = clock.cut_reason();
            let myopic = myopic_set(model);
            let (value, prefix) = cut_value(model, &myopic, (1, h), ctx.gamma, clock)?;
            let sol = PerseusSolution {
                initial_value: value,
                prefix,
                rounds: Vec::new(),
                qmdp_decisions: qmdp_decisions(floor, 1, h),
                completion: None,
                steps: stored_steps(&[Vec::new(), myopic], h as usize, floor, Fill::Floor),
                selection: None,
                iterations: 0,
                improvement: 0.0,
                stop_reason: reason,
                belief_points: 0,
                steps_solved: Some(1),
                discount: ctx.gamma,
                horizon: Some(h),
                upper_bound: finite_upper(ctx),
                written_value: None,
            };
            on_iteration(model, &sol.as_checkpoint());
            sol
        }
    };
    if sol.steps_solved == Some(h)
        && sol.selection.is_none()
        && opts.select_fill
        && super::selection::applies(model)
    {
        let run = (opts.seed, ctx.gamma, opts.threads);
        sol = with_switch_selection(model, run, sol, floor, clock)?;
    }
    if reason != StopReason::HorizonReached {
        sol.stop_reason = reason;
    }
    sol.iterations = it;
    if !plans_bound_the_policy(&sol, h)
        && !clock.stop_flag().load(std::sync::atomic::Ordering::Relaxed)
    {
        // Within the time limit (the tree is cut at the deadline).
        clock.arm(model);
        let exact = super::written_value::written_value(model, &sol.steps, ctx.gamma);
        model.mgr.set_interrupt(None, None);
        // A belief error (the deadline, the node limit) leaves the estimate.
        if let Ok(Some((v, n))) = exact {
            sol.initial_value = v;
            sol.written_value = Some((v, n));
        }
        // The tree's beliefs are garbage.
        model.gc(&mut (&mut sol, &mut *qmdp, &mut *floor))?;
    }
    Ok(sol)
}

/// Whether `sol`'s `V(b0)` is the value of plans that its written policy
/// acts at least as well as (complete point backups, or a completion,
/// written as they are; the controller's choice of the best vector at each
/// belief does no worse than following the plans).
fn plans_bound_the_policy(sol: &PerseusSolution, h: u32) -> bool {
    let complete = sol.steps_solved.is_some_and(|k| k >= h);
    let switched = sol
        .selection
        .as_ref()
        .is_some_and(|s| matches!(s.chosen, Fill::Switch(j) if j < h));
    (complete && !switched) || sol.completion.is_some_and(|c| c.written)
}

/// A complete solve `sol`, with QMDP's vectors at its first decisions
/// instead where simulated episodes find that clearly better
/// ([`super::selection`]): point backups at too few or badly placed points
/// can act worse than QMDP (IPPC recon_1). Runs within the time left and
/// until a stop request.
fn with_switch_selection(
    model: &mut Model,
    (seed, gamma, threads): (u64, f64, usize),
    mut sol: PerseusSolution,
    floor: &[Vec<Vector>],
    clock: &Clock,
) -> AddResult<PerseusSolution> {
    let h = sol.steps.len();
    // by_togo[k]: the set with k steps to go (the zero set is not read).
    let by_togo: Vec<Vec<Vector>> = std::iter::once(Vec::new())
        .chain(sol.steps.iter().rev().cloned())
        .collect();
    let deadline = clock.grace().map(|t| std::time::Instant::now() + t);
    let Some(sel) = select(
        model,
        (seed, gamma, threads),
        (&by_togo, floor, h),
        (deadline, clock.stop_flag()),
    )?
    else {
        return Ok(sol);
    };
    if let Fill::Switch(k) = sel.chosen {
        // (Switch(h), the plans kept, writes the same steps and no QMDP.)
        sol.steps = stored_steps(&by_togo, h, floor, sel.chosen);
        sol.qmdp_decisions = qmdp_decisions(floor, k as usize, h as u32);
    }
    sol.selection = Some(sel);
    Ok(sol)
}

/// [`complete`](super::completion::complete)s a cut solve within most of the
/// time left ([`COMPLETION_SHARE`]; the rest is for the prefix bound if it
/// does not finish), or until a stop request. The plans replace the floor
/// only when every decision was completed and the comparison (which needs
/// enough episodes) finds them at least as good. Returns the
/// completion (`None` when it did not finish). The manager's interrupt is
/// cleared on return.
fn complete_cut(
    model: &mut Model,
    ctx: &mut Ctx,
    (by_togo, roots): (&mut Vec<Vec<Vector>>, &mut dyn add::Roots),
    (h, b0): (u32, &FactoredBelief),
    episodes: &FloorEpisodes,
    clock: &Clock,
) -> AddResult<Option<Completion>> {
    let deadline = clock
        .grace()
        .map(|t| std::time::Instant::now() + t.mul_f64(COMPLETION_SHARE));
    model.mgr.set_interrupt(deadline, Some(clock.stop_flag()));
    let solved = by_togo.len() - 1;
    let r = complete(model, ctx, (&mut *by_togo, roots), h as usize, b0, episodes);
    model.mgr.set_interrupt(None, None);
    let (added, comparison) = r?;
    if by_togo.len() < h as usize + 1 {
        // Out of time: the floor stays at every decision the point backups
        // did not reach.
        by_togo.truncate(solved + 1);
        return Ok(None);
    }
    let certified = initial_value(model, &by_togo[h as usize])?;
    // Plans are written only where the episodes compared them with the floor
    // and found them at least as good.
    let written = comparison.is_some_and(|c| !c.floor_wins());
    if !written {
        by_togo.truncate(solved + 1);
    }
    Ok(Some(Completion {
        decisions: added as u32,
        solved: solved as u32,
        written,
        certified: Some(certified),
        comparison,
    }))
}

/// The backups of a step at every point of `points` against `prev_set`, one
/// pass per element of `passes` (among the actions it lists; all when
/// `None`): per pass the new vectors in the points' order, on `workers` when
/// there are any (the same vectors); `None` when the step is cut short
/// (interrupted, the node limit, or a point without a vector).
fn step_backups(
    model: &mut Model,
    ctx: &Ctx,
    (workers, clock): (Option<&BackupWorkers>, &Clock),
    points: &[FactoredBelief],
    prev_set: &[Vector],
    proj: &mut Projections,
    passes: &[Option<&[usize]>],
) -> AddResult<Option<Vec<Vec<Vector>>>> {
    if clock.interrupted().is_some() {
        return Ok(None);
    }
    let results = match workers {
        Some(w) if points.len() > 1 && !ctx.tabled && (ctx.predictive || ctx.state_table) => {
            match unless_interrupted(w.backups(
                model,
                ctx,
                (points, clock),
                prev_set,
                proj,
                passes,
            ))? {
                Some(r) => r,
                None => return Ok(None),
            }
        }
        _ => {
            let mut by_pass = Vec::with_capacity(passes.len());
            for &only in passes {
                let mut r = Vec::with_capacity(points.len());
                for b in points {
                    if clock.interrupted().is_some() {
                        return Ok(None);
                    }
                    let x = backup_among(model, ctx, b, prev_set, proj, None, only);
                    match unless_interrupted(x)? {
                        Some(x) => r.push(x),
                        None => return Ok(None),
                    }
                }
                by_pass.push(r);
            }
            by_pass
        }
    };
    Ok(results
        .into_iter()
        .map(|r| r.into_iter().map(|(v, _)| v).collect())
        .collect())
}

/// Whether a time-limited solve should stop before a step with `after` of
/// the `h` steps to go left after it: when the step's `points` backups, the
/// completion of the `after` steps ([`COMPLETION_EPISODES`] backups each, at
/// `per_point` seconds per backup, the last step's) and the plans' episodes
/// (about as long as the floor's `episodes` over as many decisions) would take
/// more than the time left.
fn leaves_no_time_to_complete(
    clock: &Clock,
    (per_point, points): (Option<f64>, usize),
    episodes: &FloorEpisodes,
    (after, h): (u32, u32),
) -> bool {
    let (Some(left), Some(per_point)) = (clock.grace(), per_point) else {
        return false;
    };
    let backups = points + after as usize * COMPLETION_EPISODES;
    let plans = episodes.seconds * f64::from(after + 1) / f64::from(h);
    left.as_secs_f64() < per_point * backups as f64 + plans
}

/// The share of the time left that the floor's episodes may take.
const EPISODES_TIME_SHARE: f64 = 0.05;

/// The share of the time left at a cut that the completion may take.
const COMPLETION_SHARE: f64 = 0.8;

/// The reported lower bound of a finite-horizon solve whose longest set
/// solved, `solved`, has `done` of the `h` steps to go: its value at `b0` when
/// complete, else the open-loop-prefix bound ([`prefix`](super::prefix)), which
/// is a bound on the `h`-step optimum, computed in the time the driver keeps
/// back from the time limit ([`Clock::grace`]; not for models with information
/// rewards or action constraints: their plans cannot simply repeat an action;
/// there it stays the solved set's value, and the report says so).
fn cut_value(
    model: &mut Model,
    solved: &[Vector],
    (done, h): (usize, u32),
    gamma: f64,
    clock: &Clock,
) -> AddResult<(f64, Option<PrefixBound>)> {
    let time = clock.grace();
    if done as u32 >= h || !super::prefix::applies(model) {
        return Ok((initial_value(model, solved)?, None));
    }
    let p = prefix_bound(
        model,
        solved,
        h - done as u32,
        gamma,
        (time, clock.stop_flag()),
    )?;
    Ok((p.value, Some(p)))
}

/// The time the prefix bound keeps from a time limit (the selection of the
/// fill ends that much before it).
fn clock_prefix_share(clock: &Clock) -> std::time::Duration {
    clock.time_limit().map_or(std::time::Duration::ZERO, |t| {
        t.mul_f64(super::prefix::PREFIX_TIME_SHARE)
            .min(super::prefix::PREFIX_MOST_TIME)
    })
}

/// How many of the `h` decisions take the floor's vectors when `done` steps
/// to go are solved.
fn qmdp_decisions(floor: &[Vec<Vector>], done: usize, h: u32) -> u32 {
    let n = (done + 1..=h as usize)
        .filter(|&k| floor.get(k).is_some_and(|f| !f.is_empty()))
        .count();
    n as u32
}

/// The `keep` vectors of `set` that are best at the most points (in their
/// order in `set`); the counting stops at an interruption.
fn best_at_most_points(
    model: &mut Model,
    points: &[FactoredBelief],
    set: Vec<Vector>,
    keep: usize,
) -> AddResult<Vec<Vector>> {
    let mut wins = vec![0usize; set.len()];
    for b in points {
        match unless_interrupted(best_at(model, b, &set))? {
            Some((k, _)) => wins[k] += 1,
            None => break,
        }
    }
    let mut idx: Vec<usize> = (0..set.len()).collect();
    idx.sort_by_key(|&i| std::cmp::Reverse(wins[i]));
    idx.truncate(keep);
    idx.sort_unstable();
    Ok(idx.into_iter().map(|i| set[i].clone()).collect())
}

/// The best upper bound at `b0` of a finite-horizon solve: the QMDP figure (or
/// the cut MDP solve's), or the fast informed bound, the smaller, with its
/// kind.
fn finite_upper(ctx: &Ctx) -> Option<(f64, UpperKind)> {
    smaller(
        smaller(
            ctx.upper_qmdp.map(|u| (u, UpperKind::Qmdp)),
            ctx.upper_cut.map(|u| (u, UpperKind::QmdpCut)),
        ),
        ctx.upper_fib.map(|u| (u, UpperKind::Fib)),
    )
}
