//! SPUDD-style symbolic value iteration.
//!
//! Infinite horizon (SPUDD semantics): starting from `V_0 = 0`, back up until the
//! sup-norm change is at most the tolerance, then do one more sweep for the policy;
//! ties go to the last-declared action. With a horizon (always when the discount is
//! 1), exactly `H` backups from `V_0 = 0`, keeping the policy of every step to go
//! (a non-stationary policy). `max_error` merges value leaves within that distance
//! after every backup (APRICODD); the reported error bound accounts for it.
//! Backups run on diagrams, or on dense tables where the values do not
//! compress ([`super::dense_backup`]). With `reachable`, each value, its
//! policy and the intermediate results of its regressions are simplified on
//! the states its decision can meet ([`super::reach`]).

use std::cell::RefCell;

use add::{Add, AddError, AddResult};

use super::backup::{q_function_merging, Regression};
use super::dense_backup::{BackupMode, DenseBackups, DIAGRAM_SHARE};
use super::parallel_backup::{bellman_until, Workers};
use super::reach::{Reachable, REACH_BUDGET};
use super::{peak_memory_bytes, Clock, Limits, ProgressEvent, Report, SolveError, StopReason};
use crate::model::Model;
use crate::policy::{PolicyError, PolicyFile, SolverInfo};

/// Options of the MDP solver.
#[derive(Clone, Debug, Default)]
pub struct MdpOptions {
    /// Override the file's discount.
    pub discount: Option<f64>,
    /// Override the file's horizon (`Some(None)`: solve as infinite horizon).
    pub horizon: Option<Option<u32>>,
    /// Override the file's tolerance.
    pub tolerance: Option<f64>,
    /// Merge value leaves within this distance after each backup.
    pub max_error: Option<f64>,
    /// Also merge within `max_error` inside each backup: every intermediate
    /// result of the regressions' eliminations
    /// ([`crate::model::sum_over_next_merging`]; ignored with synchronic arcs,
    /// where the error of such merges is not bounded that way). For models where
    /// an exact backup does not fit (IPPC sysadmin_3); slower where it does.
    pub merge_inside: bool,
    /// Threads for the backups (0 or 1: the caller's only; see
    /// the `workers` module).
    pub threads: usize,
    /// Diagram or dense-table backups ([`super::dense_backup`]).
    pub backups: BackupMode,
    /// Finite horizon: the most value nodes kept besides the newest value
    /// (`None`: [`KEPT_VALUE_NODES`]).
    pub kept_value_nodes: Option<usize>,
    /// Solve only for the states reachable from the initial state
    /// ([`super::reach`]): each step's value and policy are exact on the
    /// states reachable by its decision (every reachable state when the
    /// horizon is infinite), and unspecified elsewhere.
    pub reachable: bool,
    /// Finite horizons: also keep every action's Q-function of each decision
    /// step ([`MdpSolution::q`]; exact where the step's value is), fewest
    /// steps to go dropped first past [`KEPT_Q_NODES`]. A POMDP solve takes
    /// its anytime floor from them (QMDP's vectors).
    pub q_functions: bool,
}

/// With [`MdpOptions::q_functions`], the most nodes (summed over steps) of the
/// Q-functions kept.
pub const KEPT_Q_NODES: usize = 4_000_000;

/// The result of value iteration.
#[derive(Clone, Debug)]
pub struct MdpSolution {
    /// `(value, policy)` per decision step: one for a stationary policy, else
    /// `steps[t]` for decision `t` (with `H - t` steps to go). The value of
    /// `steps[0]` is always there; those of later steps are dropped, fewest
    /// steps to go first, when the values kept would pass
    /// [`KEPT_VALUE_NODES`].
    pub steps: Vec<(Option<Add>, Add)>,
    /// Iterations: for a converged infinite-horizon solve, the backups until the
    /// change was within tolerance (SPUDD's count; the policy sweep after them is
    /// not counted); otherwise the backups performed.
    pub iterations: u64,
    /// Sup-norm change of the last backup.
    pub bellman_error: f64,
    /// Whether the solve converged (or did all its backups).
    pub stop_reason: StopReason,
    /// Bound on the sup-norm distance of the value to the optimum.
    pub error_bound: Option<f64>,
    /// Discount used.
    pub discount: f64,
    /// Horizon used.
    pub horizon: Option<u32>,
    /// Tolerance used.
    pub tolerance: f64,
    /// Backups computed on dense tables ([`super::dense_backup`]).
    pub dense_backups: u64,
    /// With [`MdpOptions::reachable`]: the states where the first step's value
    /// and policy hold (0/1 over current-state variables), and the number of
    /// states reachable at all (within the horizon).
    pub reachable: Option<(Add, f64)>,
    /// A finite horizon cut before it (`iterations` of the horizon's steps
    /// to go) with [`MdpOptions::reachable`]: the states where `steps[0]`'s
    /// value (the longest computed) holds, those reachable at the decision
    /// it serves; `None` where it holds at every state.
    pub longest_care: Option<Add>,
    /// The same cut solve: per decision `t` before the one `steps[0]`'s
    /// value serves, the states reachable at `t` (`None`: every state; empty
    /// when not cut or without `reachable`). The diagrams live until the
    /// manager's next collection, like `longest_care`.
    pub first_cares: Vec<Option<Add>>,
    /// With [`MdpOptions::q_functions`]: per decision step `t`, every action's
    /// `Q_{H-t}^a = R_a + γ T_a V_{H-t-1}` (`None` where not computed or
    /// dropped); otherwise empty.
    pub q: Vec<Option<Vec<Add>>>,
}

impl MdpSolution {
    /// Whether the stopping criterion was met.
    pub fn converged(&self) -> bool {
        matches!(
            self.stop_reason,
            StopReason::Converged | StopReason::HorizonReached
        )
    }

    /// The policy file of this solution (`options`: the solve's options as
    /// given, recorded for reproducibility).
    pub fn to_policy(
        &self,
        model: &Model,
        options: Vec<(String, String)>,
    ) -> Result<PolicyFile, PolicyError> {
        let solver = SolverInfo {
            algorithm: "spudd".to_string(),
            iterations: self.iterations,
            bellman_error: self.bellman_error.is_finite().then_some(self.bellman_error),
            converged: self.converged(),
            stop_reason: self.stop_reason.describe().to_string(),
            error_bound: self.error_bound,
            options,
            initial_value: None,
            upper_bound: None,
            upper_bound_kind: None,
        };
        PolicyFile::for_mdp(model, &self.steps, (self.discount, self.horizon), solver)
    }
}

/// The most nodes (summed over steps) the values of a finite-horizon solve
/// keep besides the newest: beyond that, older values are dropped, fewest
/// steps to go first (their policies stay). Values that do not compress
/// (sysadmin_3: 2 million nodes per step) would otherwise fill memory and the
/// policy file 40 times over.
pub const KEPT_VALUE_NODES: usize = 4_000_000;

/// `max |f - g|`.
fn sup_distance(model: &mut Model, f: Add, g: Add) -> Result<f64, AddError> {
    model.mgr.max_abs_difference(f, g)
}

/// Runs value iteration on `model` (its observations, if any, are ignored: this
/// also computes the QMDP bound of a POMDP).
pub fn solve(
    model: &mut Model,
    opts: &MdpOptions,
    limits: &Limits,
    progress: &mut dyn FnMut(&ProgressEvent),
) -> Result<MdpSolution, SolveError> {
    let (gamma, horizon) = super::discount_and_horizon(model, opts.discount, opts.horizon)?;
    let tolerance = opts.tolerance.unwrap_or(model.tolerance);
    let delta = opts.max_error.unwrap_or(0.0);
    if delta < 0.0 || delta.is_nan() {
        return Err(SolveError::Options(format!(
            "--max-error {delta} must be >= 0"
        )));
    }
    let merge = Merge {
        delta,
        inside: if opts.merge_inside && delta > 0.0 {
            if model.has_synchronic_arcs()? {
                return Err(SolveError::Options(
                    "merging inside backups needs CPTs without synchronic arcs".into(),
                ));
            }
            delta
        } else {
            0.0
        },
    };
    let tables = match opts.backups {
        BackupMode::Diagrams => None,
        _ if merge.inside > 0.0 => None,
        _ => DenseBackups::new(model)?,
    };
    if opts.backups == BackupMode::Dense && tables.is_none() {
        return Err(SolveError::Options(format!(
            "dense backups need at most {} states, rewards of the current state only, \
             and no merging inside backups",
            super::dense_backup::DENSE_STATES
        )));
    }
    let dense = RefCell::new(Dense {
        on: opts.backups == BackupMode::Dense,
        auto: opts.backups == BackupMode::Auto,
        tables,
        count: 0,
    });
    let clock = Clock::start(limits.clone());
    clock.arm(model);
    let r = std::thread::scope(|scope| {
        let workers = if opts.threads > 1 && model.actions.len() > 1 {
            Some(Workers::start(scope, model, opts.threads, &clock)?)
        } else {
            None
        };
        let run = Run {
            gamma,
            merge,
            clock: &clock,
            workers: workers.as_ref(),
            threads: opts.threads.max(1),
            dense: &dense,
            kept_value_nodes: opts.kept_value_nodes.unwrap_or(KEPT_VALUE_NODES),
            q_functions: opts.q_functions && horizon.is_some(),
        };
        let reach = if opts.reachable {
            // Finite horizon: decisions 0..H-1 need layers up to H - 1.
            let steps = horizon.map(|h| h.saturating_sub(1) as usize);
            // Cut short (a limit or a stop): the solve goes on for all states,
            // or stops at its first check.
            let r = Reachable::compute(model, steps, Some(REACH_BUDGET));
            let r = match r {
                Err(AddError::BuildLimit { .. }) => Ok(None),
                r => super::unless_interrupted(r),
            };
            let mut r = r?;
            // Its intermediate diagrams are garbage now (all of the manager's
            // nodes when it ran out of them).
            model.gc(&mut r.as_mut().map(Reachable::roots))?;
            if r.is_none() {
                progress(&ProgressEvent {
                    iteration: 0,
                    bellman_error: f64::INFINITY,
                    value_nodes: 0,
                    policy_nodes: 0,
                    elapsed: clock.elapsed(),
                    value: None,
                    note: format!(
                        "reachable states not computed (a limit, or more than {REACH_BUDGET} \
                         node constructions): solving for all states"
                    ),
                    initial_value: None,
                });
            }
            r
        } else {
            None
        };
        match horizon {
            Some(h) => finite(model, &run, h, tolerance, reach, progress),
            None => infinite(model, &run, tolerance, reach, progress),
        }
    });
    let r = r.map(|mut s| {
        s.dense_backups = dense.borrow().count;
        s
    });
    model.mgr.set_interrupt(None, None);
    r
}

/// What every backup of one solve needs.
struct Run<'a> {
    gamma: f64,
    merge: Merge,
    clock: &'a Clock,
    workers: Option<&'a Workers>,
    threads: usize,
    dense: &'a RefCell<Dense>,
    kept_value_nodes: usize,
    q_functions: bool,
}

/// Dense backups through one solve.
struct Dense {
    /// Backups are dense from now on.
    on: bool,
    /// Whether to move to dense backups once a diagram backup costs more.
    auto: bool,
    /// `None` when the model is too large for them.
    tables: Option<DenseBackups>,
    /// Dense backups done.
    count: u64,
}

/// One Bellman backup of `v` (`None` when stopped): dense when the solve has
/// moved to dense backups; otherwise on diagrams, within the work of a dense
/// backup when that is an option (`auto`), and dense from then on when that
/// budget does not suffice. With the value, the policy and the largest error
/// of merges inside, `max |V' - v|` when a dense backup knew `v`'s table.
type Backup = (Add, Add, f64, Option<f64>);

fn backup(
    model: &mut Model,
    v: Add,
    run: &Run,
    care: Option<Add>,
) -> Result<Option<Backup>, AddError> {
    let clock = run.clock;
    let stop = || clock.interrupted().is_some();
    let mut guard = run.dense.borrow_mut();
    let d = &mut *guard;
    let mut budget = None;
    if let Some(t) = d.tables.as_mut() {
        if d.on || d.auto {
            // `None`: this value's regressions do not fit dense tables.
            if let Some(cost) = t.cost(model, v)? {
                if d.on {
                    d.count += 1;
                    let r = t.backup(model, v, run.gamma, run.threads, &stop)?;
                    return Ok(r.map(|(v, p, c)| (v, p, 0.0, c)));
                }
                budget = Some(cost / DIAGRAM_SHARE / run.threads as u64);
            }
        }
        // The diagrams compute the next value: a table kept from an earlier
        // dense backup would not be its table.
        t.forget();
    }
    let r = bellman_until(
        model,
        v,
        run.gamma,
        Regression {
            eps: run.merge.inside,
            care,
        },
        &stop,
        run.workers,
        budget,
    );
    if let (Err(AddError::BuildLimit { .. }), Some(t)) = (&r, d.tables.as_mut()) {
        d.on = true;
        d.count += 1;
        let r = t.backup(model, v, run.gamma, run.threads, &stop)?;
        return Ok(r.map(|(v, p, c)| (v, p, 0.0, c)));
    }
    Ok(r?.map(|(v, p, e)| (v, p, e, None)))
}

/// Leaf merging: of the new value after each backup (`delta`, APRICODD), and of
/// the intermediate results inside the backup (`inside`; 0: none).
#[derive(Clone, Copy)]
struct Merge {
    delta: f64,
    inside: f64,
}

/// [`sweep`] that treats an interrupted operation as a stop.
fn sweep_or_stop(
    model: &mut Model,
    v: Add,
    run: &Run,
    care: Option<Add>,
) -> Result<Option<Sweep>, AddError> {
    Ok(super::unless_interrupted(sweep(model, v, run, care))?.flatten())
}

struct Sweep {
    value: Add,
    policy: Add,
    change: f64,
    approx: f64,
}

/// One backup of `v` with optional leaf merging; `None` when stopped. With a
/// `care` set (0/1), the change is measured there, and the new value and
/// policy are simplified on it ([`add::Manager::simplify_on`]).
fn sweep(
    model: &mut Model,
    v: Add,
    run: &Run,
    care: Option<Add>,
) -> Result<Option<Sweep>, AddError> {
    let delta = run.merge.delta;
    let Some((mut nv, mut pol, inner_err, change)) = backup(model, v, run, care)? else {
        return Ok(None);
    };
    let change = match (care, change) {
        (Some(c), _) => {
            let a = model.mgr.times(nv, c)?;
            let b = model.mgr.times(v, c)?;
            sup_distance(model, a, b)?
        }
        (None, Some(c)) => c,
        (None, None) => sup_distance(model, nv, v)?,
    };
    let backed_up = nv;
    // Simplified first, so that merging sees only the leaves of states that
    // matter.
    if let Some(c) = care {
        nv = model.mgr.simplify_on(nv, c)?;
        pol = model.mgr.simplify_on(pol, c)?;
    }
    let mut approx = inner_err;
    if delta > 0.0 {
        let (a, e) = model.mgr.approximate(nv, delta, &[])?;
        nv = a;
        approx += e;
    }
    if nv != backed_up {
        // A table kept from a dense backup is not this value's.
        if let Some(t) = run.dense.borrow_mut().tables.as_mut() {
            t.forget();
        }
    }
    Ok(Some(Sweep {
        value: nv,
        policy: pol,
        change,
        approx,
    }))
}

fn event(
    model: &mut Model,
    it: u64,
    err: f64,
    v: Add,
    p: Add,
    clock: &Clock,
    note: String,
) -> ProgressEvent {
    // A traversal that builds no diagram (it leaves the manager as it was).
    let cur = model.current_vars();
    let value = model
        .mgr
        .sum_of_products(model.init, &[v], &cur)
        .ok()
        .map(|x| x[0]);
    ProgressEvent {
        iteration: it,
        bellman_error: err,
        value_nodes: model.mgr.node_count(v).unwrap_or(0),
        policy_nodes: model.mgr.node_count(p).unwrap_or(0),
        elapsed: clock.elapsed(),
        value,
        note,
        initial_value: initial_value(model, v),
    }
}

/// `E_init[V]`, computed without building diagrams (`None` if it fails).
fn initial_value(model: &Model, v: Add) -> Option<f64> {
    let cur = model.current_vars();
    let e = model.mgr.sum_of_products(model.init, &[v], &cur).ok()?;
    e.first().copied()
}

fn infinite(
    model: &mut Model,
    run: &Run,
    tolerance: f64,
    mut reach: Option<Reachable>,
    progress: &mut dyn FnMut(&ProgressEvent),
) -> Result<MdpSolution, SolveError> {
    let (gamma, merge, clock) = (run.gamma, run.merge, run.clock);
    let mut v = model.mgr.zero();
    let mut pol = model.mgr.zero();
    let mut it = 0u64;
    let mut err = f64::INFINITY;
    let mut max_approx = 0.0f64;
    let mut reason = None;
    while reason.is_none() {
        if let Some(r) = clock.interrupted() {
            reason = Some(r);
            break;
        }
        if clock.out_of_iterations(it) {
            reason = Some(StopReason::IterationLimit);
            break;
        }
        // Every reachable state: the last layer is closed.
        let care = reach.as_ref().and_then(|r| r.care(usize::MAX));
        let Some(s) = sweep_or_stop(model, v, run, care)? else {
            reason = Some(clock.cut_reason());
            break;
        };
        it += 1;
        v = s.value;
        pol = s.policy;
        err = s.change;
        max_approx = max_approx.max(s.approx);
        let ev = event(model, it, err, v, pol, clock, String::new());
        progress(&ev);
        // With merging, successive changes obey c_{n+1} <= 2 delta + gamma c_n, so
        // they need not fall below 2 delta / (1 - gamma): stop there (APRICODD);
        // the reported error bound accounts for it.
        // (delta: the merge's largest change; merges inside add theirs.)
        let a = merge.delta.max(max_approx);
        let threshold = if a > 0.0 && gamma < 1.0 {
            tolerance.max(2.0 * a / (1.0 - gamma) * 1.01)
        } else {
            tolerance
        };
        if err <= threshold {
            // One more sweep for the policy (SPUDD).
            let Some(s) = sweep_or_stop(model, v, run, care)? else {
                reason = Some(clock.cut_reason());
                break;
            };
            it += 1;
            v = s.value;
            pol = s.policy;
            err = s.change;
            max_approx = max_approx.max(s.approx);
            let ev = event(model, it, err, v, pol, clock, "policy sweep".into());
            progress(&ev);
            reason = Some(StopReason::Converged);
        }
        model.gc(&mut (&mut v, &mut pol, reach.as_mut().map(Reachable::roots)))?;
    }
    // ||V - V*|| <= (gamma * change + delta) / (1 - gamma).
    let bound =
        (err.is_finite() && gamma < 1.0).then(|| (gamma * err + max_approx) / (1.0 - gamma));
    // Like SPUDD, count the iterations to convergence, not the policy sweep.
    let reason = reason.unwrap_or(StopReason::Converged);
    let iterations = if reason == StopReason::Converged {
        it - 1
    } else {
        it
    };
    let reachable = reach_summary(reach.as_ref(), usize::MAX);
    Ok(MdpSolution {
        steps: vec![(Some(v), pol)],
        iterations,
        bellman_error: err,
        stop_reason: reason,
        error_bound: bound,
        discount: gamma,
        horizon: None,
        tolerance,
        dense_backups: 0,
        reachable,
        longest_care: None,
        first_cares: Vec::new(),
        q: Vec::new(),
    })
}

fn finite(
    model: &mut Model,
    run: &Run,
    h: u32,
    tolerance: f64,
    mut reach: Option<Reachable>,
    progress: &mut dyn FnMut(&ProgressEvent),
) -> Result<MdpSolution, SolveError> {
    let (gamma, clock) = (run.gamma, run.clock);
    // by_togo[k-1] = (V_k, pi_k): k steps to go (V_k dropped past the budget).
    let mut by_togo: Vec<(Option<Add>, Add)> = Vec::with_capacity(h as usize);
    let mut kept: Vec<usize> = Vec::with_capacity(h as usize);
    let mut v = model.mgr.zero();
    let mut err = f64::INFINITY;
    let mut total_approx = 0.0;
    let mut reason = StopReason::HorizonReached;
    // qs[k-1]: the Q-functions with k steps to go (with `run.q_functions`).
    let mut qs: Vec<Option<Vec<Add>>> = Vec::new();
    let mut q_nodes: Vec<usize> = Vec::new();
    for k in 1..=h {
        if let Some(r) = clock.interrupted() {
            reason = r;
            break;
        }
        if clock.out_of_iterations(u64::from(k - 1)) {
            reason = StopReason::IterationLimit;
            break;
        }
        // V_k serves decision H - k.
        let care = reach.as_ref().and_then(|r| r.care((h - k) as usize));
        let Some(s) = sweep_or_stop(model, v, run, care)? else {
            reason = clock.cut_reason();
            break;
        };
        // Q_k^a from V_{k-1}, before V_k replaces it; not where one action's
        // would already pass the budget (values that do not compress, solved
        // on dense tables: IPPC sysadmin_3's are 2 million nodes).
        let mut cut = false;
        let actions = model.actions.len();
        if run.q_functions && model.mgr.node_count(v)?.saturating_mul(actions) <= KEPT_Q_NODES {
            match super::unless_interrupted(q_functions(model, v, gamma, care))? {
                Some(q) => {
                    q_nodes.push(model.mgr.node_count_many(&q)?);
                    qs.push(Some(q));
                }
                None => cut = true,
            }
            let mut total: usize = q_nodes.iter().sum();
            for (i, n) in q_nodes.iter_mut().enumerate() {
                if total <= KEPT_Q_NODES {
                    break;
                }
                if qs[i].take().is_some() {
                    total -= *n;
                    *n = 0;
                }
            }
        }
        v = s.value;
        err = s.change;
        total_approx += s.approx * gamma.powi(0);
        by_togo.push((Some(s.value), s.policy));
        kept.push(model.mgr.node_count(s.value)?);
        // The newest value stays; older ones go, oldest first, past the budget.
        let mut total: usize = kept[..kept.len() - 1].iter().sum();
        for (i, n) in kept.iter_mut().enumerate().take(by_togo.len() - 1) {
            if total <= run.kept_value_nodes {
                break;
            }
            if by_togo[i].0.take().is_some() {
                total -= *n;
                *n = 0;
            }
        }
        let ev = event(
            model,
            u64::from(k),
            err,
            s.value,
            s.policy,
            clock,
            format!("{k} of {h} steps to go"),
        );
        progress(&ev);
        model.gc(&mut (
            &mut v,
            &mut by_togo,
            &mut qs,
            reach.as_mut().map(Reachable::roots),
        ))?;
        if cut {
            // V_k is done; its Q-functions were cut short.
            reason = clock.cut_reason();
            break;
        }
    }
    let done = by_togo.len();
    let reachable = reach_summary(reach.as_ref(), 0);
    let longest_care = match reach.as_ref() {
        Some(r) if done >= 1 && done < h as usize => r.care(h as usize - done),
        _ => None,
    };
    // (No diagram operation here: a solve cut by its deadline is still armed.)
    let first_cares = match reach.as_ref() {
        Some(r) if done < h as usize => (0..h as usize - done).map(|t| r.care(t)).collect(),
        _ => Vec::new(),
    };
    if done == 0 {
        let zero = model.mgr.zero();
        by_togo.push((Some(zero), zero));
    }
    // Decision t has H - t steps to go; missing long horizons reuse the longest
    // policy computed (a receding-horizon fallback when interrupted).
    let longest = *by_togo.last().expect("non-empty");
    let steps: Vec<(Option<Add>, Add)> = (0..h as usize)
        .map(|t| {
            let togo = h as usize - t;
            if togo <= by_togo.len() {
                by_togo[togo - 1]
            } else {
                longest
            }
        })
        .collect();
    let q = match run.q_functions {
        true => (0..h as usize)
            .map(|t| qs.get(h as usize - t - 1).cloned().flatten())
            .collect(),
        false => Vec::new(),
    };
    Ok(MdpSolution {
        steps,
        q,
        iterations: done as u64,
        bellman_error: err,
        stop_reason: reason,
        error_bound: (reason == StopReason::HorizonReached).then_some(total_approx),
        discount: gamma,
        horizon: Some(h),
        tolerance,
        dense_backups: 0,
        reachable,
        longest_care,
        first_cares,
    })
}

/// The greatest value of any of `fs` on the states of `care` (0/1 over the
/// current variables; every state when `None`), as the report's `value_max`
/// is taken over a reachable layer.
pub(crate) fn greatest_on(model: &mut Model, fs: &[Add], care: Option<Add>) -> AddResult<f64> {
    let m = &mut model.mgr;
    let below = m.constant(f64::NEG_INFINITY)?;
    let mut best = f64::NEG_INFINITY;
    for &f in fs {
        let g = match care {
            Some(c) => m.ite(c, f, below)?,
            None => f,
        };
        best = best.max(m.leaf_max(g)?);
    }
    Ok(best)
}

/// Every action's `R_a + γ T_a v` (exact on `care`, simplified there).
fn q_functions(model: &mut Model, v: Add, gamma: f64, care: Option<Add>) -> AddResult<Vec<Add>> {
    let vp = model.mgr.rename(v, &model.prime_map())?;
    let reg = Regression { eps: 0.0, care };
    (0..model.actions.len())
        .map(|a| Ok(q_function_merging(model, a, vp, gamma, reg)?.0))
        .collect()
}

/// [`MdpSolution::reachable`]: layer `first` (the first decision's states)
/// and the number of states in the last layer.
fn reach_summary(reach: Option<&Reachable>, first: usize) -> Option<(Add, f64)> {
    reach.map(|r| (r.layer(first), r.states))
}

impl MdpSolution {
    /// The report of an MDP solution.
    pub fn report(&self, model: &mut Model, seconds: f64) -> AddResult<Report> {
        let sol = self;
        let (v, p) = sol.steps[0];
        // The solver always keeps the first step's value.
        let v = v.ok_or_else(|| AddError::Invalid("the first step has no value".into()))?;
        let cur = model.current_vars();
        let states = model.state_count() as f64;
        let m = &mut model.mgr;
        let init_value = m.mul_sum_out(model.init, v, &cur)?;
        // Over every state, or over the first decision's reachable ones.
        let (total, states, value_min, value_max) = match sol.reachable {
            None => (m.sum_out(v, &cur)?, states, m.leaf_min(v)?, m.leaf_max(v)?),
            Some((care, _)) => {
                let n = m.sum_out(care, &cur)?;
                let n = m.constant_value(n)?.unwrap_or(f64::NAN);
                let (hi, lo) = (m.constant(f64::INFINITY)?, m.constant(f64::NEG_INFINITY)?);
                let above = m.ite(care, v, hi)?;
                let below = m.ite(care, v, lo)?;
                (
                    m.mul_sum_out(care, v, &cur)?,
                    n,
                    m.leaf_min(above)?,
                    m.leaf_max(below)?,
                )
            }
        };
        Ok(Report {
            iterations: sol.iterations,
            bellman_error: sol.bellman_error,
            value_nodes: m.node_count(v)?,
            policy_nodes: m.node_count(p)?,
            initial_value: m.constant_value(init_value)?.unwrap_or(f64::NAN),
            value_min,
            value_max,
            value_mean: m.constant_value(total)?.unwrap_or(f64::NAN) / states,
            seconds,
            peak_memory_bytes: peak_memory_bytes(),
            converged: sol.converged(),
            stop_reason: sol.stop_reason.describe().to_string(),
            error_bound: sol.error_bound,
            discount: sol.discount,
            horizon: sol.horizon,
            vectors: None,
            vector_nodes: None,
            belief_points: None,
            steps_solved: None,
            dense_backups: Some(sol.dense_backups),
            reachable_states: sol.reachable.map(|(_, n)| n),
            initial_value_meaning: None,
            written_value_beliefs: None,
            written_lower_bound: None,
            rounds: Vec::new(),
            plateau: None,
            selection: None,
            upper_bound: None,
            upper_bound_kind: None,
            gap: None,
            relative_gap: None,
            series: Vec::new(),
        })
    }
}
