//! What a finite-horizon solve cut short writes for the decisions its point
//! backups did not reach, chosen by simulated episodes, and an estimate of
//! the written policy's value.
//!
//! With `k` of `H` steps to go solved, the first `H - k` decisions need some
//! vector set. Two kinds of fill are at hand ([`Fill`]): the anytime floor
//! (QMDP's vectors for each step to go, [`super::floor`], where the MDP solve
//! reached them, the longest set elsewhere), or one solved set `j <= k`
//! reused at every one of those decisions. Neither is better in general, and
//! which reused set acts well is erratic: on IPPC recon_3 (60 s), reusing the
//! longest set gave 3.8 with 6 steps solved, 9.4 with 7, 3.2 with 8, 2.6 with
//! 10 and 9.3 with 13 (QMDP alone gives 0.3). So the candidates are tried on
//! the same episodes (common random numbers, on the solver's factored
//! beliefs, acting as the written policy's controller does: the vector best
//! at the belief), and the one with the highest mean return is written.
//!
//! The mean of the winner is biased upwards (it is the best of several noisy
//! means), so the winner then runs fresh episodes, whose mean and standard
//! error are the estimate of the written policy's value that the report
//! gives (when only one fill was tried, in time or at all, its own episodes
//! give it). It is an estimate, not a bound; `simulate` (on the controller's
//! own belief tracking) stays the check. The bound on the optimum that the
//! report gives stays the open-loop-prefix one ([`super::prefix`]).

use std::time::{Duration, Instant};

use add::AddResult;
use rand::rngs::StdRng;
use rand::{Rng, SeedableRng};

use super::completion::{episode_with, mean_and_error, orders, starts, Acting};
use super::solution::without_strategies;
use crate::model::Model;
use crate::run::factored::{factored_refusal, FactoredPlan};
use crate::solve::factored::FactoredBelief;
use crate::solve::unless_interrupted;
use crate::vectors::Vector;

/// The share of a time limit kept back for the selection (the point
/// backups stop that much earlier, on top of the prefix bound's share).
pub(super) const SELECTION_TIME_SHARE: f64 = 0.06;

/// The most time kept back for the selection.
pub(super) const SELECTION_MOST_TIME: Duration = Duration::from_secs(4);

/// Decisions each candidate's episodes take in all (so `4096 / H` episodes),
/// within [`FEWEST_EPISODES`] and [`MOST_EPISODES`].
const DECISIONS: usize = 4096;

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
const MOST_EPISODES: usize = 256;

/// Reused sets tried, the longest first.
const REUSED_TRIED: usize = 5;

/// Whether a cut solve of `model` gets a selection: not with information
/// rewards or action constraints, whose controllers choose IR values or
/// respect constraints that the episodes do not model.
pub(super) fn applies(model: &Model) -> bool {
    model.ir_factors.is_empty() && model.constraints.is_none()
}

/// A fill of the decisions a cut solve did not reach.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Fill {
    /// QMDP's vectors where the MDP solve has them, the longest set solved
    /// elsewhere.
    Floor,
    /// The set solved with this many steps to go, at every such decision.
    Reuse(u32),
}

impl Fill {
    /// The fill in words.
    pub fn describe(self) -> String {
        match self {
            Fill::Floor => "QMDP's vectors (the anytime floor)".to_string(),
            Fill::Reuse(j) => format!("the vectors with {j} steps to go"),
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
    /// The fills compared, in the order tried (each on the same episodes).
    pub tried: Vec<Tried>,
    /// Episodes per fill compared.
    pub episodes: usize,
    /// The fill written (the first of the highest mean).
    pub chosen: Fill,
    /// The written policy's estimated value from fresh episodes (`None`
    /// when the time ran out first).
    pub estimate: Option<Estimate>,
}

/// A mean return over simulated episodes.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize)]
pub struct Estimate {
    /// Mean discounted return.
    pub mean: f64,
    /// Standard error of the mean.
    pub standard_error: f64,
    /// Episodes.
    pub episodes: usize,
}

/// The stored steps of a horizon-`h` solve whose sets `by_togo[k]` (`k`
/// steps to go, `by_togo[0]` the zero set) reach `done = by_togo.len() - 1`
/// steps, with `fill` at the decisions past them (`floor[k]`: QMDP's set for
/// `k` steps to go, possibly empty). A set's strategies index the set with
/// one step less to go, which is the next stored step only for `h - t <=
/// done`: the fill's copies keep none.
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
            if togo <= done {
                return by_togo[togo].clone();
            }
            match (fill, floor.get(togo)) {
                (Fill::Floor, Some(f)) if !f.is_empty() => f.clone(),
                (Fill::Reuse(j), _) if (j as usize) <= done => {
                    without_strategies(&by_togo[j as usize])
                }
                _ => without_strategies(&by_togo[done]),
            }
        })
        .collect()
}

/// The fills worth comparing: the floor when it has a set at some decision
/// past `done`, then the longest [`REUSED_TRIED`] sets solved.
fn candidates(floor: &[Vec<Vector>], done: usize, h: usize) -> Vec<Fill> {
    let mut out = Vec::new();
    if (done + 1..=h).any(|k| floor.get(k).is_some_and(|f| !f.is_empty())) {
        out.push(Fill::Floor);
    }
    out.extend(
        (1..=done)
            .rev()
            .take(REUSED_TRIED)
            .map(|j| Fill::Reuse(j as u32)),
    );
    out
}

/// Compares the [`candidates`] on the same episodes until `deadline` (and a
/// stop request, through the manager's interrupt, which is cleared on
/// return), and estimates the winner on fresh ones (see the module's
/// documentation). `None` when fewer than [`FEWEST_EPISODES`] episodes of
/// the first candidate fit.
pub(super) fn select(
    model: &mut Model,
    (seed, gamma): (u64, f64),
    b0: &FactoredBelief,
    (by_togo, floor, h): (&[Vec<Vector>], &[Vec<Vector>], usize),
    (deadline, stop): (
        Option<Instant>,
        std::sync::Arc<std::sync::atomic::AtomicBool>,
    ),
) -> AddResult<Option<Selection>> {
    model.mgr.set_interrupt(deadline, Some(stop));
    let r = compare(model, (seed, gamma), b0, (by_togo, floor, h), deadline);
    model.mgr.set_interrupt(None, None);
    r
}

fn compare(
    model: &mut Model,
    (seed, gamma): (u64, f64),
    b0: &FactoredBelief,
    (by_togo, floor, h): (&[Vec<Vector>], &[Vec<Vector>], usize),
    deadline: Option<Instant>,
) -> AddResult<Option<Selection>> {
    let done = by_togo.len() - 1;
    let fills = candidates(floor, done, h);
    if fills.is_empty() {
        return Ok(None);
    }
    let n = if model.state_count() <= SMALL_MODEL {
        (SMALL_DECISIONS / h.max(1)).clamp(FEWEST_EPISODES, MOST_SMALL_EPISODES)
    } else {
        (DECISIONS / h.max(1)).clamp(FEWEST_EPISODES, MOST_EPISODES)
    };
    let mut seeder = StdRng::seed_from_u64(seed ^ 0x7365_6c65_6374);
    let seeds: Vec<u64> = (0..2 * n).map(|_| seeder.gen()).collect();
    let (compared, fresh) = seeds.split_at(n);
    let starts = starts(model, b0)?;
    let orders = orders(model)?;
    // The run-time factored update where it applies (much cheaper than the
    // solver's on large models), except on small ones, which the
    // controller tracks exactly.
    let plan = if model.state_count() > SMALL_MODEL && factored_refusal(model).is_none() {
        match FactoredPlan::new(model) {
            Ok(p) => Some(p),
            Err(crate::run::belief::BeliefError::Add(e)) => return Err(e),
            Err(_) => None,
        }
    } else {
        None
    };
    let sim = Sim {
        starts: &starts,
        orders: &orders,
        plan: plan.as_ref(),
    };
    let mut tried = Vec::new();
    let mut episodes = n;
    for fill in fills {
        let t0 = Instant::now();
        let steps = stored_steps(by_togo, h, floor, fill);
        let (returns, complete) = returns(model, (gamma, h), &sim, &steps, &compared[..episodes])?;
        if !complete {
            // Out of time. The first candidate's episodes so far fix how many
            // the others would get; a later candidate cut short is dropped.
            if tried.is_empty() && returns.len() >= FEWEST_EPISODES {
                episodes = returns.len();
                let (mean, standard_error) = mean_and_error(&returns);
                tried.push(Tried {
                    fill,
                    mean,
                    standard_error,
                });
            }
            break;
        }
        let (mean, standard_error) = mean_and_error(&returns);
        tried.push(Tried {
            fill,
            mean,
            standard_error,
        });
        // Stop when the next candidate and the estimate (about as long each)
        // would not fit before the deadline.
        if deadline.is_some_and(|d| Instant::now() + 2 * t0.elapsed() > d) {
            break;
        }
    }
    if tried.is_empty() {
        return Ok(None);
    }
    let chosen = tried
        .iter()
        .fold(None::<&Tried>, |best, x| match best {
            Some(b) if b.mean >= x.mean => Some(b),
            _ => Some(x),
        })
        .map(|t| t.fill)
        .expect("at least one fill tried");
    if let [only] = tried.as_slice() {
        // One fill tried: its episodes' mean is not the best of several, so
        // it is the estimate (no fresh episodes needed).
        let estimate = Some(Estimate {
            mean: only.mean,
            standard_error: only.standard_error,
            episodes,
        });
        return Ok(Some(Selection {
            tried,
            episodes,
            chosen,
            estimate,
        }));
    }
    let steps = stored_steps(by_togo, h, floor, chosen);
    let (r, complete) = returns(model, (gamma, h), &sim, &steps, &fresh[..episodes])?;
    let estimate = complete.then(|| {
        let (mean, standard_error) = mean_and_error(&r);
        Estimate {
            mean,
            standard_error,
            episodes: r.len(),
        }
    });
    Ok(Some(Selection {
        tried,
        episodes,
        chosen,
        estimate,
    }))
}

/// What the episodes start from and how they sample and update.
struct Sim<'a> {
    /// Starting beliefs, in turn.
    starts: &'a [FactoredBelief],
    /// Each action's order of sampling the next-state variables.
    orders: &'a [Vec<usize>],
    /// The run-time factored update, where it is used.
    plan: Option<&'a FactoredPlan>,
}

/// Each seeded episode's discounted return under `steps`, and whether all
/// of them ran (else the manager's interrupt stopped them: the returns of the
/// episodes before).
fn returns(
    model: &mut Model,
    (gamma, h): (f64, usize),
    sim: &Sim<'_>,
    steps: &[Vec<Vector>],
    seeds: &[u64],
) -> AddResult<(Vec<f64>, bool)> {
    let mut out = Vec::with_capacity(seeds.len());
    let acting = Acting::Steps(steps);
    for (e, &seed) in seeds.iter().enumerate() {
        let start = &sim.starts[e % sim.starts.len()];
        let r = episode_with(
            model,
            (seed, gamma, h),
            start,
            (&acting, sim.plan),
            (sim.orders, h),
        );
        match unless_interrupted(r)? {
            Some((_, rets)) => out.push(*rets.last().expect("a return per decision")),
            None => return Ok((out, false)),
        }
    }
    Ok((out, true))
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
        // Three steps solved of a horizon of 6; the floor has sets for 4 and 5
        // steps to go only.
        let by_togo: Vec<Vec<Vector>> = (0..4).map(|k| set(&mut m, k as f64, k)).collect();
        let mut floor = vec![Vec::new(); 7];
        floor[4] = set(&mut m, 40.0, 40);
        floor[5] = set(&mut m, 50.0, 50);
        let actions =
            |steps: &[Vec<Vector>]| -> Vec<usize> { steps.iter().map(|s| s[0].action).collect() };
        // Decision t has 6 - t steps to go: 6, 5, 4 are past the steps solved.
        let f = stored_steps(&by_togo, 6, &floor, Fill::Floor);
        assert_eq!(actions(&f), vec![3, 50, 40, 3, 2, 1]);
        let r = stored_steps(&by_togo, 6, &floor, Fill::Reuse(2));
        assert_eq!(actions(&r), vec![2, 2, 2, 3, 2, 1]);
        // The fill's copies keep no strategies; the solved steps keep theirs.
        assert!(r[..3].iter().all(|s| s[0].strategy.is_none()));
        assert!(r[3..].iter().all(|s| s[0].strategy.is_some()));
        assert_eq!(
            candidates(&floor, 3, 6),
            vec![Fill::Floor, Fill::Reuse(3), Fill::Reuse(2), Fill::Reuse(1)]
        );
        // No floor past the steps solved: only reused sets, the longest first,
        // at most REUSED_TRIED.
        let none = vec![Vec::new(); 7];
        assert_eq!(candidates(&none, 3, 6)[0], Fill::Reuse(3));
        assert_eq!(candidates(&none, 9, 20).len(), REUSED_TRIED);
    }
}
