//! When a solve stops: the stop flag (Ctrl-C), the time and iteration limits,
//! the clock that checks them (and arms the diagram manager's interrupt), and
//! the reasons a solve gives for stopping.

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

use serde::Serialize;

/// A flag that asks a solve to stop at its next check point (set by Ctrl-C).
#[derive(Clone, Debug, Default)]
pub struct StopFlag(Arc<AtomicBool>);

impl StopFlag {
    /// A fresh, unset flag.
    pub fn new() -> Self {
        Self::default()
    }

    /// Asks the solve to stop.
    pub fn stop(&self) {
        self.0.store(true, Ordering::SeqCst)
    }

    /// Whether a stop was asked for.
    pub fn is_set(&self) -> bool {
        self.0.load(Ordering::SeqCst)
    }

    /// The shared flag itself (for the engine's interrupt check).
    pub fn flag(&self) -> Arc<AtomicBool> {
        self.0.clone()
    }

    /// Installs a Ctrl-C handler that sets this flag (once per process; later calls
    /// are ignored).
    pub fn install_ctrlc(&self) {
        let me = self.clone();
        let _ = ctrlc::set_handler(move || me.stop());
    }
}

/// When to stop besides convergence.
#[derive(Clone, Debug, Default)]
pub struct Limits {
    /// Stop after this much wall time.
    pub time_limit: Option<Duration>,
    /// Stop after this many iterations.
    pub max_iterations: Option<u64>,
    /// Stop when this flag is set.
    pub stop: StopFlag,
}

/// Why a solve ended.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum StopReason {
    /// The stopping criterion was met.
    Converged,
    /// A finite-horizon solve did all its backups.
    HorizonReached,
    /// The iteration limit was reached.
    IterationLimit,
    /// The time limit was reached.
    TimeLimit,
    /// Stopped by the user (Ctrl-C).
    Interrupted,
    /// The diagrams reached the node limit (`--max-nodes`).
    NodeLimit,
    /// Not a stop: the solve is still running, and this is a checkpoint of it
    /// (the policy file written after an iteration or a round).
    Checkpoint,
    /// The gap between the upper and the lower bound at the initial belief
    /// reached the target (`--target-gap`).
    TargetGap,
    /// The process's resident memory reached the cap (`--max-memory`).
    MemoryLimit,
}

impl StopReason {
    /// A short description.
    pub fn describe(self) -> &'static str {
        match self {
            StopReason::Converged => "converged",
            StopReason::HorizonReached => "horizon reached",
            StopReason::IterationLimit => "iteration limit reached",
            StopReason::TimeLimit => "time limit reached",
            StopReason::Interrupted => "interrupted",
            StopReason::NodeLimit => "node limit reached",
            StopReason::Checkpoint => "in progress (checkpoint)",
            StopReason::TargetGap => "target gap reached",
            StopReason::MemoryLimit => "memory limit reached",
        }
    }
}

/// Checks the limits at a point of a solve.
#[derive(Clone, Debug)]
pub struct Clock {
    start: Instant,
    limits: Limits,
}

impl Clock {
    /// Starts the clock.
    pub fn start(limits: Limits) -> Self {
        Clock {
            start: Instant::now(),
            limits,
        }
    }

    /// Seconds since the start.
    pub fn elapsed(&self) -> f64 {
        self.start.elapsed().as_secs_f64()
    }

    /// Whether to stop now (time limit or stop flag), and why.
    pub fn interrupted(&self) -> Option<StopReason> {
        if self.limits.stop.is_set() {
            return Some(StopReason::Interrupted);
        }
        match self.limits.time_limit {
            Some(t) if self.start.elapsed() >= t => Some(StopReason::TimeLimit),
            _ => None,
        }
    }

    /// The instant the time limit expires, if any.
    pub fn deadline(&self) -> Option<Instant> {
        self.limits.time_limit.map(|t| self.start + t)
    }

    /// Makes `model`'s diagram operations fail with `AddError::Interrupted` once
    /// the time limit passes or a stop is requested, so that even one long
    /// operation cannot overrun the limit.
    pub fn arm(&self, model: &mut crate::model::Model) {
        model
            .mgr
            .set_interrupt(self.deadline(), Some(self.limits.stop.flag()));
    }

    /// Whether `iterations` reached the iteration limit.
    pub fn out_of_iterations(&self, iterations: u64) -> bool {
        self.limits.max_iterations.is_some_and(|n| iterations >= n)
    }
}

impl Clock {
    /// Why an operation was cut short: the clock's reason, else the node limit.
    pub fn cut_reason(&self) -> StopReason {
        self.interrupted().unwrap_or(StopReason::NodeLimit)
    }
}
