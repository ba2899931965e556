//! Completing a finite-horizon solve cut short with plans, so that the value
//! reported is the value of the policy written.
//!
//! A solve of horizon `H` cut after `k` steps to go leaves the first `H - k`
//! decisions without point backups. The floor ([`super::floor`]) acts there as
//! QMDP does, but QMDP's vectors are upper bounds, so nothing bounds what the
//! written policy achieves. The completion backs up the remaining steps
//! `k + 1, ..., H` at few points: the beliefs that the first
//! [`COMPLETION_EPISODES`] episodes from `b0` reach at each decision when
//! following the floor (QMDP at the belief; each step's points are its
//! decision time's beliefs; the episodes run once, before the point backups,
//! [`FloorEpisodes`]), each step against the set of the step before. Past the
//! first, those sets hold a few vectors, so a step costs a few point backups,
//! not a Perseus step.
//!
//! Every vector of every stored set is then a plan whose successors are the
//! vectors of the next stored set (leaves merged downwards only lower it), so
//! the controller, which takes at each decision the vector best at its belief,
//! gains at least `max_alpha alpha(b0)` in expectation (by induction on the
//! steps to go: taking `alpha`'s action and then the best vector at the
//! posterior is worth at least following `alpha`'s strategy), with exact
//! belief tracking. That value is what the solve reports.
//!
//! Plans of few points can act worse than QMDP, which adapts to every belief.
//! So the floor's episodes ([`ESTIMATE_DECISIONS`]) compare the two on common random numbers
//! (each episode's generator seeded alike; on the solver's factored beliefs,
//! each episode ended at `k` steps to go by the value of the solved set's best
//! vector, a lower bound on what its plans gain), and the floor is kept when
//! its mean is higher ([`Comparison::floor_wins`]; the report then gives its
//! estimate) or when too few episodes finished to compare. A completion
//! that runs out of time is dropped too. Where the floor stays, the report
//! keeps the open-loop-prefix bound on the optimum ([`super::prefix`]).

use std::time::Instant;

use add::{Add, AddResult};
use rand::rngs::StdRng;
use rand::SeedableRng;

use super::context::Ctx;
use super::point_backup::{backup, prepare_backups};
use super::projections::Projections;
use super::sampling::best_at;
use crate::model::Model;
use crate::run::simulate::mean_ci;
use crate::solve::factored::{sample_state, sample_step, sampling_order, FactoredBelief};
use crate::solve::unless_interrupted;
use crate::vectors::Vector;

/// Episodes whose beliefs are the completion's points (at most this many
/// points per step, so at most this many vectors per completed set).
pub(super) const COMPLETION_EPISODES: usize = 16;

/// Decisions that the floor's episodes take in all: the episodes of the
/// comparison of the floor with the completed plans number this over the
/// horizon, at least [`FEWEST_EPISODES`] (the first [`COMPLETION_EPISODES`]
/// also give the completion's points). Models of at most [`SMALL_MODEL`]
/// states, whose belief updates cost little, take [`SMALL_MODEL_DECISIONS`]:
/// their rewards can be rare and large (Tiger's 8-step floor needs thousands
/// of episodes to be told from plans 0.6 better).
pub(super) const ESTIMATE_DECISIONS: usize = 2048;

/// [`ESTIMATE_DECISIONS`] for small models.
pub(super) const SMALL_MODEL_DECISIONS: usize = 65_536;

/// The most states of a small model.
pub(super) const SMALL_MODEL: u128 = 64;

/// The fewest episodes the floor runs (unless interrupted).
pub(super) const FEWEST_EPISODES: usize = 32;

/// The fewest episodes a comparison takes (fewer give no standard errors to
/// speak of; the floor then stays).
pub(super) const MIN_COMPARED: usize = 8;

/// Whether a cut solve of `model` is completed: not with information rewards
/// or action constraints (whose sets need the backups of [`super::ir`] and
/// [`super::compliance`] at every point).
pub(super) fn applies(model: &Model) -> bool {
    model.ir_factors.is_empty() && model.constraints.is_none()
}

/// The floor's episodes from `b0`, run before the point backups.
pub(super) struct FloorEpisodes {
    /// Each episode's generator seed (the plans' episodes reuse them).
    seeds: Vec<u64>,
    /// `beliefs[e][t]`: episode `e`'s belief at decision `t` (shorter when an
    /// observation was impossible on the factored belief).
    beliefs: Vec<Vec<FactoredBelief>>,
    /// `returns[e][t]`: its discounted rewards before decision `t`.
    returns: Vec<Vec<f64>>,
    /// Seconds they took (the plans' episodes take about as long).
    pub(super) seconds: f64,
}

/// How the episodes choose actions: as the floor does (QMDP's vector best at
/// the belief; QMDP's state policy where the floor has no set), or by the
/// sets `by_togo` (`by_togo[j]` with `j` steps to go).
enum Acting<'a> {
    Floor(&'a [Vec<Vector>], &'a [Add]),
    Plans(&'a [Vec<Vector>]),
}

impl Acting<'_> {
    fn action(
        &self,
        model: &mut Model,
        togo: usize,
        t: usize,
        b: &FactoredBelief,
        assign: &[usize],
    ) -> AddResult<usize> {
        Ok(match *self {
            Acting::Plans(by_togo) => {
                let set = &by_togo[togo];
                set[best_at(model, b, set)?.0].action
            }
            Acting::Floor(floor, qmdp) => match floor.get(togo) {
                Some(f) if !f.is_empty() => f[best_at(model, b, f)?.0].action,
                _ => model.mgr.eval(qmdp[t.min(qmdp.len() - 1)], assign)? as usize,
            },
        })
    }
}

/// One episode of `decisions` decisions of `acting` from a state drawn from
/// `start`, with the generator seeded by `seed`: its beliefs at each decision
/// (and after the last) and the discounted rewards before each.
fn episode(
    model: &mut Model,
    (seed, gamma, h): (u64, f64, usize),
    start: &FactoredBelief,
    acting: &Acting<'_>,
    (orders, decisions): (&[Vec<usize>], usize),
) -> AddResult<(Vec<FactoredBelief>, Vec<f64>)> {
    let mut rng = StdRng::seed_from_u64(seed);
    let mut b = start.clone();
    let mut s = sample_state(&mut rng, &b);
    let (mut ret, mut discount) = (0.0, 1.0);
    let mut beliefs = Vec::with_capacity(decisions + 1);
    let mut returns = Vec::with_capacity(decisions + 1);
    for t in 0..decisions {
        beliefs.push(b.clone());
        returns.push(ret);
        let mut assign = vec![0usize; model.mgr.var_count()];
        for (i, sv) in model.state_vars.iter().enumerate() {
            assign[sv.var.index()] = s[i];
        }
        let a = acting.action(model, h - t, t, &b, &assign)?;
        ret += discount * model.mgr.eval(model.actions[a].reward, &assign)?;
        discount *= gamma;
        let (s2, o) = sample_step(model, &mut rng, &s, a, &orders[a])?;
        let Some((b2, _)) = b.update(model, a, &o)? else {
            return Ok((beliefs, returns));
        };
        s = s2;
        b = b2;
    }
    beliefs.push(b);
    returns.push(ret);
    Ok((beliefs, returns))
}

/// The starting beliefs of the episodes: `b0`, and the model's extra initial
/// beliefs, in turn.
fn starts(model: &mut Model, b0: &FactoredBelief) -> AddResult<Vec<FactoredBelief>> {
    let mut starts = vec![b0.clone()];
    for (_, f) in model.extra_inits.clone() {
        starts.push(FactoredBelief::from_joint(model, f)?);
    }
    Ok(starts)
}

fn orders(model: &mut Model) -> AddResult<Vec<Vec<usize>>> {
    (0..model.actions.len())
        .map(|a| sampling_order(model, a))
        .collect()
}

/// Runs the floor's episodes (see [`ESTIMATE_DECISIONS`]) of `h` decisions from `b0`
/// (seeds drawn from `seed`, not the solve's generator, so the point backups
/// sample as they would without them); the manager's interrupt ends them with
/// the episodes done.
pub(super) fn floor_episodes(
    model: &mut Model,
    (seed, gamma, h): (u64, f64, usize),
    b0: &FactoredBelief,
    (floor, qmdp): (&[Vec<Vector>], &[Add]),
) -> AddResult<FloorEpisodes> {
    let t0 = Instant::now();
    let mut seeder = StdRng::seed_from_u64(seed ^ 0x636f_6d70_6c65_7465);
    let decisions = if model.state_count() <= SMALL_MODEL {
        SMALL_MODEL_DECISIONS
    } else {
        ESTIMATE_DECISIONS
    };
    let n = (decisions / h.max(1)).max(FEWEST_EPISODES);
    let seeds: Vec<u64> = (0..n).map(|_| rand::Rng::gen(&mut seeder)).collect();
    let starts = starts(model, b0)?;
    let orders = orders(model)?;
    let acting = Acting::Floor(floor, qmdp);
    let mut out = FloorEpisodes {
        seeds: Vec::new(),
        beliefs: Vec::new(),
        returns: Vec::new(),
        seconds: 0.0,
    };
    for (e, &seed) in seeds.iter().enumerate() {
        let start = &starts[e % starts.len()];
        let r = episode(model, (seed, gamma, h), start, &acting, (&orders, h));
        // An interruption keeps the episodes done.
        let Some((b, r)) = unless_interrupted(r)? else {
            break;
        };
        out.seeds.push(seed);
        out.beliefs.push(b);
        out.returns.push(r);
    }
    out.seconds = t0.elapsed().as_secs_f64();
    Ok(out)
}

/// The comparison of the floor with the completed plans at the decisions
/// before `k` steps to go, on the same episodes (see the module's
/// documentation): each episode's discounted rewards of those decisions plus
/// the discounted value at the belief reached of the `k`-step set's best
/// vector.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize)]
pub struct Comparison {
    /// The floor's mean.
    pub floor: f64,
    /// The plans' mean.
    pub plans: f64,
    /// The standard error of the mean difference.
    pub standard_error: f64,
    /// The standard error of the floor's mean.
    pub floor_error: f64,
    /// Episodes compared.
    pub episodes: usize,
}

impl Comparison {
    /// Whether the floor stays: its mean is above the plans' in the same
    /// episodes. QMDP at those decisions is the anytime floor that a cut
    /// solve promises; plans replace it only where the episodes find them at
    /// least as good.
    pub(super) fn floor_wins(&self) -> bool {
        self.floor > self.plans
    }
}

/// Extends `by_togo` (`by_togo[j]` the set with `j` steps to go, at least the
/// zero set and one more) towards `h` steps to go with the completion's
/// backups at the beliefs of the floor's `episodes`, until the manager's
/// interrupt, collecting garbage after each step (`roots` holds the solve's
/// other live diagrams); a step cut short is dropped. Returns the steps added, and, when
/// every step was, the comparison of the plans with the floor (none with
/// extra initial beliefs, whose value weighs each start: their floor stays).
pub(super) fn complete(
    model: &mut Model,
    ctx: &mut Ctx,
    (by_togo, roots): (&mut Vec<Vec<Vector>>, &mut dyn add::Roots),
    h: usize,
    b0: &FactoredBelief,
    episodes: &FloorEpisodes,
) -> AddResult<(usize, Option<Comparison>)> {
    let done = by_togo.len() - 1;
    if done >= h {
        return Ok((0, None));
    }
    let until = h - done;
    // The points of decision t (h - t steps to go), without repeats; a
    // decision no episode reached takes the decision before's.
    let far =
        |points: &[FactoredBelief], b: &FactoredBelief| points.iter().all(|p| p.distance(b) > 1e-3);
    let mut points: Vec<Vec<FactoredBelief>> = vec![Vec::new(); until];
    let starts = starts(model, b0)?;
    for s0 in &starts {
        if far(&points[0], s0) {
            points[0].push(s0.clone());
        }
    }
    for ep in episodes.beliefs.iter().take(COMPLETION_EPISODES) {
        for (t, b) in ep.iter().enumerate().take(until).skip(1) {
            if far(&points[t], b) {
                points[t].push(b.clone());
            }
        }
    }
    for t in 1..until {
        if points[t].is_empty() {
            points[t] = points[t - 1].clone();
        }
    }
    let mut added = 0;
    for j in done + 1..=h {
        let prev = &by_togo[j - 1];
        let mut proj = Projections::new(model, ctx.state_table);
        if unless_interrupted(prepare_backups(model, ctx, prev, &mut proj))?.is_none() {
            break;
        }
        let mut set: Vec<Vector> = Vec::new();
        let mut cut = false;
        for b in &points[h - j] {
            match unless_interrupted(backup(model, ctx, b, prev, &mut proj, None))? {
                Some((Some(v), _)) => {
                    if !set
                        .iter()
                        .any(|x| x.alpha == v.alpha && x.action == v.action)
                    {
                        set.push(v);
                    }
                }
                _ => {
                    cut = true;
                    break;
                }
            }
        }
        if cut || set.is_empty() {
            break;
        }
        by_togo.push(set);
        added += 1;
        // The step's diagrams but its vectors are garbage (`roots`: every
        // other live diagram of the solve).
        drop(proj);
        model.gc(&mut (&mut *by_togo, &mut *roots))?;
    }
    if by_togo.len() <= h || starts.len() > 1 {
        return Ok((added, None));
    }
    let compared = unless_interrupted(compare(model, ctx.gamma, by_togo, (h, done), episodes))?;
    Ok((added, compared.flatten()))
}

/// The plans' episodes beside the floor's (see [`Comparison`]); `None` with
/// fewer than [`MIN_COMPARED`] episodes that both finished.
fn compare(
    model: &mut Model,
    gamma: f64,
    by_togo: &[Vec<Vector>],
    (h, done): (usize, usize),
    episodes: &FloorEpisodes,
) -> AddResult<Option<Comparison>> {
    let until = h - done;
    let solved = &by_togo[done];
    let orders = orders(model)?;
    let acting = Acting::Plans(by_togo);
    let mut diffs = Vec::new();
    let mut floors = Vec::new();
    let mut plans_sum = 0.0;
    for (e, &seed) in episodes.seeds.iter().enumerate() {
        let (fb, fr) = (&episodes.beliefs[e], &episodes.returns[e]);
        if fb.len() <= until {
            continue;
        }
        let start = &fb[0];
        let (pb, pr) = episode(model, (seed, gamma, h), start, &acting, (&orders, until))?;
        if pb.len() <= until {
            continue;
        }
        let tail = gamma.powi(until as i32);
        let f = fr[until] + tail * best_at(model, &fb[until], solved)?.1;
        let p = pr[until] + tail * best_at(model, &pb[until], solved)?.1;
        floors.push(f);
        plans_sum += p;
        diffs.push(f - p);
    }
    if diffs.len() < MIN_COMPARED {
        return Ok(None);
    }
    let n = diffs.len() as f64;
    let (mean, error) = mean_and_error(&diffs);
    let (floor, floor_error) = mean_and_error(&floors);
    Ok(mean.is_finite().then_some(Comparison {
        floor,
        plans: plans_sum / n,
        standard_error: error,
        floor_error,
        episodes: diffs.len(),
    }))
}

/// The mean of `xs` (at least two) and its standard error (from
/// [`mean_ci`]'s sample standard deviation).
pub(super) fn mean_and_error(xs: &[f64]) -> (f64, f64) {
    let (mean, sd, _) = mean_ci(xs);
    (mean, sd / (xs.len() as f64).sqrt())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn comparison(floor: f64, plans: f64, standard_error: f64, floor_error: f64) -> Comparison {
        Comparison {
            floor,
            plans,
            standard_error,
            floor_error,
            episodes: 32,
        }
    }

    #[test]
    fn the_floor_stays_where_its_episodes_do_better() {
        assert!(comparison(340.0, 325.0, 3.0, 4.0).floor_wins());
        assert!(!comparison(153.7, 155.0, 7.3, 4.0).floor_wins());
        assert!(!comparison(4.5, 4.5, 0.0, 1.0).floor_wins());
    }

    #[test]
    fn means_and_standard_errors() {
        let (m, e) = mean_and_error(&[1.0, 2.0, 3.0, 4.0]);
        assert!((m - 2.5).abs() < 1e-12);
        // Sample variance 5/3, over 4 values.
        assert!((e - (5.0f64 / 3.0 / 4.0).sqrt()).abs() < 1e-12);
    }
}
