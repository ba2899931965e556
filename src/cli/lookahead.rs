//! The lookahead options of `sperseus simulate` and `sperseus run`
//! (`--lookahead D`, `--step-time S`, `--lookahead-samples N`).

use std::process::ExitCode;
use std::time::Duration;

use clap::Args;

use crate::run::lookahead::{LookaheadOptions, DEFAULT_SAMPLES};
use crate::run::Controller;

/// Online lookahead (POMDP policies).
#[derive(Clone, Debug, Default, Args)]
pub struct LookaheadArgs {
    /// Choose each action by a depth-D expectimax search from the current
    /// belief, with the policy's vectors as leaf values (POMDP policies; D at
    /// least 1; finite horizons cap it at the steps to go).
    #[arg(long, value_name = "D", value_parser = clap::value_parser!(u64).range(1..=1_000_000))]
    pub lookahead: Option<u64>,
    /// The time budget of one lookahead decision, in seconds (positive,
    /// finite): iterative deepening keeps the deepest depth completed, and the
    /// policy's action when not even depth 1 completes. Without it the full
    /// depth is searched.
    #[arg(long, value_name = "SECONDS", value_parser = parse_step_time, requires = "lookahead")]
    pub step_time: Option<Duration>,
    /// Observations drawn per belief and action when the joint observations
    /// of positive probability are too many to enumerate (more than
    /// max(32, N)); at least 1, default 8.
    #[arg(long, value_name = "N", value_parser = clap::value_parser!(u64).range(1..=1_000_000), requires = "lookahead")]
    pub lookahead_samples: Option<u64>,
}

/// `--step-time`: a positive, finite number of seconds.
pub fn parse_step_time(s: &str) -> Result<Duration, String> {
    let x: f64 = s
        .trim()
        .parse()
        .map_err(|_| format!("`{s}` is not a number of seconds"))?;
    if !(x.is_finite() && x > 0.0) {
        return Err(format!(
            "the step time must be positive and finite, not {s}"
        ));
    }
    Duration::try_from_secs_f64(x).map_err(|e| format!("step time {s}: {e}"))
}

impl LookaheadArgs {
    /// The options, if `--lookahead` was given (`seed`: the command's seed).
    pub fn options(&self, seed: u64) -> Option<LookaheadOptions> {
        let depth = self.lookahead?;
        Some(LookaheadOptions {
            depth: usize::try_from(depth).unwrap_or(usize::MAX),
            step_time: self.step_time,
            samples: self.lookahead_samples.map_or(DEFAULT_SAMPLES, |n| {
                usize::try_from(n).unwrap_or(usize::MAX)
            }),
            seed,
        })
    }

    /// Sets the controller's lookahead, printing an error (exit code 2) when
    /// it refuses the options.
    pub fn apply(&self, ctrl: &mut Controller, seed: u64) -> Result<(), ExitCode> {
        let Some(o) = self.options(seed) else {
            return Ok(());
        };
        ctrl.set_lookahead(Some(o)).map_err(|e| {
            eprintln!("error: --lookahead: {e}");
            ExitCode::from(2)
        })
    }
}

/// The controller's lookahead totals as JSON: `decisions`, `mean_depth`,
/// `fallbacks`, `changed` (decisions whose action differs from the policy's),
/// `mean_seconds` and `max_seconds` per decision, and the options `depth`,
/// `step_time` (null: none) and `samples`.
pub fn stats_json(ctrl: &Controller) -> serde_json::Value {
    let s = ctrl.lookahead_stats();
    let n = s.decisions.max(1) as f64;
    let o = ctrl.lookahead();
    serde_json::json!({
        "depth": o.map(|o| o.depth),
        "step_time": o.and_then(|o| o.step_time).map(|d| d.as_secs_f64()),
        "samples": o.map(|o| o.samples),
        "decisions": s.decisions,
        "mean_depth": s.depth_sum as f64 / n,
        "fallbacks": s.fallbacks,
        "changed": s.changed,
        "mean_seconds": s.seconds / n,
        "max_seconds": s.max_seconds,
    })
}

/// The controller's lookahead totals as text.
pub fn stats_text(ctrl: &Controller) -> String {
    let s = ctrl.lookahead_stats();
    let n = s.decisions.max(1) as f64;
    format!(
        "lookahead: {} decisions, mean depth {:.2}, {} fallbacks to the policy, {} changed actions, {:.4} s per decision (max {:.4} s)\n",
        s.decisions,
        s.depth_sum as f64 / n,
        s.fallbacks,
        s.changed,
        s.seconds / n,
        s.max_seconds
    )
}
