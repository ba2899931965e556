//! Time spent in the solver's phases, per thread (printed with `SPERSEUS_PROFILE=1`).

use std::time::Instant;

/// Time spent in the solver's phases (printed with `SPERSEUS_PROFILE=1`).
#[derive(Default, Debug)]
pub(super) struct Timers {
    pub(super) projections: f64,
    pub(super) projected: u64,
    pub(super) backups: u64,
    pub(super) strategy: f64,
    pub(super) new_vectors: f64,
    pub(super) sampling: f64,
    pub(super) pure: f64,
    pub(super) qmdp: f64,
    pub(super) gc: f64,
    pub(super) writing: f64,
    pub(super) combinations: f64,
    pub(super) pruned: u64,
    pub(super) rejected: u64,
    /// Predictive backups whose vector an earlier one had built.
    pub(super) reused: u64,
    pub(super) point_values: f64,
    pub(super) evaluation: f64,
    pub(super) upper: f64,
    pub(super) joint: f64,
    pub(super) explore: f64,
    pub(super) finish: f64,
    pub(super) fib: f64,
    pub(super) add_points: f64,
}

thread_local! {
    pub(super) static TIMERS: std::cell::RefCell<Timers> = std::cell::RefCell::new(Timers::default());
}

pub(super) fn timed<T>(which: fn(&mut Timers) -> &mut f64, f: impl FnOnce() -> T) -> T {
    let t = Instant::now();
    let r = f();
    let e = t.elapsed().as_secs_f64();
    TIMERS.with(|x| *which(&mut x.borrow_mut()) += e);
    r
}
