//! Upper bounds on the optimal value `V*(b0)`, beside the lower bound of the
//! vectors, so a solve can say how far its policy may be from optimal.
//!
//! - **QMDP**: the value of the fully observable MDP, whose agent knows the state
//!   (and so collects every information reward); any model
//!   ([`super::qmdp::Qmdp::upper_at_b0`]). A finite horizon whose MDP solve
//!   is cut after `k` steps to go (the time limit's share) still gets one,
//!   looser: the greatest reward at each of the first `H - k` decisions, then
//!   the greatest `k`-step value where it holds (`qmdp_cut`,
//!   [`super::qmdp::Qmdp::upper_cut`]).
//! - **FIB** (fast informed bound, Hauskrecht 2000): per action a vector with
//!   `alpha_a(s) = R_a(s) + IRmax(s) + gamma sum_o max_a' sum_s' T O alpha_a'(s')`,
//!   iterated from the QMDP Q-functions (every iterate stays an upper bound;
//!   the pointwise minimum is kept). Tighter than QMDP: the agent observes
//!   before choosing, not the state.
//! - **Sawtooth** (as in HSVI and SARSOP): corner values `c(s) = max_a
//!   alpha_a(s)` and upper values `v_i` at belief points `b_i`,
//!   `U(b) = min(c.b, min_i c.b + (v_i - c.b_i) min_{s: b_i(s) > 0} b(s)/b_i(s))`,
//!   refined by Bellman backups of `U` at the points with exact (joint)
//!   posteriors: `v_i <- min(v_i, max_a R(b_i, a) + IR(b_i) + gamma sum_o
//!   P(o | b_i, a) U(b_i^{a,o}))`. Each backup keeps `v_i >= V*(b_i)`, so `U`
//!   stays an upper bound while it tightens.
//!
//! FIB and the sawtooth need the model as sparse flat tables ([`FlatTables`]):
//! at most [`MAX_TABLE_STATES`] joint states and [`MAX_TABLE_ENTRIES`] nonzero
//! entries of `T * O` per action.
//! The sawtooth's refinement does a bounded amount of work per iteration
//! ([`WORK_PER_REFINEMENT`] table entries), visiting the points in turn, so the
//! bound is deterministic and its cost stays a fraction of the solve's.

use add::AddResult;

use super::flat_tables::FlatTables;
use crate::model::Model;
use crate::solve::factored::FactoredBelief;

/// Most joint states for FIB and the sawtooth bound.
pub(super) const MAX_TABLE_STATES: u128 = 1 << 14;

/// Most nonzero entries of an action's `T * O` over (states, next states,
/// observations) for FIB and the sawtooth bound (as many as the dense tables
/// of before could hold, so every model that had them still has).
pub(super) const MAX_TABLE_ENTRIES: usize = 1 << 22;

/// Table entries the sawtooth refinement may visit per call (one Perseus
/// iteration): about a millisecond.
pub(super) const WORK_PER_REFINEMENT: u64 = 100_000;

/// Table entries the final refinement of a solve may visit.
pub(super) const FINAL_REFINEMENT: u64 = 5_000_000;

/// Most FIB sweeps (it stops earlier once a sweep changes nothing by more
/// than the tolerance, or after [`FIB_WORK`] table entries).
const FIB_SWEEPS: usize = 2000;

/// Table entries (times actions) that FIB may visit in all.
const FIB_WORK: u64 = 100_000_000;

/// Which bound a figure is.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum UpperKind {
    /// The fully observable MDP's value.
    Qmdp,
    /// A finite horizon's MDP solve cut after `k` steps to go: the greatest
    /// rewards at the first decisions, then the greatest of its `k`-step
    /// values ([`super::qmdp::Qmdp::upper_cut`]).
    QmdpCut,
    /// The fast informed bound.
    Fib,
    /// The sawtooth bound over belief points.
    Sawtooth,
}

impl UpperKind {
    /// A short name.
    pub fn name(self) -> &'static str {
        match self {
            UpperKind::Qmdp => "qmdp",
            UpperKind::QmdpCut => "qmdp_cut",
            UpperKind::Fib => "fib",
            UpperKind::Sawtooth => "sawtooth",
        }
    }
}

/// A sparse belief: `(state, probability)` with probability > 0.
type Sparse = Vec<(u32, f64)>;

/// The sawtooth upper bound of a solve (FIB corners and belief points).
pub(super) struct Sawtooth {
    tables: FlatTables,
    gamma: f64,
    /// `c(s)`.
    corners: Vec<f64>,
    /// `(b_i, v_i)`; the first is the initial belief.
    points: Vec<(Sparse, f64)>,
    /// With values known at start ([`Model::start_beliefs`]), the start
    /// beliefs, unnormalised: the bound at the start is the sum of `U` at
    /// each (the bound is homogeneous). Empty otherwise.
    starts: Vec<Sparse>,
    /// `c.b_i` of each point.
    corner_values: Vec<f64>,
    /// The next point to refine.
    cursor: usize,
    /// Whether any backup lowered a point below its corner interpolation.
    refined: bool,
}

impl Sawtooth {
    /// FIB from `q` (the QMDP Q-functions as dense vectors, one per action, or
    /// empty: then from the largest reward forever), and the sawtooth with the
    /// initial belief as its first point. `None` when the model is too large
    /// for flat tables.
    #[allow(clippy::needless_range_loop)] // states index several tables
    pub(super) fn new(
        model: &mut Model,
        gamma: f64,
        q: &[Vec<f64>],
        (tol, threads): (f64, usize),
    ) -> AddResult<Option<Sawtooth>> {
        let Some(tables) = FlatTables::build(
            model,
            MAX_TABLE_STATES,
            MAX_TABLE_ENTRIES,
            super::flat_tables::JOINT_BUILD_BUDGET,
        )?
        else {
            return Ok(None);
        };
        let (ns, na, no) = (tables.states, tables.actions.len(), tables.observations);
        let mut alpha: Vec<Vec<f64>> = if q.len() == na {
            q.to_vec()
        } else {
            let rmax = tables
                .actions
                .iter()
                .flat_map(|t| t.reward.iter().zip(&tables.ir_max).map(|(r, i)| r + i))
                .fold(f64::NEG_INFINITY, f64::max);
            vec![vec![rmax / (1.0 - gamma); ns]; na]
        };
        // The budget counts each (state, successor) pair as visiting every
        // observation (the cost of dense rows), as before the tables were
        // sparse, so small models sweep as many times as then. (Counting the
        // nonzero entries instead, on the models that only sparse tables
        // admit, gave TagAvoid.pomdpx more sweeps and refinements and a
        // tighter bound, 0.24 against 0.87, but trials that found worse
        // points: V(b0) -7.451 against -6.579 by default, -6.724 against
        // -6.203 with `--trials 100`, both with `--time-limit 60`.)
        let pairs: u64 = tables
            .actions
            .iter()
            .flat_map(|t| t.next.iter().map(|r| r.len() as u64))
            .sum();
        let per_sweep = pairs * (no * na) as u64;
        let threads = sweep_threads(threads, per_sweep);
        let mut work = 0u64;
        for _ in 0..FIB_SWEEPS {
            if work + per_sweep > FIB_WORK && work > 0 {
                break;
            }
            work += per_sweep;
            let by_state = by_state(&alpha, ns);
            let sweeps = on_threads(threads, na, |a| fib_sweep(&tables, a, gamma, &by_state));
            // Every iterate is an upper bound: keep the smaller.
            let mut change = 0.0f64;
            for (al, row) in alpha.iter_mut().zip(sweeps) {
                for (v, x) in al.iter_mut().zip(row) {
                    if x < *v {
                        change = change.max(*v - x);
                        *v = x;
                    }
                }
            }
            if change <= tol {
                break;
            }
        }
        let corners: Vec<f64> = (0..ns)
            .map(|s| {
                alpha
                    .iter()
                    .map(|al| al[s])
                    .fold(f64::NEG_INFINITY, f64::max)
            })
            .collect();
        let b0 = sparse(&FlatTables::dense(model, model.init)?);
        let v0 = dot(&b0, &corners);
        let mut starts = Vec::new();
        for f in model.start_beliefs()? {
            starts.push(sparse(&FlatTables::dense(model, f)?));
        }
        Ok(Some(Sawtooth {
            tables,
            gamma,
            corners,
            points: vec![(b0, v0)],
            corner_values: vec![v0],
            starts,
            cursor: 0,
            refined: false,
        }))
    }

    /// The bound at the initial belief (with values known at start, the sum
    /// over the start beliefs), and which bound it is.
    pub(super) fn at_b0(&self) -> (f64, UpperKind) {
        let v = if self.starts.is_empty() {
            self.value(&self.points[0].0)
        } else {
            self.starts.iter().map(|b| self.value(b)).sum()
        };
        let kind = if self.refined {
            UpperKind::Sawtooth
        } else {
            UpperKind::Fib
        };
        (v, kind)
    }

    /// Adds belief points (their joint distributions) not held yet.
    pub(super) fn add_points(&mut self, points: &[FactoredBelief]) {
        for b in points {
            let sb = joint(b);
            if self.points.iter().any(|(x, _)| *x == sb) {
                continue;
            }
            let v = self.value(&sb);
            self.corner_values.push(dot(&sb, &self.corners));
            self.points.push((sb, v));
        }
    }

    /// Backs up points in turn until [`WORK_PER_REFINEMENT`] table entries are
    /// visited (at least one point).
    pub(super) fn refine(&mut self) {
        self.refine_for(WORK_PER_REFINEMENT);
    }

    /// The final refinement of a solve: [`FINAL_REFINEMENT`] entries, after
    /// adding the start beliefs (normalised) as points, backed up first. (Only then: as points
    /// during the solve they steer the trials away from what raises the lower
    /// bound; measured on TagAvoid.pomdpx, `--trials 100`: V -6.628 with, -6.142
    /// without.)
    pub(super) fn finish(&mut self) {
        let from = self.points.len();
        for b in self.starts.clone() {
            let total: f64 = b.iter().map(|e| e.1).sum();
            self.add_joint(b.iter().map(|&(s, p)| (s, p / total)).collect());
        }
        self.refine_from(from);
        self.refine_for(FINAL_REFINEMENT);
    }

    fn refine_for(&mut self, budget: u64) {
        let mut work = 0u64;
        let n = self.points.len();
        let mut done = 0;
        while done < 20 * n && (done == 0 || work < budget) {
            let i = self.cursor % n;
            self.cursor = (self.cursor + 1) % n;
            let (v, w) = self.backup(&self.points[i].0);
            work += w;
            if v < self.points[i].1 {
                self.points[i].1 = v;
                self.refined = true;
            }
            done += 1;
        }
    }

    /// `U(b)` at a sparse joint belief `(state, probability)` (unnormalised
    /// too: the bound is homogeneous).
    pub(super) fn value_of(&self, b: &[(u32, f64)]) -> f64 {
        self.value_counted(b).0
    }

    /// The upper-bound Q-values `Q_U(b, a)` of every action at a sparse joint
    /// belief.
    pub(super) fn q_values_of(&self, b: &[(u32, f64)]) -> Vec<f64> {
        self.q_values(b).0
    }

    /// Adds a sparse joint belief as a point (unless held already).
    pub(super) fn add_joint(&mut self, b: Vec<(u32, f64)>) {
        if self.points.iter().any(|(x, _)| *x == b) {
            return;
        }
        let v = self.value(&b);
        self.corner_values.push(dot(&b, &self.corners));
        self.points.push((b, v));
    }

    /// Backs up the points from index `from` on, last first (as HSVI updates
    /// the beliefs of a trial), and returns how many there are.
    pub(super) fn refine_from(&mut self, from: usize) -> usize {
        let n = self.points.len();
        for i in (from.min(n)..n).rev() {
            let (v, _) = self.backup(&self.points[i].0);
            if v < self.points[i].1 {
                self.points[i].1 = v;
                self.refined = true;
            }
        }
        n.saturating_sub(from)
    }

    /// The model's flat tables.
    pub(super) fn tables(&self) -> &FlatTables {
        &self.tables
    }

    /// How many points the bound holds.
    pub(super) fn len(&self) -> usize {
        self.points.len()
    }

    /// `H U (b)` and the table entries visited.
    fn backup(&self, b: &[(u32, f64)]) -> (f64, u64) {
        let (q, work) = self.q_values(b);
        (q.into_iter().fold(f64::NEG_INFINITY, f64::max), work)
    }

    /// `Q_U(b, a)` of every action and the table entries visited.
    fn q_values(&self, b: &[(u32, f64)]) -> (Vec<f64>, u64) {
        let t = &self.tables;
        let no = t.observations;
        let mut work = 0u64;
        // IR: each factor's best value at b.
        let mut ir = 0.0;
        for f in &t.ir {
            ir += f
                .iter()
                .map(|r| dot(b, r))
                .fold(f64::NEG_INFINITY, f64::max);
        }
        let mut qs = Vec::with_capacity(t.actions.len());
        for act in &t.actions {
            // Counted as dense rows of observations, as before the tables were
            // sparse (the refinement budget is in these units; see FIB's).
            for &(s, _) in b {
                work += (act.next[s as usize].len() * no) as u64;
            }
            let mut future = 0.0;
            for (_, sb) in act.posteriors(b) {
                // The sawtooth is homogeneous: P(o) U(b^{a,o}) = U(unnormalised).
                let (u, w) = self.value_counted(&sb);
                future += u;
                work += w;
            }
            qs.push(dot(b, &act.reward) + ir + self.gamma * future);
        }
        (qs, work)
    }

    /// `U(b)` (for an unnormalised `b` too: the bound is homogeneous).
    fn value(&self, b: &[(u32, f64)]) -> f64 {
        self.value_counted(b).0
    }

    /// [`value`](Self::value) and the entries it visited.
    fn value_counted(&self, b: &[(u32, f64)]) -> (f64, u64) {
        let mut work = b.len() as u64;
        let cb = dot(b, &self.corners);
        let mut u = cb;
        let mut dense: Vec<f64> = Vec::new();
        for ((bi, vi), cbi) in self.points.iter().zip(&self.corner_values) {
            let gain = vi - cbi;
            if gain >= 0.0 {
                continue;
            }
            if dense.is_empty() {
                dense = vec![0.0; self.tables.states];
                for &(s, p) in b {
                    dense[s as usize] = p;
                }
            }
            // `phi` only falls as the support is read, so `cb + gain * phi`
            // only rises (rounding is monotone): once it is no lower than `u`
            // this point cannot lower the bound, and the rest is not read.
            let mut phi = f64::INFINITY;
            let mut beaten = false;
            for &(s, p) in bi {
                work += 1;
                phi = phi.min(dense[s as usize] / p);
                if cb + gain * phi >= u {
                    beaten = true;
                    break;
                }
            }
            if !beaten && phi.is_finite() {
                u = u.min(cb + gain * phi);
            }
        }
        (u, work + self.points.len() as u64)
    }
}

/// `alpha` (one row per action over `ns` states) by state, every action's
/// value side by side: what the innermost sum of [`fib_sweep`] reads.
fn by_state(alpha: &[Vec<f64>], ns: usize) -> Vec<f64> {
    (0..ns)
        .flat_map(|s| alpha.iter().map(move |al| al[s]))
        .collect()
}

/// One FIB backup of action `a`: for every state, `R_a(s) + IR(s) + gamma
/// sum_o max_a' sum_s' T(s'|s) O(o|s,s') alpha_a'(s')`, where `by_state`
/// holds `alpha_a'(s')` at `s' * actions + a'`.
#[allow(clippy::needless_range_loop)] // states index several tables
fn fib_sweep(tables: &FlatTables, a: usize, gamma: f64, by_state: &[f64]) -> Vec<f64> {
    let (ns, na, no) = (tables.states, tables.actions.len(), tables.observations);
    let t = &tables.actions[a];
    // Per observation, the actions' sums; `seen` lists the observations
    // touched, ascending before use.
    let mut vals = vec![0.0f64; no * na];
    let mut touched = vec![false; no];
    let mut seen: Vec<u32> = Vec::new();
    let mut next = vec![0.0; ns];
    for s in 0..ns {
        for (k, &(s2, p)) in t.next[s].iter().enumerate() {
            let col = &by_state[s2 as usize * na..(s2 as usize + 1) * na];
            for &(o, x) in t.observations(s, k) {
                let w = p * x;
                let o = o as usize;
                if !touched[o] {
                    touched[o] = true;
                    seen.push(o as u32);
                }
                for (v, al) in vals[o * na..(o + 1) * na].iter_mut().zip(col) {
                    *v += w * al;
                }
            }
        }
        seen.sort_unstable();
        let mut future = 0.0;
        for &o in &seen {
            let o = o as usize;
            let row = &mut vals[o * na..(o + 1) * na];
            future += row.iter().cloned().fold(f64::NEG_INFINITY, f64::max);
            row.iter_mut().for_each(|v| *v = 0.0);
            touched[o] = false;
        }
        seen.clear();
        next[s] = t.reward[s] + tables.ir_max[s] + gamma * future;
    }
    next
}

/// Diagram constructions that the finite-horizon FIB's tables may take. IPPC
/// game_of_life's tables (512 states, deterministic observations of the
/// neighbours) take 4.75 million, 3-4 s here, and give bounds far below
/// QMDP's (instance 1: 172.38 against 198.38); elevators_1's take 51,000.
/// Larger models are left out by their counts of states and observations
/// before any construction.
const FINITE_FIB_BUILD: u64 = 1 << 23;

/// Under a time limit, the constructions of [`FINITE_FIB_BUILD`] allowed per
/// second of the time left (over a million a second are made here, so the
/// tables take at most about a fifth of a time limit).
const FINITE_FIB_BUILD_PER_SECOND: f64 = (1u64 << 18) as f64;

/// The constructions the finite-horizon FIB's tables may take with
/// `time_left` of the solve's time limit (all of [`FINITE_FIB_BUILD`]
/// without one).
fn finite_fib_build(time_left: Option<std::time::Duration>) -> u64 {
    match time_left {
        None => FINITE_FIB_BUILD,
        Some(t) => FINITE_FIB_BUILD.min((t.as_secs_f64() * FINITE_FIB_BUILD_PER_SECOND) as u64),
    }
}

/// Table entries that the finite-horizon FIB may visit in all (a few seconds).
const FINITE_FIB_WORK: u64 = 2_000_000_000;

/// The fast informed bound on the `horizon`-step value at the start:
/// `U_0 = 0`, `U_h(a, s) = R_a(s) + IR(s) + gamma sum_o max_a'
/// sum_s' T(s'|s) O(o|s,s') U_{h-1}(a', s')`, and `max_a b0 . U_H(a)` (summed
/// over the start beliefs where some variables are known at the start). It is
/// at most the finite-horizon QMDP bound (the max over the next actions is
/// taken per observation, not per state), and ignores action constraints (a
/// relaxation, so still a bound). `None` when the model is too large for flat
/// tables or their build passes its budget ([`finite_fib_build`] of
/// `time_left`), when the backups would pass [`FINITE_FIB_WORK`] entries, or
/// when `stopped` says so between steps.
pub(super) fn finite_fib(
    model: &mut Model,
    (gamma, horizon): (f64, u32),
    threads: usize,
    time_left: Option<std::time::Duration>,
    stopped: &dyn Fn() -> bool,
) -> AddResult<Option<f64>> {
    let budget = finite_fib_build(time_left);
    let Some(tables) = FlatTables::build(model, MAX_TABLE_STATES, MAX_TABLE_ENTRIES, budget)?
    else {
        return Ok(None);
    };
    let (ns, na) = (tables.states, tables.actions.len());
    let entries: u64 = tables.actions.iter().map(|t| t.entries() as u64).sum();
    if entries.saturating_mul(na as u64 * horizon as u64) > FINITE_FIB_WORK {
        return Ok(None);
    }
    let threads = sweep_threads(threads, entries * na as u64);
    let mut alpha = vec![vec![0.0; ns]; na];
    for _ in 0..horizon {
        if stopped() {
            return Ok(None);
        }
        let by_state = by_state(&alpha, ns);
        alpha = on_threads(threads, na, |a| fib_sweep(&tables, a, gamma, &by_state));
    }
    let value = |b: &[(u32, f64)]| {
        alpha
            .iter()
            .map(|al| dot(b, al))
            .fold(f64::NEG_INFINITY, f64::max)
    };
    let starts = model.start_beliefs()?;
    if starts.is_empty() {
        Ok(Some(value(&sparse(&FlatTables::dense(model, model.init)?))))
    } else {
        let mut total = 0.0;
        for f in starts {
            total += value(&sparse(&FlatTables::dense(model, f)?));
        }
        Ok(Some(total))
    }
}

/// A FIB sweep's work (table entries times actions) below which it stays on
/// one thread: starting threads costs tens of microseconds, and small models
/// (Tiger: 2 states) sweep up to [`FIB_SWEEPS`] times.
const THREADED_SWEEP_WORK: u64 = 100_000;

/// The threads for FIB sweeps of `work` entries each.
fn sweep_threads(threads: usize, work: u64) -> usize {
    if work < THREADED_SWEEP_WORK {
        1
    } else {
        threads
    }
}

/// `f(0), .., f(n - 1)` in order, computed on up to `threads` threads in
/// contiguous chunks (the results do not depend on their number).
fn on_threads<T: Send>(threads: usize, n: usize, f: impl Fn(usize) -> T + Sync) -> Vec<T> {
    if threads <= 1 || n < 2 {
        return (0..n).map(f).collect();
    }
    let per = n.div_ceil(threads.min(n));
    std::thread::scope(|s| {
        let f = &f;
        let handles: Vec<_> = (0..n)
            .step_by(per)
            .map(|lo| s.spawn(move || (lo..(lo + per).min(n)).map(f).collect::<Vec<T>>()))
            .collect();
        handles
            .into_iter()
            .flat_map(|h| h.join().unwrap_or_else(|e| std::panic::resume_unwind(e)))
            .collect()
    })
}

/// The best upper bound at `b0` from the QMDP figure and the sawtooth (the
/// smaller, with its kind).
pub(super) fn best(qmdp: Option<f64>, sawtooth: Option<&Sawtooth>) -> Option<(f64, UpperKind)> {
    smaller(
        qmdp.map(|v| (v, UpperKind::Qmdp)),
        sawtooth.map(Sawtooth::at_b0),
    )
}

/// The smaller of two upper bounds (the second on ties), with its kind.
pub(super) fn smaller(
    a: Option<(f64, UpperKind)>,
    b: Option<(f64, UpperKind)>,
) -> Option<(f64, UpperKind)> {
    match (a, b) {
        (Some(a), Some(b)) => Some(if b.0 <= a.0 { b } else { a }),
        (a, b) => a.or(b),
    }
}

fn sparse(d: &[f64]) -> Sparse {
    d.iter()
        .enumerate()
        .filter(|(_, &p)| p > 0.0)
        .map(|(s, &p)| (s as u32, p))
        .collect()
}

fn dot(b: &[(u32, f64)], v: &[f64]) -> f64 {
    b.iter().map(|&(s, p)| p * v[s as usize]).sum()
}

/// A factored belief's joint distribution, sparse.
fn joint(b: &FactoredBelief) -> Sparse {
    b.joint_support()
        .into_iter()
        .map(|(s, p)| (s as u32, p))
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_finite_fib_build_budget_shrinks_with_the_time_left() {
        use std::time::Duration;
        assert_eq!(finite_fib_build(None), FINITE_FIB_BUILD);
        assert_eq!(
            finite_fib_build(Some(Duration::from_secs(60))),
            FINITE_FIB_BUILD
        );
        assert_eq!(finite_fib_build(Some(Duration::from_secs(10))), 10 << 18);
        assert_eq!(finite_fib_build(Some(Duration::ZERO)), 0);
    }
}
