//! The vector sets a finite-horizon solve writes, chosen by simulated
//! episodes among a few alternatives, and an estimate of the written
//! policy's value.
//!
//! Two cases need a choice ([`Fill`]):
//! - A solve cut after `k` of `H` steps to go needs sets for its first
//!   `H - k` decisions: QMDP's vectors for each step to go ([`super::floor`],
//!   where the MDP solve reached them), or one solved set `j <= k` reused at
//!   each of them. Neither is better in general, and which reused set acts
//!   well is erratic: on IPPC recon_3 (60 s), reusing the longest set gave
//!   3.8 with 6 steps solved, 9.4 with 7, 3.2 with 8, 2.6 with 10 and 9.3
//!   with 13 (QMDP alone gives 0.3).
//! - A complete solve's point backups, at too few or badly placed points,
//!   can act worse than QMDP: IPPC recon_1's complete 40-step solve
//!   simulated to 3.77 (2000 episodes, 95% half-width 0.10) against QMDP's
//!   4.28. So QMDP's vectors at its first decisions are tried too.
//!
//! Each case has a baseline: QMDP's vectors wherever the MDP solve has them
//! for a cut solve (the anytime floor), the solve's own plans for a
//! complete one (whose value the report's V(b0) bounds from below). Every
//! candidate runs the same seeded episodes (common random numbers) as
//! `simulate` runs them: the written policy's own controller, with its
//! belief tracking (`--belief auto`), on replicas of the model (one per
//! `--threads` thread, episode `e` on the `e mod t`-th) so that its garbage
//! collection leaves the solver's diagrams alone. (The solver's
//! factored beliefs were used before and misled: on IPPC recon_1 they
//! rated the plans 4.08 and QMDP 4.25, where `simulate` gives 3.77 and
//! 4.28.) The candidate of the highest mean
//! replaces the baseline only if it beats it by more than [`CHALLENGE_Z`]
//! standard errors of the paired difference, and then again, by any margin,
//! on fresh episodes (the best of several noisy means is biased upwards);
//! when the fresh episodes do not fit in the time, only by more than
//! [`UNCONFIRMED_Z`] standard errors.
//!
//! The written candidate's mean and standard error on fresh episodes (or,
//! for a baseline kept, on the compared ones: it was kept, not chosen for
//! its mean) are the estimate of the written policy's value that the report
//! gives, with the seed that makes `simulate` run the same episodes. Beside
//! it, a lower bound on the written policy's value that holds with
//! probability at least [`CONFIDENCE`] ([`LowerBound`]): the better of the
//! empirical Bernstein and Hoeffding bounds, each at half the risk
//! ([`lower_confidence_bound`]), on the compared episodes, whose returns
//! lie within the least and greatest reward summed over the horizon, the
//! risk split among all the fills compared on them (a union bound), so that
//! neither the choice nor the fresh episodes bias it. How many episodes it
//! rests on is fixed by the time share (by the episodes' cost, not by their
//! returns). No QMDP vector is a plan, so nothing
//! cheaper than the written policy's whole tree of observations
//! ([`super::written_value`], where it is small) gives a sure bound. The
//! sure bound on the optimum that the report gives stays V(b0), or the
//! open-loop-prefix one for a cut solve ([`super::prefix`]).

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

use add::{AddError, AddResult};

use super::completion::mean_and_error;
use super::solution::without_strategies;
use crate::model::Model;
use crate::policy::{PolicyFile, SolverInfo};
use crate::run::simulate::{simulate_hooked, SimHooks, SimOptions};
use crate::run::Controller;
use crate::solve::StopFlag;
use crate::vectors::Vector;

/// The share of a time limit kept back for the selection (the point
/// backups stop that much earlier, on top of the prefix bound's share).
pub(super) const SELECTION_TIME_SHARE: f64 = 0.06;

/// The most time kept back for the selection.
pub(super) const SELECTION_MOST_TIME: Duration = Duration::from_secs(4);

/// Decisions each candidate's episodes take in all (so `16384 / H`
/// episodes), within [`FEWEST_EPISODES`] and [`MOST_EPISODES`]: the
/// differences to tell apart are small (IPPC recon_1: about 0.16, with a
/// paired standard error of 0.12 at 102 episodes and 0.056 at 409).
const DECISIONS: usize = 16_384;

/// [`DECISIONS`] on models of at most [`SMALL_MODEL`] states, whose updates
/// cost little and whose rewards can be rare and large (Tiger), within
/// [`FEWEST_EPISODES`] and [`MOST_SMALL_EPISODES`].
const SMALL_DECISIONS: usize = 65_536;

/// The most states of a small model.
const SMALL_MODEL: u128 = 64;

/// The most episodes per candidate on a small model.
const MOST_SMALL_EPISODES: usize = 8192;

/// The fewest episodes per candidate; a candidate with fewer (the time ran
/// out) is not compared.
const FEWEST_EPISODES: usize = 12;

/// The most episodes per candidate.
const MOST_EPISODES: usize = 1024;

/// Reused sets tried, the longest first.
const REUSED_TRIED: usize = 5;

/// Standard errors of the paired difference by which a candidate must beat
/// the baseline on the compared episodes.
pub(super) const CHALLENGE_Z: f64 = 2.0;

/// [`CHALLENGE_Z`] when the fresh episodes did not fit in the time: the
/// compared ones alone must show this many standard errors.
pub(super) const UNCONFIRMED_Z: f64 = 4.0;

/// Whether a finite solve of `model` gets a selection: not with information
/// rewards or action constraints, whose controllers choose IR values or
/// respect constraints that the episodes do not model.
pub(super) fn applies(model: &Model) -> bool {
    model.ir_factors.is_empty() && model.constraints.is_none()
}

/// A choice of the vector sets at the decisions of a finite horizon.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Fill {
    /// A cut solve's: QMDP's vectors where the MDP solve has them past the
    /// steps solved, the longest set solved elsewhere.
    Floor,
    /// A cut solve's: the set solved with this many steps to go, at every
    /// decision past the steps solved.
    Reuse(u32),
    /// QMDP's vectors at every decision with more than this many steps to
    /// go where the MDP solve has them, the point backups' sets elsewhere
    /// (the longest one past the steps solved).
    Switch(u32),
}

impl Fill {
    /// The fill in words, in a solve of horizon `h`.
    pub fn describe(self, h: u32) -> String {
        match self {
            Fill::Floor => "QMDP's vectors past the steps solved (the anytime floor)".to_string(),
            Fill::Reuse(j) => format!("the vectors with {j} steps to go"),
            Fill::Switch(0) => "QMDP's vectors at every decision".to_string(),
            Fill::Switch(k) if k >= h => "the point backups' plans at every decision".to_string(),
            Fill::Switch(k) => format!(
                "QMDP's vectors at decisions with more than {k} steps to go, the point \
                 backups' below"
            ),
        }
    }
}

/// A fill tried, with its episodes' mean return and standard error.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize)]
pub struct Tried {
    /// The fill.
    pub fill: Fill,
    /// Mean discounted return of its episodes.
    pub mean: f64,
    /// Standard error of that mean.
    pub standard_error: f64,
}

/// The outcome of [`select`].
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct Selection {
    /// The fills compared, in the order tried (each on the same episodes),
    /// the baseline first.
    pub tried: Vec<Tried>,
    /// Episodes per fill compared.
    pub episodes: usize,
    /// The fill written.
    pub chosen: Fill,
    /// The written policy's estimated value.
    pub estimate: Estimate,
    /// How the fill of the highest mean compared with the baseline (`None`
    /// when the baseline had the highest mean, or was the only one tried).
    pub challenge: Option<Challenge>,
}

/// A mean return over simulated episodes, and a lower bound on the value
/// they sample.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize)]
pub struct Estimate {
    /// Mean discounted return.
    pub mean: f64,
    /// Standard error of the mean.
    pub standard_error: f64,
    /// Episodes.
    pub episodes: usize,
    /// Whether they were fresh ones, not those the fills were compared on.
    pub fresh: bool,
    /// The seed of the episodes: `simulate --seed SEED --episodes EPISODES`
    /// on the written policy (with `--belief auto`) runs the same ones.
    pub seed: u64,
    /// A lower bound on the written policy's value at `b0`, as `simulate`
    /// runs it (`--belief auto`), that holds with probability at least
    /// [`CONFIDENCE`] over the episodes' draws (see [`LowerBound`]).
    pub lower_bound: LowerBound,
}

/// The confidence of [`Estimate::lower_bound`].
pub const CONFIDENCE: f64 = 0.95;

/// A distribution-free lower confidence bound on a policy's value
/// ([`lower_confidence_bound`]): on the mean of returns known to lie in
/// `returns_within`, at `(1 - CONFIDENCE) / fills` for each of the `fills`
/// compared on the same `episodes` (a union bound, so that it holds for
/// whichever is written, however it was chosen). Never below the least
/// return possible.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize)]
pub struct LowerBound {
    /// The bound.
    pub value: f64,
    /// The confidence it holds with ([`CONFIDENCE`]).
    pub confidence: f64,
    /// The episodes it rests on (the compared ones, `Selection::episodes`).
    pub episodes: usize,
    /// The fills compared on them.
    pub fills: usize,
    /// The least and the greatest discounted return of an episode: the
    /// least and the greatest reward of any action at any state, summed
    /// over the horizon's discounts.
    pub returns_within: (f64, f64),
}

/// A challenger's paired comparison with the baseline.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize)]
pub struct Challenge {
    /// The fill of the highest mean.
    pub fill: Fill,
    /// Its mean return less the baseline's, on the compared episodes.
    pub difference: f64,
    /// Standard error of that paired difference.
    pub standard_error: f64,
    /// The same on fresh episodes, when the first test passed and they ran
    /// in time: (difference, standard error).
    pub fresh: Option<(f64, f64)>,
}

/// The stored steps of a horizon-`h` solve whose sets `by_togo[k]` (`k`
/// steps to go, `by_togo[0]` the zero set) reach `done = by_togo.len() - 1`
/// steps, with `fill` (`floor[k]`: QMDP's set for `k` steps to go, possibly
/// empty). A solved set's strategies index the set with one step less to
/// go, so they are kept only where that set is the next stored step.
pub(super) fn stored_steps(
    by_togo: &[Vec<Vector>],
    h: usize,
    floor: &[Vec<Vector>],
    fill: Fill,
) -> Vec<Vec<Vector>> {
    let done = by_togo.len() - 1;
    (0..h)
        .map(|t| {
            let togo = h - t;
            match source(togo, done, floor, fill) {
                Source::Floor => without_strategies(&floor[togo]),
                Source::Solved(j) => {
                    let next_is_own = togo == 1
                        || (j >= 1 && source(togo - 1, done, floor, fill) == Source::Solved(j - 1));
                    if next_is_own {
                        by_togo[j].clone()
                    } else {
                        without_strategies(&by_togo[j])
                    }
                }
            }
        })
        .collect()
}

/// Where a decision's set comes from.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Source {
    /// QMDP's set for its steps to go.
    Floor,
    /// The set solved with this many steps to go.
    Solved(usize),
}

/// The source of the set at a decision with `togo` steps to go (see
/// [`stored_steps`]).
fn source(togo: usize, done: usize, floor: &[Vec<Vector>], fill: Fill) -> Source {
    let has_floor = floor.get(togo).is_some_and(|f| !f.is_empty());
    match fill {
        Fill::Switch(k) if togo > k as usize && has_floor => Source::Floor,
        _ if togo <= done => Source::Solved(togo),
        Fill::Floor if has_floor => Source::Floor,
        Fill::Reuse(j) if (j as usize) <= done => Source::Solved(j as usize),
        _ => Source::Solved(done),
    }
}

/// The sources of all `h` decisions.
fn sources(done: usize, h: usize, floor: &[Vec<Vector>], fill: Fill) -> Vec<Source> {
    (1..=h)
        .map(|togo| source(togo, done, floor, fill))
        .collect()
}

/// The fills worth comparing for a solve with `done` of `h` steps solved,
/// the baseline first (see the module's documentation): for a cut solve,
/// QMDP's vectors wherever the MDP solve has them, then those past the
/// steps solved only, then the longest [`REUSED_TRIED`] sets solved reused;
/// for a complete one, its own plans, then QMDP's vectors at every
/// decision, at the first half, the first three quarters and the first
/// quarter of them. A fill that writes the same sets as one before it is
/// left out.
pub(super) fn candidates(floor: &[Vec<Vector>], done: usize, h: usize) -> Vec<Fill> {
    let fills: Vec<Fill> = if done < h {
        [Fill::Switch(0), Fill::Floor]
            .into_iter()
            .chain(
                (1..=done)
                    .rev()
                    .take(REUSED_TRIED)
                    .map(|j| Fill::Reuse(j as u32)),
            )
            .collect()
    } else {
        [h, 0, h / 2, h / 4, 3 * h / 4]
            .into_iter()
            .map(|k| Fill::Switch(k as u32))
            .collect()
    };
    let mut seen: Vec<Vec<Source>> = Vec::new();
    let mut out = Vec::new();
    for fill in fills {
        let s = sources(done, h, floor, fill);
        if !seen.contains(&s) {
            seen.push(s);
            out.push(fill);
        }
    }
    out
}

/// Compares the [`candidates`] on the same episodes until `deadline` (and a
/// stop request, through the manager's interrupt, which is cleared on
/// return), chooses one and estimates it (see the module's documentation).
/// `None` when there is nothing to choose, or fewer than
/// [`FEWEST_EPISODES`] episodes of the baseline fit.
pub(super) fn select(
    model: &mut Model,
    (seed, gamma, threads): (u64, f64, usize),
    (by_togo, floor, h): (&[Vec<Vector>], &[Vec<Vector>], usize),
    (deadline, stop): (Option<Instant>, Arc<AtomicBool>),
) -> AddResult<Option<Selection>> {
    let done = by_togo.len() - 1;
    let fills = candidates(floor, done, h);
    if fills.len() < 2 {
        return Ok(None);
    }
    let n = if model.state_count() <= SMALL_MODEL {
        (SMALL_DECISIONS / h.max(1)).clamp(FEWEST_EPISODES, MOST_SMALL_EPISODES)
    } else {
        (DECISIONS / h.max(1)).clamp(FEWEST_EPISODES, MOST_EPISODES)
    };
    // The baseline, whose episodes fix how many each candidate gets, keeps
    // to its share of the time, so that the others and the fresh runs fit.
    let runs = fills.len() as u32 + 2;
    let first_until = deadline.map(|d| {
        let now = Instant::now();
        now + d.saturating_duration_since(now) / runs
    });
    // The compared episodes and the fresh ones: two seeds of `simulate`.
    let compared = seed ^ 0x7365_6c65_6374;
    let fresh = compared.wrapping_add(1);
    let range = return_range(model, gamma, h)?;
    let mut sim = Sim::new(model, (gamma, h, threads), deadline, stop)?;
    let mut tried = Vec::new();
    let mut longest = Duration::ZERO;
    let mut all_returns: Vec<Vec<f64>> = Vec::new();
    let mut episodes = n;
    for fill in fills {
        let t0 = Instant::now();
        let steps = stored_steps(by_togo, h, floor, fill);
        let until = if tried.is_empty() { first_until } else { None };
        let (returns, ran) = sim.returns(model, &steps, (compared, episodes, until))?;
        if ran != Ran::All {
            // Out of time (its share, for the baseline). The baseline's
            // episodes so far fix how many the others get; a later
            // candidate cut short is dropped.
            if !tried.is_empty() || returns.len() < FEWEST_EPISODES {
                break;
            }
            episodes = returns.len();
        }
        let (mean, standard_error) = mean_and_error(&returns);
        tried.push(Tried {
            fill,
            mean,
            standard_error,
        });
        all_returns.push(returns);
        match ran {
            Ran::Interrupted => break,
            Ran::Until => continue,
            Ran::All => {}
        }
        // Stop when the next candidate and the two fresh runs (each about as
        // long as the longest so far) would not fit.
        longest = longest.max(t0.elapsed());
        if deadline.is_some_and(|d| Instant::now() + 3 * longest > d) {
            break;
        }
    }
    if tried.is_empty() {
        return Ok(None);
    }
    let best = tried
        .iter()
        .enumerate()
        .fold(None::<(usize, &Tried)>, |best, (i, x)| match best {
            Some((_, b)) if b.mean >= x.mean => best,
            _ => Some((i, x)),
        })
        .map(|(i, _)| i)
        .expect("at least one fill tried");
    // Fill i's bound, from the compared episodes of all the fills tried.
    let fills_tried = tried.len();
    let lower = |i: usize| LowerBound {
        value: lower_confidence_bound(
            &all_returns[i],
            range,
            (1.0 - CONFIDENCE) / fills_tried as f64,
        ),
        confidence: CONFIDENCE,
        episodes,
        fills: fills_tried,
        returns_within: range,
    };
    // The baseline's own episodes estimate it when it is kept.
    let kept = Estimate {
        mean: tried[0].mean,
        standard_error: tried[0].standard_error,
        episodes,
        fresh: false,
        seed: compared,
        lower_bound: lower(0),
    };
    if best == 0 {
        let chosen = tried[0].fill;
        return Ok(Some(Selection {
            tried,
            episodes,
            chosen,
            estimate: kept,
            challenge: None,
        }));
    }
    let (difference, standard_error) = paired(&all_returns[best], &all_returns[0]);
    let mut challenge = Challenge {
        fill: tried[best].fill,
        difference,
        standard_error,
        fresh: None,
    };
    // The fresh runs of the baseline and the challenger, when the first
    // test passed and they fit: (their returns, in that order).
    let mut fresh_runs = None;
    if difference > CHALLENGE_Z * standard_error {
        let base = stored_steps(by_togo, h, floor, tried[0].fill);
        let (rb, ran_b) = sim.returns(model, &base, (fresh, episodes, None))?;
        if ran_b == Ran::All {
            let other = stored_steps(by_togo, h, floor, tried[best].fill);
            let (rc, ran_c) = sim.returns(model, &other, (fresh, episodes, None))?;
            if ran_c == Ran::All {
                challenge.fresh = Some(paired(&rc, &rb));
                fresh_runs = Some((rb, rc));
            }
        }
    }
    let wins = challenger_wins(&challenge);
    let chosen = if wins { best } else { 0 };
    let estimate = match &fresh_runs {
        Some((rb, rc)) => {
            let (mean, standard_error) = mean_and_error(if wins { rc } else { rb });
            Estimate {
                mean,
                standard_error,
                episodes,
                fresh: true,
                seed: fresh,
                lower_bound: lower(chosen),
            }
        }
        // Unconfirmed (see `challenger_wins`): its own mean.
        None if wins => Estimate {
            mean: tried[best].mean,
            standard_error: tried[best].standard_error,
            episodes,
            fresh: false,
            seed: compared,
            lower_bound: lower(best),
        },
        None => kept,
    };
    Ok(Some(Selection {
        chosen: tried[chosen].fill,
        tried,
        episodes,
        estimate,
        challenge: Some(challenge),
    }))
}

/// Whether a challenger replaces the baseline: by more than [`CHALLENGE_Z`]
/// standard errors of the paired difference, then by any margin on fresh
/// episodes; without them (no time), by more than [`UNCONFIRMED_Z`] (IPPC
/// recon_3 at 60 s: a reused set 6.7 above QMDP, standard error 0.66).
fn challenger_wins(c: &Challenge) -> bool {
    if c.difference <= CHALLENGE_Z * c.standard_error {
        return false;
    }
    match c.fresh {
        Some((d, _)) => d > 0.0,
        None => c.difference > UNCONFIRMED_Z * c.standard_error,
    }
}

/// The least and the greatest discounted return of an `h`-step episode of
/// `model`: the least and the greatest `R_a(s)` over actions and states
/// (every leaf of a reduced diagram is reached by some state), times
/// `sum_{t<h} gamma^t`. Selections run without IR factors ([`applies`]), so
/// these are all the rewards.
fn return_range(model: &mut Model, gamma: f64, h: usize) -> AddResult<(f64, f64)> {
    let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
    for a in 0..model.actions.len() {
        let (l, u) = model.mgr.leaf_range(model.actions[a].reward)?;
        lo = lo.min(l);
        hi = hi.max(u);
    }
    let discounts: f64 = (0..h).map(|t| gamma.powi(t as i32)).sum();
    Ok((lo * discounts, hi * discounts))
}

/// A lower bound on the mean of the distribution that `xs` (independent
/// draws, each within `[lo, hi]`) sample, holding with probability at
/// least `1 - delta`: Maurer and Pontil's empirical Bernstein bound,
/// `mean - sqrt(2 V ln(2/delta) / n) - 7 (hi - lo) ln(2/delta) / (3 (n - 1))`
/// with `V` the unbiased sample variance, and never below `lo` (which holds
/// surely). `lo` with fewer than two draws.
pub(super) fn empirical_bernstein_lower(xs: &[f64], (lo, hi): (f64, f64), delta: f64) -> f64 {
    let n = xs.len();
    if n < 2 || !(delta > 0.0 && delta < 1.0) {
        return lo;
    }
    let nf = n as f64;
    let mean = xs.iter().sum::<f64>() / nf;
    let var = xs.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / (nf - 1.0);
    let log = (2.0 / delta).ln();
    let bound = mean - (2.0 * var * log / nf).sqrt() - 7.0 * (hi - lo) * log / (3.0 * (nf - 1.0));
    bound.max(lo)
}

/// Hoeffding's lower bound on the mean that `xs` (independent draws, each
/// within `[lo, hi]`) sample, holding with probability at least
/// `1 - delta`: `mean - (hi - lo) sqrt(ln(1/delta) / (2 n))`, never below
/// `lo`. Better than [`empirical_bernstein_lower`] on few draws or a wide
/// spread.
pub(super) fn hoeffding_lower(xs: &[f64], (lo, hi): (f64, f64), delta: f64) -> f64 {
    if xs.is_empty() || !(delta > 0.0 && delta < 1.0) {
        return lo;
    }
    let nf = xs.len() as f64;
    let mean = xs.iter().sum::<f64>() / nf;
    (mean - (hi - lo) * ((1.0 / delta).ln() / (2.0 * nf)).sqrt()).max(lo)
}

/// The better of [`empirical_bernstein_lower`] and [`hoeffding_lower`],
/// each at `delta / 2`: so it holds with probability at least `1 - delta`.
/// (IPPC sysadmin_1's selection at 60 s runs 13 episodes of returns within
/// [-4, 400], where only Hoeffding's bounds anything; Tiger's thousands of
/// episodes favour the empirical Bernstein one.)
pub(super) fn lower_confidence_bound(xs: &[f64], range: (f64, f64), delta: f64) -> f64 {
    empirical_bernstein_lower(xs, range, delta / 2.0).max(hoeffding_lower(xs, range, delta / 2.0))
}

/// The mean of `a[i] - b[i]` and its standard error.
fn paired(a: &[f64], b: &[f64]) -> (f64, f64) {
    let d: Vec<f64> = a.iter().zip(b).map(|(x, y)| x - y).collect();
    mean_and_error(&d)
}

thread_local! {
    static SHARED_RUNS: std::cell::Cell<u64> = const { std::cell::Cell::new(0) };
}

/// How many candidates' episodes (of selections run on this thread) were
/// shared out to more than one thread (`--threads`): for tests and
/// diagnostics, since the returns are the same either way.
pub fn shared_runs() -> u64 {
    SHARED_RUNS.with(std::cell::Cell::get)
}

/// The written policy's controller on replicas of the model (so that its
/// belief tracking, `--belief auto`, and its garbage collection leave the
/// solver's diagrams alone), run as `simulate` runs it: with more than one
/// replica, each runs its share of the episodes on a thread of its own.
struct Sim {
    /// The replicas, between candidates (a controller owns each meanwhile;
    /// `None` where one that failed took it).
    replicas: Vec<Option<Model>>,
    /// Discount and horizon of the policies.
    gamma: f64,
    h: usize,
    /// When the selection ends, and the solve's stop request.
    deadline: Option<Instant>,
    stop: Arc<AtomicBool>,
}

/// Whether [`Sim::returns`] ran every episode.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Ran {
    /// All of them.
    All,
    /// Those before its `until` (at least [`FEWEST_EPISODES`]).
    Until,
    /// Those before the deadline or a stop request.
    Interrupted,
}

impl Sim {
    /// A simulator on `threads` replicas of `model` (at least one).
    fn new(
        model: &mut Model,
        (gamma, h, threads): (f64, usize, usize),
        deadline: Option<Instant>,
        stop: Arc<AtomicBool>,
    ) -> AddResult<Sim> {
        let mut replicas = Vec::with_capacity(threads.max(1));
        for _ in 0..threads.max(1) {
            let mut replica = model.replica()?;
            replica.mgr.set_interrupt(deadline, Some(stop.clone()));
            replicas.push(Some(replica));
        }
        Ok(Sim {
            replicas,
            gamma,
            h,
            deadline,
            stop,
        })
    }

    /// The discounted returns of `episodes` episodes of `simulate --seed
    /// seed` under `steps` (in `model`'s manager), and whether all of them
    /// ran: else the deadline or a stop request ended them, or `until` did
    /// once [`FEWEST_EPISODES`] had run (the returns of the episodes before).
    /// With `t` replicas, episode `e` runs on replica `e mod t`, and the
    /// returns are those of the episodes before the first that did not run,
    /// so they are the same for any number of threads. A candidate that fails
    /// to run (which a valid policy does not) counts as interrupted with no
    /// episodes.
    fn returns(
        &mut self,
        model: &Model,
        steps: &[Vec<Vector>],
        (seed, episodes, until): (u64, usize, Option<Instant>),
    ) -> AddResult<(Vec<f64>, Ran)> {
        if self.replicas.iter().any(Option::is_none) {
            return Ok((Vec::new(), Ran::Interrupted));
        }
        let info = SolverInfo {
            algorithm: "perseus".to_string(),
            iterations: 0,
            bellman_error: None,
            converged: false,
            stop_reason: String::new(),
            error_bound: None,
            options: Vec::new(),
            initial_value: None,
            upper_bound: None,
            upper_bound_kind: None,
        };
        let file = PolicyFile::for_vectors(model, steps, (self.gamma, Some(self.h as u32)), info)
            .map_err(|e| AddError::Invalid(e.to_string()))?;
        let opts = SimOptions {
            episodes: episodes as u64,
            steps: self.h as u64,
            seed,
        };
        let t = self.replicas.len();
        let (deadline, stop) = (self.deadline, &self.stop);
        let run = |w: usize, replica: Model| {
            let mut ctrl = match Controller::new(replica, &file) {
                Ok(c) => c,
                // (The replica is gone with the controller that failed.)
                Err(_) => return (None, None),
            };
            let flag = StopFlag::new();
            let mut check = |done: u64, _: f64| {
                let past = until.is_some_and(|u| Instant::now() > u);
                if out_of_time(deadline, stop) || (done as usize * t >= FEWEST_EPISODES && past) {
                    flag.stop();
                }
            };
            let hooks = SimHooks {
                stop: Some(&flag),
                on_episode: Some(&mut check),
                share: (t > 1).then_some((w as u64, t as u64)),
            };
            let r = simulate_hooked(&mut ctrl, &opts, None, None, hooks);
            (Some(ctrl.into_model()), r.ok())
        };
        let replicas: Vec<Model> = self.replicas.iter_mut().filter_map(Option::take).collect();
        let shares: Vec<_> = if t == 1 {
            replicas.into_iter().map(|r| run(0, r)).collect()
        } else {
            SHARED_RUNS.with(|c| c.set(c.get() + 1));
            std::thread::scope(|scope| {
                let handles: Vec<_> = replicas
                    .into_iter()
                    .enumerate()
                    .map(|(w, r)| scope.spawn(move || run(w, r)))
                    .collect();
                handles
                    .into_iter()
                    .map(|h| h.join().unwrap_or_else(|e| std::panic::resume_unwind(e)))
                    .collect()
            })
        };
        let mut results = Vec::with_capacity(t);
        for (slot, (replica, r)) in self.replicas.iter_mut().zip(shares) {
            *slot = replica;
            results.push(r);
        }
        let Some(results) = results.into_iter().collect::<Option<Vec<_>>>() else {
            return Ok((Vec::new(), Ran::Interrupted));
        };
        // Episode e is share e mod t's (e div t)-th.
        let mut returns = Vec::with_capacity(episodes);
        while let Some(&x) = results[returns.len() % t].discounted.get(returns.len() / t) {
            returns.push(x);
        }
        let ran = if results.iter().all(|r| !r.interrupted) {
            Ran::All
        } else if self.out_of_time() {
            Ran::Interrupted
        } else {
            Ran::Until
        };
        Ok((returns, ran))
    }

    /// Whether the deadline passed or a stop was requested.
    fn out_of_time(&self) -> bool {
        out_of_time(self.deadline, &self.stop)
    }
}

/// Whether `deadline` passed or `stop` was requested.
fn out_of_time(deadline: Option<Instant>, stop: &AtomicBool) -> bool {
    stop.load(Ordering::Relaxed) || deadline.is_some_and(|d| Instant::now() >= d)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A set of one vector of value `x`, with action `a` and a strategy.
    fn set(m: &mut add::Manager, x: f64, a: usize) -> Vec<Vector> {
        let alpha = m.constant(x).unwrap();
        vec![Vector {
            alpha,
            action: a,
            ir: vec![],
            strategy: Some(alpha),
        }]
    }

    #[test]
    fn fills_put_the_floor_or_one_reused_set_past_the_steps_solved() {
        let mut m = add::Manager::new();
        // Three steps solved of a horizon of 6; the floor has sets for 2, 4
        // and 5 steps to go only.
        let by_togo: Vec<Vec<Vector>> = (0..4).map(|k| set(&mut m, k as f64, k)).collect();
        let mut floor = vec![Vec::new(); 7];
        floor[2] = set(&mut m, 20.0, 20);
        floor[4] = set(&mut m, 40.0, 40);
        floor[5] = set(&mut m, 50.0, 50);
        let actions =
            |steps: &[Vec<Vector>]| -> Vec<usize> { steps.iter().map(|s| s[0].action).collect() };
        let kept = |steps: &[Vec<Vector>]| -> Vec<bool> {
            steps.iter().map(|s| s[0].strategy.is_some()).collect()
        };
        // Decision t has 6 - t steps to go: 6, 5, 4 are past the steps solved.
        let f = stored_steps(&by_togo, 6, &floor, Fill::Floor);
        assert_eq!(actions(&f), vec![3, 50, 40, 3, 2, 1]);
        // The solved steps keep their strategies; QMDP's sets have none.
        assert_eq!(kept(&f), vec![false, false, false, true, true, true]);
        let r = stored_steps(&by_togo, 6, &floor, Fill::Reuse(2));
        assert_eq!(actions(&r), vec![2, 2, 2, 3, 2, 1]);
        // The reused copies keep none: the next step is not their own.
        assert_eq!(kept(&r), vec![false, false, false, true, true, true]);
        // QMDP wherever the floor has a set: a solved set followed by one of
        // QMDP's loses its strategies.
        let q = stored_steps(&by_togo, 6, &floor, Fill::Switch(0));
        assert_eq!(actions(&q), vec![3, 50, 40, 3, 20, 1]);
        assert_eq!(kept(&q), vec![false, false, false, false, false, true]);
        assert_eq!(
            candidates(&floor, 3, 6),
            vec![
                Fill::Switch(0),
                Fill::Floor,
                Fill::Reuse(3),
                Fill::Reuse(2),
                Fill::Reuse(1)
            ]
        );
        // Without a floor set among the steps solved, QMDP everywhere is the
        // floor: it is left out.
        floor[2] = Vec::new();
        assert_eq!(
            candidates(&floor, 3, 6)[..2],
            [Fill::Switch(0), Fill::Reuse(3)]
        );
        // No floor at all: only reused sets, the longest first, at most
        // REUSED_TRIED.
        let none = vec![Vec::new(); 21];
        assert_eq!(candidates(&none, 3, 6)[0], Fill::Switch(0));
        assert_eq!(candidates(&none, 3, 6)[1], Fill::Reuse(2));
        assert_eq!(candidates(&none, 9, 20).len(), REUSED_TRIED);
    }

    #[test]
    fn the_empirical_bernstein_bound_holds_and_tightens() {
        use rand::{Rng, SeedableRng};
        let mut rng = rand::rngs::StdRng::seed_from_u64(7);
        // Returns within [-100, 10]: a rare loss of -100 (probability 0.1),
        // else 10, so the mean is -1. The bound at delta = 0.05 must fail in
        // at most about 5% of 2000 samples of 200 draws (it is conservative:
        // expect none).
        let mean = 0.1 * -100.0 + 0.9 * 10.0;
        let mut failures = 0;
        let mut width = 0.0;
        for _ in 0..2000 {
            let xs: Vec<f64> = (0..200)
                .map(|_| if rng.gen::<f64>() < 0.1 { -100.0 } else { 10.0 })
                .collect();
            let b = empirical_bernstein_lower(&xs, (-100.0, 10.0), 0.05);
            assert!(b >= -100.0);
            if b > mean {
                failures += 1;
            }
            width += (xs.iter().sum::<f64>() / 200.0 - b) / 2000.0;
        }
        assert!(failures <= 100, "{failures} of 2000 bounds above the mean");
        // sqrt(2 * 1089 * ln 40 / 200) + 7 * 110 * ln 40 / 597 = 6.34 + 4.76.
        assert!((width - 11.1).abs() < 0.5, "mean width {width}");
        // Constant draws: only the range term is left, which shrinks as 1/n.
        let b = empirical_bernstein_lower(&[3.0; 1001], (0.0, 10.0), 0.05);
        let expected = 3.0 - 7.0 * 10.0 * 40f64.ln() / 3000.0;
        assert!((b - expected).abs() < 1e-12, "{b} against {expected}");
        // Fewer than two draws bound nothing but the range.
        assert_eq!(empirical_bernstein_lower(&[5.0], (0.0, 10.0), 0.05), 0.0);
        assert_eq!(empirical_bernstein_lower(&[], (0.0, 10.0), 0.05), 0.0);
    }

    #[test]
    fn hoeffdings_bound_holds_and_wins_on_few_draws() {
        use rand::{Rng, SeedableRng};
        let mut rng = rand::rngs::StdRng::seed_from_u64(8);
        // Uniform on [0, 1], mean 0.5: at delta = 0.05 the bound may fail in
        // about 5% of samples at most (expect fewer).
        let mut failures = 0;
        for _ in 0..2000 {
            let xs: Vec<f64> = (0..20).map(|_| rng.gen::<f64>()).collect();
            if hoeffding_lower(&xs, (0.0, 1.0), 0.05) > 0.5 {
                failures += 1;
            }
            // The combination is at least each part at half the risk.
            let both = lower_confidence_bound(&xs, (0.0, 1.0), 0.05);
            assert!(both >= hoeffding_lower(&xs, (0.0, 1.0), 0.025));
            assert!(both >= empirical_bernstein_lower(&xs, (0.0, 1.0), 0.025));
        }
        assert!(failures <= 100, "{failures} of 2000 bounds above the mean");
        // 13 returns of about 352 within [-4, 400] (IPPC sysadmin_1's
        // selection at 60 s, 2 fills): Hoeffding's bounds the value above
        // 180, the empirical Bernstein one bounds nothing.
        let xs: Vec<f64> = (0..13).map(|i| 340.0 + 2.0 * i as f64).collect();
        let h = hoeffding_lower(&xs, (-4.0, 400.0), 0.0125);
        let expected = 352.0 - 404.0 * (80f64.ln() / 26.0).sqrt();
        assert!((h - expected).abs() < 1e-9, "{h} against {expected}");
        assert!(h > 180.0, "{h}");
        assert_eq!(empirical_bernstein_lower(&xs, (-4.0, 400.0), 0.0125), -4.0);
        assert_eq!(lower_confidence_bound(&xs, (-4.0, 400.0), 0.025), h);
    }

    #[test]
    fn a_challenger_wins_by_two_standard_errors_then_again_or_by_four() {
        let c = |difference, fresh| Challenge {
            fill: Fill::Switch(0),
            difference,
            standard_error: 1.0,
            fresh,
        };
        assert!(!challenger_wins(&c(1.9, Some((5.0, 1.0)))));
        assert!(challenger_wins(&c(2.1, Some((0.1, 1.0)))));
        assert!(!challenger_wins(&c(2.1, Some((-0.1, 1.0)))));
        assert!(!challenger_wins(&c(3.9, None)));
        assert!(challenger_wins(&c(4.1, None)));
        // A confirmation that fails outweighs a wide first margin.
        assert!(!challenger_wins(&c(9.0, Some((0.0, 1.0)))));
    }

    #[test]
    fn a_complete_solve_is_compared_with_qmdp_at_its_first_decisions() {
        let mut m = add::Manager::new();
        let by_togo: Vec<Vec<Vector>> = (0..5).map(|k| set(&mut m, k as f64, k)).collect();
        let mut floor = vec![Vec::new(); 5];
        for (k, f) in floor.iter_mut().enumerate().skip(1) {
            *f = set(&mut m, 10.0 * k as f64, 10 * k);
        }
        // Its own plans first (the baseline), then QMDP at every decision,
        // at the first half, the first three quarters and the first quarter.
        assert_eq!(
            candidates(&floor, 4, 4),
            vec![
                Fill::Switch(4),
                Fill::Switch(0),
                Fill::Switch(2),
                Fill::Switch(1),
                Fill::Switch(3)
            ]
        );
        let own = stored_steps(&by_togo, 4, &floor, Fill::Switch(4));
        assert_eq!(own, stored_steps(&by_togo, 4, &floor, Fill::Floor));
        assert!(own.iter().all(|s| s[0].strategy.is_some()));
        let half = stored_steps(&by_togo, 4, &floor, Fill::Switch(2));
        assert_eq!(
            half.iter().map(|s| s[0].action).collect::<Vec<_>>(),
            vec![40, 30, 2, 1]
        );
        // No floor: nothing to compare.
        assert_eq!(
            candidates(&vec![Vec::new(); 5], 4, 4),
            vec![Fill::Switch(4)]
        );
    }
}
