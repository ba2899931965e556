//! When a solve stops: the stop flag (Ctrl-C), the time, iteration and memory
//! limits, the clock that checks them (and arms the diagram manager's
//! interrupt), and the reasons a solve gives for stopping.
//!
//! The memory cap (`--max-memory`) is watched by a thread that the clock
//! starts: every [`MEMORY_POLL`] it reads the process's resident memory
//! ([`resident_memory`]) and, once it exceeds the cap, sets the stop flag with
//! the memory as its reason, so the solve stops the way Ctrl-C stops it (the
//! manager's interrupt cuts the operation under way) and reports
//! [`StopReason::MemoryLimit`].

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Weak};
use std::time::{Duration, Instant};

use serde::Serialize;

/// A flag that asks a solve to stop at its next check point (set by Ctrl-C,
/// or by the memory watcher of [`Limits::max_memory`]).
#[derive(Clone, Debug, Default)]
pub struct StopFlag {
    stop: Arc<AtomicBool>,
    /// Set (before `stop`) when the stop is for memory.
    memory: Arc<AtomicBool>,
}

impl StopFlag {
    /// A fresh, unset flag.
    pub fn new() -> Self {
        Self::default()
    }

    /// Asks the solve to stop.
    pub fn stop(&self) {
        self.stop.store(true, Ordering::SeqCst)
    }

    /// Asks the solve to stop because the memory cap was exceeded.
    pub fn stop_for_memory(&self) {
        self.memory.store(true, Ordering::SeqCst);
        self.stop.store(true, Ordering::SeqCst)
    }

    /// Whether a stop was asked for.
    pub fn is_set(&self) -> bool {
        self.stop.load(Ordering::SeqCst)
    }

    /// Whether a stop was asked for because of the memory cap.
    pub fn is_memory(&self) -> bool {
        self.memory.load(Ordering::SeqCst)
    }

    /// The shared flag itself (for the engine's interrupt check).
    pub fn flag(&self) -> Arc<AtomicBool> {
        self.stop.clone()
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
    /// Stop when the process's resident memory exceeds this many bytes
    /// (watched every [`MEMORY_POLL`]; see [`resident_memory`]).
    pub max_memory: Option<u64>,
}

/// How often the memory watcher reads the resident memory.
pub const MEMORY_POLL: Duration = Duration::from_millis(20);

/// The process's resident memory in bytes (`VmRSS` of `/proc/self/status`), or
/// `None` where it cannot be read (systems without `/proc`).
pub fn resident_memory() -> Option<u64> {
    let status = std::fs::read_to_string("/proc/self/status").ok()?;
    let line = status.lines().find(|l| l.starts_with("VmRSS:"))?;
    let mut words = line["VmRSS:".len()..].split_whitespace();
    let n: u64 = words.next()?.parse().ok()?;
    match words.next() {
        Some("kB") | None => Some(n * 1024),
        Some(_) => None,
    }
}

/// Parses a byte count: plain bytes (`1000000`) or a number with a binary
/// suffix `K`, `M`, `G` or `T` (powers of 1024; `KB`, `KiB`, any case), such
/// as `4G`, `512M`, `1.5G`. The count must be positive.
pub fn parse_bytes(s: &str) -> Result<u64, String> {
    let t = s.trim();
    let lower = t.to_ascii_lowercase();
    let body = lower
        .strip_suffix("ib")
        .or_else(|| lower.strip_suffix('b'))
        .unwrap_or(&lower);
    let (num, scale) = match body.chars().last() {
        Some('k') => (&body[..body.len() - 1], 1u64 << 10),
        Some('m') => (&body[..body.len() - 1], 1 << 20),
        Some('g') => (&body[..body.len() - 1], 1 << 30),
        Some('t') => (&body[..body.len() - 1], 1 << 40),
        _ if body.len() < lower.len() && !lower.ends_with("ib") => (body, 1),
        _ if body.len() < lower.len() => return Err(bad_bytes(s)),
        _ => (body, 1),
    };
    let num = num.trim();
    if num.is_empty() || num.starts_with(['+', '-']) {
        return Err(bad_bytes(s));
    }
    let bytes = if let Ok(n) = num.parse::<u64>() {
        n.checked_mul(scale)
    } else {
        let x: f64 = num.parse().map_err(|_| bad_bytes(s))?;
        if !x.is_finite() {
            return Err(bad_bytes(s));
        }
        let b = x * scale as f64;
        (b < u64::MAX as f64).then_some(b as u64)
    };
    match bytes {
        Some(0) => Err(format!("`{s}`: the memory cap must be more than 0 bytes")),
        Some(b) => Ok(b),
        None => Err(format!("`{s}`: too many bytes")),
    }
}

fn bad_bytes(s: &str) -> String {
    format!("`{s}` is not a byte count: expected bytes like `1000000` or `4G`, `512M`, `100K`")
}

/// Starts the thread that stops `stop` for memory once the resident memory
/// exceeds `cap` (checked once before the solve, then every [`MEMORY_POLL`]); it ends
/// when `alive` is dropped (or after stopping).
fn watch_memory(cap: u64, stop: StopFlag, alive: Weak<()>) {
    // The first reading is taken before the solve starts, so a cap the
    // process already exceeds stops even a solve shorter than one poll.
    if resident_memory().is_some_and(|m| m > cap) {
        stop.stop_for_memory();
        return;
    }
    let spawned = std::thread::Builder::new()
        .name("sperseus-memory".into())
        .spawn(move || {
            while alive.upgrade().is_some() {
                if resident_memory().is_some_and(|m| m > cap) {
                    stop.stop_for_memory();
                    return;
                }
                std::thread::sleep(MEMORY_POLL);
            }
        });
    // Without a thread the cap is not watched (the solve goes on).
    drop(spawned);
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
    /// Time kept back from the time limit for a last computation
    /// ([`reserve`](Self::reserve), [`grace`](Self::grace)).
    reserved: Duration,
    /// Keeps the memory watcher running while a clone of the clock lives.
    _watch: Option<Arc<()>>,
}

impl Clock {
    /// Starts the clock (and the memory watcher, with a memory cap).
    pub fn start(limits: Limits) -> Self {
        let watch = limits.max_memory.map(|cap| {
            let alive = Arc::new(());
            watch_memory(cap, limits.stop.clone(), Arc::downgrade(&alive));
            alive
        });
        Clock {
            start: Instant::now(),
            limits,
            reserved: Duration::ZERO,
            _watch: watch,
        }
    }

    /// Keeps `share` of the time limit, at most `most`, for a last
    /// computation: [`interrupted`](Self::interrupted) and
    /// [`deadline`](Self::deadline) come that much earlier, and
    /// [`grace`](Self::grace) gives the time left to the limit itself.
    pub fn reserve(&mut self, share: f64, most: Duration) {
        if let Some(t) = self.limits.time_limit {
            self.reserved = t.mul_f64(share).min(most);
        }
    }

    /// The time until the [`deadline`](Self::deadline), if any.
    pub fn time_left(&self) -> Option<Duration> {
        self.deadline()
            .map(|d| d.saturating_duration_since(Instant::now()))
    }

    /// The time limit, if any.
    pub fn time_limit(&self) -> Option<Duration> {
        self.limits.time_limit
    }

    /// The time limit less the time reserved.
    fn working_limit(&self) -> Option<Duration> {
        self.limits
            .time_limit
            .map(|t| t.saturating_sub(self.reserved))
    }

    /// Seconds since the start.
    pub fn elapsed(&self) -> f64 {
        self.start.elapsed().as_secs_f64()
    }

    /// Whether to stop now (time limit, memory cap or stop flag), and why.
    pub fn interrupted(&self) -> Option<StopReason> {
        if self.limits.stop.is_set() {
            return Some(if self.limits.stop.is_memory() {
                StopReason::MemoryLimit
            } else {
                StopReason::Interrupted
            });
        }
        match self.working_limit() {
            Some(t) if self.start.elapsed() >= t => Some(StopReason::TimeLimit),
            _ => None,
        }
    }

    /// The instant the time limit expires, if any.
    pub fn deadline(&self) -> Option<Instant> {
        self.working_limit().and_then(|t| self.start.checked_add(t))
    }

    /// Makes `model`'s diagram operations fail with `AddError::Interrupted` once
    /// the time limit passes or a stop is requested, so that even one long
    /// operation cannot overrun the limit.
    pub fn arm(&self, model: &mut crate::model::Model) {
        model
            .mgr
            .set_interrupt(self.deadline(), Some(self.limits.stop.flag()));
    }

    /// Time for a last computation: what is left to the time limit itself
    /// (the time [`reserve`](Self::reserve)d, once the rest is used); `None`
    /// without a time limit (the computation then has only its own budget).
    /// Zero once a stop was requested or memory ran out.
    pub fn grace(&self) -> Option<Duration> {
        if self.limits.stop.is_set() {
            return Some(Duration::ZERO);
        }
        self.limits
            .time_limit
            .map(|t| t.saturating_sub(self.start.elapsed()))
    }

    /// The stop flag (set by a stop request or the memory watcher), for an
    /// interrupt of the caller's own ([`add::Manager::set_interrupt`]).
    pub fn stop_flag(&self) -> Arc<AtomicBool> {
        self.limits.stop.flag()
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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn byte_counts() {
        assert_eq!(parse_bytes("1000000"), Ok(1_000_000));
        assert_eq!(parse_bytes("100K"), Ok(100 << 10));
        assert_eq!(parse_bytes("512M"), Ok(512 << 20));
        assert_eq!(parse_bytes("4G"), Ok(4 << 30));
        assert_eq!(parse_bytes("4g"), Ok(4 << 30));
        assert_eq!(parse_bytes("4GB"), Ok(4 << 30));
        assert_eq!(parse_bytes("4GiB"), Ok(4 << 30));
        assert_eq!(parse_bytes("1T"), Ok(1 << 40));
        assert_eq!(parse_bytes("1.5G"), Ok(3 << 29));
        assert_eq!(parse_bytes("2048B"), Ok(2048));
        for bad in [
            "", "G", "-1G", "+1", "0", "0K", "4X", "4 GG", "1e30T", "nan", "inf", "4iB", "K4",
        ] {
            assert!(parse_bytes(bad).is_err(), "{bad:?} accepted");
        }
    }

    #[test]
    fn resident_memory_reads_on_linux() {
        if cfg!(target_os = "linux") {
            let m = resident_memory().expect("VmRSS");
            assert!(m > 100_000 && m < 1 << 40, "{m}");
        }
    }

    #[test]
    fn memory_cap_stops_with_its_reason() {
        let limits = Limits {
            max_memory: Some(1),
            ..Limits::default()
        };
        let clock = Clock::start(limits);
        if resident_memory().is_none() {
            return;
        }
        let start = Instant::now();
        while clock.interrupted().is_none() {
            assert!(start.elapsed() < Duration::from_secs(10), "never stopped");
            std::thread::sleep(Duration::from_millis(5));
        }
        assert_eq!(clock.interrupted(), Some(StopReason::MemoryLimit));
    }
}
