//! The result of a solve (one vector set, or one per decision step) and its
//! checkpoints.

use super::selection::Fill;
use add::{Add, AddResult, Roots};

use crate::model::Model;
use crate::policy::{PolicyError, PolicyFile, SolverInfo};
use crate::solve::{peak_memory_bytes, Report, StopReason};
use crate::vectors::Vector;

/// The result of a POMDP solve.
#[derive(Clone, Debug)]
pub struct PerseusSolution {
    /// One vector set (stationary), or one per decision step (`steps[t]` with
    /// `H - t` steps to go).
    pub steps: Vec<Vec<Vector>>,
    /// Iterations (infinite horizon) or backed-up steps (finite) performed.
    pub iterations: u64,
    /// Largest improvement at a point in the last iteration.
    pub improvement: f64,
    /// Why the solve stopped.
    pub stop_reason: StopReason,
    /// `V(b0)`, exact: `max_k sum_s b0(s) alpha_k(s)` with the joint initial
    /// belief; for a finite horizon cut short, the bound of
    /// [`prefix`](Self::prefix) where there is one; the written policy's
    /// exact value instead where [`written_value`](Self::written_value) is
    /// there.
    pub initial_value: f64,
    /// Belief points in the last round.
    pub belief_points: usize,
    /// Finite horizon: steps to go actually solved (less than the horizon when
    /// the solve was stopped; then `initial_value` is the bound of
    /// [`prefix`](Self::prefix), or that many steps' value without one).
    pub steps_solved: Option<u32>,
    /// Finite horizon: how many of the first decisions (those past the steps
    /// solved) take QMDP's vectors, the anytime floor (0 for infinite horizons).
    pub qmdp_decisions: u32,
    /// Finite horizon cut short: the open-loop-prefix plan whose value is
    /// `initial_value` (a lower bound on the optimum; see
    /// [`super::prefix`]); `None` when complete, or for models whose value
    /// stays the solved set's (information rewards, action constraints).
    pub prefix: Option<super::prefix::PrefixBound>,
    /// Finite horizon cut short: the backups at few points that completed
    /// its first decisions ([`super::completion`]), when there were any.
    pub completion: Option<Completion>,
    /// Finite horizon cut short: how the fill of the decisions the point
    /// backups did not reach was chosen, and the written policy's estimated
    /// value ([`super::selection`]).
    pub selection: Option<super::selection::Selection>,
    /// Infinite horizon: each belief-sampling round as it ended (empty for
    /// finite horizons).
    pub rounds: Vec<RoundSummary>,
    /// Discount used.
    pub discount: f64,
    /// Horizon used.
    pub horizon: Option<u32>,
    /// An upper bound on the optimal `V*(b0)`, when one was computed, and
    /// which bound it is (`qmdp`, `qmdp_cut`, `fib` or `sawtooth`, [`super::upper`]).
    pub upper_bound: Option<(f64, super::upper::UpperKind)>,
    /// Finite horizon, where the written policy's value is not the plans'
    /// (cut short without a completion, or QMDP's vectors written at first
    /// decisions): its exact value at `b0` and the beliefs of its
    /// observation tree, when that tree is small
    /// ([`super::written_value`]); `initial_value` is then that value.
    pub written_value: Option<(f64, usize)>,
}

/// A lower bound on the value at `b0` of the policy written
/// ([`PerseusSolution::written_bound`]).
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize)]
pub struct WrittenBound {
    /// The bound.
    pub value: f64,
    /// 1 for a sure bound; else the probability that it holds with.
    pub confidence: f64,
    /// Where it comes from: `plans` (V(b0): the written vectors are
    /// conditional plans' values, or below them, and the policy, choosing
    /// the best vector at each exact belief, does at least as well), `exact`
    /// (the written policy's whole tree of observations on exact beliefs,
    /// [`super::written_value`]) or `episodes` (the selection's confidence
    /// bound, [`super::selection::LowerBound`], for the policy as `simulate`
    /// runs it).
    pub kind: &'static str,
}

/// The completion of a finite-horizon solve cut short ([`super::completion`]).
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize)]
pub struct Completion {
    /// Decisions backed up by the completion (at most the horizon less
    /// `solved`; fewer when it was cut short too).
    pub decisions: u32,
    /// Steps to go the point backups solved before it.
    pub solved: u32,
    /// Whether the completed plans were written (else the floor was kept:
    /// the completion was cut short, too few episodes compared, or the floor did better in them).
    pub written: bool,
    /// The completed first set's value at `b0`, when every decision was
    /// completed (the reported value when written).
    pub certified: Option<f64>,
    /// The comparison of the completed plans with the floor, when every
    /// decision was completed.
    pub comparison: Option<super::completion::Comparison>,
}

/// How a belief-sampling round of an infinite-horizon solve ended.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize)]
pub struct RoundSummary {
    /// Its belief points.
    pub points: usize,
    /// Iterations done by its end (over all rounds).
    pub iterations: u64,
    /// `V(b0)` at its end.
    pub value: f64,
    /// Whether it ended by the stopping rule (the improvement stayed below the
    /// tolerance for `patience` iterations), not by its share of the
    /// iterations or a limit.
    pub settled: bool,
    /// Whether `V(b0)` at its end is above the previous round's end by more
    /// than the tolerance (its points and iterations still found more; always
    /// false for the first round).
    pub raised: bool,
}

impl RoundSummary {
    /// The summary of the round after `before`, with `(points, iterations,
    /// value)` at its end.
    pub(super) fn after(
        before: &[RoundSummary],
        (points, iterations, value): (usize, u64, f64),
        settled: bool,
        tol: f64,
    ) -> RoundSummary {
        let raised = before.last().is_some_and(|p| value - p.value > tol);
        RoundSummary {
            points,
            iterations,
            value,
            settled,
            raised,
        }
    }
}

/// A relative gap between the bounds at `b0` below which no plateau is
/// reported (the policy is then within it of optimal anyway).
pub const PLATEAU_GAP: f64 = 1e-4;

impl PerseusSolution {
    /// When `V(b0)` still rose in the last round (by more than the tolerance
    /// over the previous round's end) and the solve then stopped for want of
    /// rounds or iterations, a sentence saying so: the stopping rule may have
    /// stopped on a plateau that more iterations or points would break. `None`
    /// otherwise, and when the bounds' relative gap is within [`PLATEAU_GAP`].
    pub fn plateau_note(&self) -> Option<String> {
        if !matches!(
            self.stop_reason,
            StopReason::Converged | StopReason::IterationLimit
        ) || self.gap().is_some_and(|(_, rel)| rel <= PLATEAU_GAP)
        {
            return None;
        }
        let [.., prev, last] = self.rounds.as_slice() else {
            return None;
        };
        last.raised.then(|| {
            format!(
                "V(b0) still rose in the last of {} rounds ({:.6} at its end against {:.6} at \
                 the previous one's, on {} belief points): the solve may have stopped on a \
                 plateau; more iterations or points (--iterations, --rounds, --beliefs) may find \
                 more",
                self.rounds.len(),
                last.value,
                prev.value,
                last.points
            )
        })
    }

    /// This solution as a checkpoint of a solve still running (its stop reason
    /// [`StopReason::Checkpoint`]).
    pub fn as_checkpoint(&self) -> PerseusSolution {
        PerseusSolution {
            stop_reason: StopReason::Checkpoint,
            ..self.clone()
        }
    }

    /// The policy file of this solution (`options`: the solve's options as
    /// given, recorded for reproducibility).
    pub fn to_policy(
        &self,
        model: &Model,
        options: Vec<(String, String)>,
    ) -> Result<PolicyFile, PolicyError> {
        let solver = SolverInfo {
            algorithm: "perseus".to_string(),
            iterations: self.iterations,
            bellman_error: self.improvement.is_finite().then_some(self.improvement),
            converged: self.converged(),
            stop_reason: self.stop_reason.describe().to_string(),
            error_bound: None,
            options,
            initial_value: self.initial_value.is_finite().then_some(self.initial_value),
            upper_bound: self.upper_bound.map(|u| u.0),
            upper_bound_kind: self.upper_bound.map(|u| u.1.name().to_string()),
        };
        PolicyFile::for_vectors(model, &self.steps, (self.discount, self.horizon), solver)
    }

    /// A lower bound on the value at `b0` of the finite-horizon policy
    /// written: V(b0) where the written vectors are its plans (complete
    /// solves that keep their plans, completed cut solves: each vector is a
    /// backup of the next step's set, at most the value of its plan, so
    /// choosing the best vector at each exact belief does at least as well)
    /// or where it is the policy's exact value; else the selection's 95%
    /// confidence bound, when there was a selection (QMDP's vectors or a
    /// reused set at some decisions, whose value no vector gives). `None` for
    /// infinite horizons: their V(b0) bounds the optimum, but Perseus keeps
    /// an old vector wherever a new one does not improve, so the set need
    /// not bound the policy that acts on it.
    pub fn written_bound(&self) -> Option<WrittenBound> {
        let sure = |kind| {
            self.initial_value.is_finite().then_some(WrittenBound {
                value: self.initial_value,
                confidence: 1.0,
                kind,
            })
        };
        let plans_written = match (self.horizon, self.steps_solved) {
            _ if self.written_value.is_some() => return sure("exact"),
            (None, _) => return None,
            (_, None) => true,
            (Some(h), Some(k)) if k >= h => !matches!(
                self.selection.as_ref().map(|s| s.chosen),
                Some(Fill::Switch(j)) if j < h
            ),
            _ => self.completion.is_some_and(|c| c.written),
        };
        if plans_written {
            return sure("plans");
        }
        self.selection.as_ref().map(|sel| WrittenBound {
            value: sel.estimate.lower_bound.value,
            confidence: sel.estimate.lower_bound.confidence,
            kind: "episodes",
        })
    }

    /// What [`initial_value`](Self::initial_value) is, in a sentence (for the
    /// report), naming actions as `model` does.
    pub fn initial_value_meaning(&self, model: &Model) -> String {
        let text = self.plain_meaning(model);
        if model.known_at_start.is_empty() {
            return text;
        }
        let names: Vec<&str> = model
            .known_at_start
            .iter()
            .map(|&i| model.state_vars[i].name.as_str())
            .collect();
        format!(
            "{text}; with {} known at step 0 (as in SARSOP's MOMDPs), b0 given each value, \
             averaged over b0",
            names.join(", ")
        )
    }

    /// [`initial_value_meaning`](Self::initial_value_meaning) without the
    /// values known at start.
    fn plain_meaning(&self, model: &Model) -> String {
        if let (Some(h), Some(k), Some((_, n))) =
            (self.horizon, self.steps_solved, self.written_value)
        {
            let fill = match &self.selection {
                Some(sel) => format!("; {}", selection_clause(sel, h)),
                None if self.qmdp_decisions > 0 => format!(
                    "; {} of its {h} decisions act as QMDP does",
                    self.qmdp_decisions
                ),
                None => String::new(),
            };
            return format!(
                "the exact value at b0 of the policy written, over its whole tree of \
                 observations ({n} beliefs; at each decision the vector best at the exact \
                 belief, as `simulate` runs it): a lower bound on the {h}-step optimum (the \
                 point backups solved {k} of the {h} steps to go{fill})"
            );
        }
        let (Some(h), Some(k)) = (self.horizon, self.steps_solved) else {
            return match self.horizon {
                Some(h) => format!(
                    "V(b0) of the first step's vectors: a lower bound on the {h}-step optimum, \
                     the value of their conditional plans"
                ),
                None => "V(b0) of the vectors: a lower bound on the optimum, the value of \
                         their conditional plans"
                    .to_string(),
            };
        };
        if k >= h {
            return match self.selection.as_ref().map(|s| s.chosen) {
                Some(Fill::Switch(j)) if j < h => format!(
                    "V(b0) of the point backups' first-step vectors: a lower bound on the \
                     {h}-step optimum, the value of their conditional plans; not the value of \
                     the policy written, {}{}",
                    switched_clause(self.qmdp_decisions, h - j),
                    self.estimate_clause()
                ),
                Some(_) => format!(
                    "V(b0) of the first step's vectors: a lower bound on the {h}-step optimum \
                     and on the value of the policy written, the value of their conditional \
                     plans{}",
                    self.estimate_clause()
                ),
                None => format!(
                    "V(b0) of the first step's vectors: a lower bound on the {h}-step optimum, \
                     the value of their conditional plans"
                ),
            };
        }
        // Decisions past the point backups: completed by plans, or the floor's.
        if self.completion.is_some_and(|c| c.written) {
            return format!(
                "V(b0) of the first step's vectors: a lower bound on the {h}-step optimum and \
                 on the value of the policy written, the value of their conditional plans \
                 (the point backups were cut after {k} steps to go; the first {} decisions \
                 were backed up at the beliefs of {} episodes that follow QMDP){}",
                h - k,
                super::completion::COMPLETION_EPISODES,
                match self.completion_comparison() {
                    Some(e) => format!(
                        "; {} simulated episodes of those decisions (on the solver's factored \
                         beliefs, each ended by the best plan of the {k} steps to go) estimate \
                         these plans at {:.6} and QMDP at {:.6} (standard error of the \
                         difference {:.6})",
                        e.episodes, e.plans, e.floor, e.standard_error
                    ),
                    None => String::new(),
                }
            );
        }
        let first = match (
            self.qmdp_decisions,
            self.selection.as_ref().map(|s| s.chosen),
        ) {
            (0, Some(Fill::Reuse(j))) if j < k => {
                format!(
                    "its first {} decisions reuse the vectors with {j} steps to go",
                    h - k
                )
            }
            (q, Some(Fill::Switch(_))) if q == h => {
                format!("all its {h} decisions act as QMDP does")
            }
            (q, Some(Fill::Switch(_))) => format!(
                "{q} of its {h} decisions act as QMDP does (those the MDP solve reached), \
                 the others take the point backups' vectors"
            ),
            (0, _) => format!("its first {} decisions reuse those vectors", h - k),
            (q, _) if q == h - k => format!("its first {q} decisions act as QMDP does"),
            (q, _) => format!(
                "{q} of its first {} decisions act as QMDP does, the others reuse those vectors",
                h - k
            ),
        };
        let text = match self.prefix {
            Some(p) => format!(
                "a lower bound on the {h}-step optimum: the value from b0 of {} at {} whatever \
                 is observed, then the best plan of the vectors with {k} steps to go{}; not \
                 the value of the policy written ({first}{})",
                model.actions[p.action].name,
                match p.decisions {
                    1 => "the first decision".to_string(),
                    n => format!("the first {n} decisions"),
                },
                if p.exact {
                    ""
                } else {
                    " (bounded by the least rewards: the exact value passed its budget)"
                },
                self.estimate_clause(),
            ),
            None => format!(
                "V(b0) of the vectors with {k} of the {h} steps to go: the value of the last \
                 {k} decisions' plans from b0, not a bound on the {h}-step policy written \
                 ({first}{})",
                self.estimate_clause()
            ),
        };
        match self
            .completion
            .filter(|c| !c.written)
            .zip(self.completion_comparison())
        {
            Some((c, e)) => format!(
                "{text}; {} simulated episodes (on the solver's factored beliefs, each ended by \
                 the best plan of the {} steps to go) put a lower bound on the policy's value at \
                 about {:.6} (standard error {:.6}), above plans completing those decisions \
                 ({:.6} in the same episodes, standard error of the difference {:.6}; \
                 certified {:.6}), which were therefore not written",
                e.episodes,
                c.solved,
                e.floor,
                e.floor_error,
                e.plans,
                e.standard_error,
                c.certified.unwrap_or(f64::NAN)
            ),
            None => text,
        }
    }

    /// What the selection ([`super::selection`]) says of the policy written,
    /// as the end of a parenthesis of the report's meaning.
    fn estimate_clause(&self) -> String {
        let Some(sel) = &self.selection else {
            return "; simulate to measure it".to_string();
        };
        let e = sel.estimate;
        let b = e.lower_bound;
        format!(
            "; {}; {} {}simulated episodes estimate it at {:.6}, standard error {:.6} \
             (`simulate --seed {} --episodes {}` runs the same ones); with {}% confidence \
             it is at least {:.6} (the better of the empirical Bernstein and Hoeffding bounds, each \
             at half the risk, on the {} compared episodes \
             of {}, returns within [{:.6}, {:.6}])",
            selection_clause(sel, self.horizon.unwrap_or(0)),
            e.episodes,
            if e.fresh { "fresh " } else { "" },
            e.mean,
            e.standard_error,
            e.seed,
            e.episodes,
            100.0 * b.confidence,
            b.value,
            b.episodes,
            match b.fills {
                1 => "the one fill".to_string(),
                k => format!(
                    "the {k} fills, at 1/{k} of the {:.0}% each",
                    100.0 * (1.0 - b.confidence)
                ),
            },
            b.returns_within.0,
            b.returns_within.1
        )
    }

    /// The completion's comparison with the floor, when there was one.
    fn completion_comparison(&self) -> Option<super::completion::Comparison> {
        self.completion.and_then(|c| c.comparison)
    }

    /// `upper - lower` at `b0`, absolute and relative to `max(|upper|, |lower|)`.
    pub fn gap(&self) -> Option<(f64, f64)> {
        let (u, _) = self.upper_bound?;
        let l = self.initial_value;
        let g = (u - l).max(0.0);
        let scale = u.abs().max(l.abs());
        Some((g, if scale > 0.0 { g / scale } else { 0.0 }))
    }

    /// Whether the stopping rule (or the horizon) ended the solve.
    pub fn converged(&self) -> bool {
        matches!(
            self.stop_reason,
            StopReason::Converged | StopReason::HorizonReached | StopReason::TargetGap
        )
    }
}

impl Roots for PerseusSolution {
    fn for_each_root(&mut self, f: &mut dyn FnMut(&mut Add)) {
        self.steps.for_each_root(f);
    }
}

/// `set` with no observation strategies (a checkpoint's: its strategies index
/// the previous iteration's set).
pub(super) fn without_strategies(set: &[Vector]) -> Vec<Vector> {
    set.iter()
        .map(|v| Vector {
            strategy: None,
            ..v.clone()
        })
        .collect()
}

impl PerseusSolution {
    /// The report of a POMDP solution.
    pub fn report(&self, model: &mut Model, seconds: f64) -> AddResult<Report> {
        let sol = self;
        let set = &sol.steps[0];
        let alphas: Vec<add::Add> = set.iter().map(|v| v.alpha).collect();
        let cur = model.current_vars();
        let states = model.state_count() as f64;
        let m = &mut model.mgr;
        // The value over states: the upper envelope of the vectors.
        let env = crate::vectors::envelope(m, &alphas)?.expect("a non-empty set");
        let total = m.sum_out(env, &cur)?;
        let vector_nodes = m.node_count_many(&alphas)?;
        Ok(Report {
            iterations: sol.iterations,
            bellman_error: sol.improvement,
            value_nodes: vector_nodes,
            policy_nodes: set.len(),
            initial_value: sol.initial_value,
            value_min: m.leaf_min(env)?,
            value_max: m.leaf_max(env)?,
            value_mean: m.constant_value(total)?.unwrap_or(f64::NAN) / states,
            seconds,
            peak_memory_bytes: peak_memory_bytes(),
            converged: sol.converged(),
            stop_reason: sol.stop_reason.describe().to_string(),
            error_bound: None,
            discount: sol.discount,
            horizon: sol.horizon,
            vectors: Some(set.len()),
            vector_nodes: Some(vector_nodes),
            belief_points: Some(sol.belief_points),
            steps_solved: sol.steps_solved,
            initial_value_meaning: Some(sol.initial_value_meaning(model)),
            written_value_beliefs: sol.written_value.map(|w| w.1),
            written_lower_bound: sol.written_bound(),
            upper_bound: sol.upper_bound.map(|u| u.0),
            upper_bound_kind: sol.upper_bound.map(|u| u.1.name().to_string()),
            gap: sol.gap().map(|g| g.0),
            relative_gap: sol.gap().map(|g| g.1),
            dense_backups: None,
            reachable_states: None,
            rounds: sol.rounds.clone(),
            plateau: sol.plateau_note(),
            selection: sol.selection.clone(),
            series: Vec::new(),
        })
    }
}

/// Which of a complete solve's first `first` decisions act as QMDP does, when
/// `q` of them take QMDP's vectors (fewer where the MDP solve did not reach
/// their steps to go; the others keep the point backups' vectors).
fn switched_clause(q: u32, first: u32) -> String {
    if q >= first {
        format!("whose first {first} decisions act as QMDP does instead")
    } else {
        format!(
            "{q} of whose first {first} decisions act as QMDP does instead (those whose steps \
             to go the MDP solve reached)"
        )
    }
}

/// How a selection chose the fill written, in words (horizon `h`).
fn selection_clause(sel: &super::selection::Selection, h: u32) -> String {
    let base = sel.tried[0].fill;
    let others = sel.tried.len() - 1;
    let n = sel.episodes;
    match sel.challenge {
        _ if others == 0 => format!(
            "{} is written: no other fill was compared in time",
            base.describe(h)
        ),
        None => format!(
            "{} is written: it had the highest mean return of {} fills on the same {n} \
             simulated episodes",
            base.describe(h),
            others + 1
        ),
        Some(c) if sel.chosen == base => format!(
            "{} is written: of {} fills on the same {n} simulated episodes, the highest mean, \
             {}'s, beat it by {:.6} (standard error of the paired difference {:.6}){}",
            base.describe(h),
            others + 1,
            c.fill.describe(h),
            c.difference,
            c.standard_error,
            match c.fresh {
                Some((d, e)) => format!(
                    ", then by {d:.6} (standard error {e:.6}) on fresh episodes, not above zero"
                ),
                None if c.difference > super::selection::CHALLENGE_Z * c.standard_error => {
                    format!(
                        ", not by {} standard errors, and fresh episodes did not fit in the \
                         time",
                        super::selection::UNCONFIRMED_Z
                    )
                }
                None => format!(", not by {} standard errors", super::selection::CHALLENGE_Z),
            }
        ),
        Some(c) => format!(
            "{} is written instead of {}: it had the highest mean of {} fills on the same {n} \
             simulated episodes, above by {:.6} (standard error of the paired difference \
             {:.6}){}",
            c.fill.describe(h),
            base.describe(h),
            others + 1,
            c.difference,
            c.standard_error,
            match c.fresh {
                Some((d, e)) =>
                    format!(", then by {d:.6} (standard error {e:.6}) on fresh episodes"),
                None => format!(
                    ", more than {} standard errors (fresh episodes did not fit in the time)",
                    super::selection::UNCONFIRMED_Z
                ),
            }
        ),
    }
}

#[cfg(test)]
mod tests {
    use super::switched_clause;

    #[test]
    fn the_switched_decisions_are_counted_as_the_mdp_solve_reached_them() {
        assert_eq!(
            switched_clause(5, 5),
            "whose first 5 decisions act as QMDP does instead"
        );
        let fewer = switched_clause(3, 5);
        assert!(fewer.starts_with("3 of whose first 5 decisions"), "{fewer}");
        assert!(fewer.contains("the MDP solve reached"), "{fewer}");
    }
}
