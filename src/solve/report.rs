//! What a solve tells: progress events while it runs, and the JSON summary of
//! `solve --report FILE`.

use serde::Serialize;

/// A progress event of a solve.
#[derive(Clone, Debug, Serialize)]
pub struct ProgressEvent {
    /// Iteration (backup) number.
    pub iteration: u64,
    /// Sup-norm change of the value in this iteration (MDP) or the best
    /// improvement at a belief point (POMDP).
    pub bellman_error: f64,
    /// Node count of the value function.
    pub value_nodes: usize,
    /// Node count of the policy (MDP) or number of vectors (POMDP).
    pub policy_nodes: usize,
    /// Seconds since the start.
    pub elapsed: f64,
    /// The value of the current iterate at the initial belief, when the
    /// solver computed it: `V(b0)` of the vector set (POMDPs), `E_{b0}[V]` of
    /// the value function (MDPs; with a finite horizon, that of the steps to
    /// go solved so far).
    pub value: Option<f64>,
    /// Free text (e.g. `round 2`, `V(b0) 12.3`).
    pub note: String,
    /// The value at the initial belief after this iteration, when known
    /// (POMDP: of the vector set; MDP: `E_init[V_n]`).
    pub initial_value: Option<f64>,
}

/// One iteration of a solve, as the report's `series` records it.
#[derive(Clone, Debug, Serialize)]
pub struct SeriesPoint {
    /// Iteration (backup) number; finite horizon: steps to go.
    pub iteration: u64,
    /// The value at the initial belief, when known.
    pub initial_value: Option<f64>,
    /// The event's Bellman error (MDP) or best improvement (POMDP).
    pub bellman_error: f64,
    /// Node count of the policy (MDP) or number of vectors (POMDP).
    pub policy_nodes: usize,
    /// Seconds since the start.
    pub elapsed: f64,
}

impl SeriesPoint {
    /// The series point of a progress event.
    pub fn of(e: &ProgressEvent) -> SeriesPoint {
        SeriesPoint {
            iteration: e.iteration,
            initial_value: e.initial_value.filter(|v| v.is_finite()),
            bellman_error: e.bellman_error,
            policy_nodes: e.policy_nodes,
            elapsed: e.elapsed,
        }
    }
}

/// The JSON summary of `solve --report FILE`.
#[derive(Clone, Debug, Default, Serialize)]
pub struct Report {
    /// Iterations (backups) performed.
    pub iterations: u64,
    /// The last Bellman error.
    pub bellman_error: f64,
    /// Node count of the (first-step) value function.
    pub value_nodes: usize,
    /// Node count of the (first-step) policy.
    pub policy_nodes: usize,
    /// Value at the initial belief.
    pub initial_value: f64,
    /// Smallest value over states.
    pub value_min: f64,
    /// Largest value over states.
    pub value_max: f64,
    /// Mean value over states.
    pub value_mean: f64,
    /// Solve time in seconds.
    pub seconds: f64,
    /// Peak resident memory of the process.
    pub peak_memory_bytes: u64,
    /// Whether the stopping criterion was met.
    pub converged: bool,
    /// Why the solve stopped.
    pub stop_reason: String,
    /// Bound on the distance to the optimal value, when known.
    pub error_bound: Option<f64>,
    /// Discount solved for.
    pub discount: f64,
    /// Horizon solved for (`None`: infinite).
    pub horizon: Option<u32>,
    /// POMDP: number of alpha vectors (first step).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub vectors: Option<usize>,
    /// POMDP: distinct nodes of all alpha vectors (first step).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub vector_nodes: Option<usize>,
    /// POMDP: belief points used.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub belief_points: Option<usize>,
    /// Finite-horizon POMDP: steps to go solved (below the horizon when stopped
    /// early; `initial_value_meaning` then says what `initial_value` is).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub steps_solved: Option<u32>,
    /// POMDP: what `initial_value` is.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub initial_value_meaning: Option<String>,
    /// Finite-horizon POMDP: present when `initial_value` is the exact value
    /// of the policy written, computed over its whole tree of observations:
    /// the beliefs that tree took.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub written_value_beliefs: Option<usize>,
    /// POMDP: a lower bound on the value at the initial belief of the policy
    /// written, with its confidence and kind
    /// ([`crate::solve::perseus::PerseusSolution::written_bound`]): the same
    /// as `initial_value` with confidence 1 where that bounds it.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub written_lower_bound: Option<crate::solve::perseus::WrittenBound>,
    /// POMDP: an upper bound on the optimal value at the initial belief.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub upper_bound: Option<f64>,
    /// Which bound `upper_bound` is: `qmdp`, `qmdp_cut` (a finite horizon whose MDP solve was
    /// cut: the greatest rewards before the steps it reached), `fib` or `sawtooth`.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub upper_bound_kind: Option<String>,
    /// `upper_bound - initial_value` (at least 0).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub gap: Option<f64>,
    /// `gap / max(|upper_bound|, |initial_value|)`.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub relative_gap: Option<f64>,
    /// MDP: backups computed on dense tables ([`dense_backup`]).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub dense_backups: Option<u64>,
    /// MDP with `--reachable`: the states reachable from the initial state
    /// (within the horizon). `value_min`, `value_max` and `value_mean` are
    /// then over the first decision's states.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub reachable_states: Option<f64>,
    /// Infinite-horizon POMDP: each belief-sampling round as it ended.
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub rounds: Vec<crate::solve::perseus::RoundSummary>,
    /// Infinite-horizon POMDP: set when the last round still raised `V(b0)`
    /// before the solve stopped for want of rounds or iterations ([`crate::solve::perseus::PerseusSolution::plateau_note`]).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub plateau: Option<String>,
    /// Finite-horizon POMDP cut short: the fills of its unsolved decisions
    /// compared by simulated episodes, the one written, and the written
    /// policy's estimated value ([`crate::solve::perseus::Selection`]).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub selection: Option<crate::solve::perseus::Selection>,
    /// Per iteration: `V(b0)`, the error and the policy's size (what `sperseus
    /// plot convergence` draws); filled by `sperseus solve --report`.
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub series: Vec<SeriesPoint>,
}

/// Peak resident memory of this process (Linux `VmHWM`), 0 when unknown.
pub fn peak_memory_bytes() -> u64 {
    let Ok(status) = std::fs::read_to_string("/proc/self/status") else {
        return 0;
    };
    status
        .lines()
        .find(|l| l.starts_with("VmHWM:"))
        .and_then(|l| l.split_whitespace().nth(1))
        .and_then(|kb| kb.parse::<u64>().ok())
        .map_or(0, |kb| kb * 1024)
}
