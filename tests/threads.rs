//! Finite-horizon point backups on worker threads (`--threads`) give the same
//! policy, byte for byte, whatever the thread count: with action constraints
//! (their restricted passes), information rewards, dense-table and
//! predictive strategy searches. Each case checks that the workers really
//! took a share of some step.

mod common;

use std::path::{Path, PathBuf};

use sperseus::solve::perseus::{self, PerseusOptions};
use sperseus::Model;

/// The policy a solve of `path` writes (its text form) with `threads`, and
/// how many of its steps were shared with worker threads.
fn policy(path: &Path, opts: &PerseusOptions, threads: usize) -> (String, u64) {
    let mut m = Model::load(path).unwrap_or_else(|d| panic!("{}", d.render()));
    // Every step but the solve's first is shared (by default only those
    // after a step of at least 20 ms).
    let opts = PerseusOptions {
        threads,
        shared_step: std::time::Duration::ZERO,
        ..opts.clone()
    };
    let before = perseus::shared_steps();
    let sol =
        common::solve_quietly(&mut m, &opts).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    let shared = perseus::shared_steps() - before;
    let text = sol.to_policy(&m, vec![]).unwrap().to_ron();
    (text, shared)
}

/// One thread, two and three give the same policy; the others share steps.
fn same_on_threads(path: &Path, opts: &PerseusOptions) {
    let (one, none) = policy(path, opts, 1);
    assert_eq!(none, 0, "{}: one thread has no workers", path.display());
    for threads in [2, 3] {
        let (many, shared) = policy(path, opts, threads);
        assert!(
            shared > 0,
            "{}: {threads} threads shared no step (the test would prove nothing)",
            path.display()
        );
        assert!(
            one == many,
            "{}: the policy differs on {threads} threads",
            path.display()
        );
        println!(
            "{}: {threads} threads, {shared} steps shared, same policy",
            path.display()
        );
    }
}

fn small(horizon: u32) -> PerseusOptions {
    PerseusOptions {
        horizon: Some(Some(horizon)),
        rounds: 2,
        beliefs: 60,
        ..Default::default()
    }
}

#[test]
fn constrained_teresa_is_the_same_on_threads() {
    // 33 states, 56 joint observations: dense-table strategies, and one
    // restricted pass per constrained set of successors.
    same_on_threads(&common::project_model("teresa.sp"), &small(6));
}

#[test]
fn information_rewards_are_the_same_on_threads() {
    same_on_threads(&common::project_model("robot-therapist.sp"), &small(8));
}

fn ippc(name: &str) -> Option<PathBuf> {
    let p = PathBuf::from(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../shared/models/ippc2011/pomdp"
    ))
    .join(name);
    if p.exists() {
        Some(p)
    } else {
        println!("{name} skipped: ../shared/models is absent");
        None
    }
}

#[test]
fn predictive_ippc_solves_are_the_same_on_threads() {
    // Predictive strategy trees (game of life: 512 joint observations).
    for name in [
        "game_of_life_inst_pomdp__1.sperseus",
        "skill_teaching_inst_pomdp__1.sperseus",
    ] {
        let Some(p) = ippc(name) else { continue };
        let opts = PerseusOptions {
            iterations: 4,
            rounds: 1,
            beliefs: 40,
            select_fill: false,
            ..Default::default()
        };
        same_on_threads(&p, &opts);
    }
}

/// The fill selection's episodes (a complete solve's QMDP challenge) are
/// shared out among the threads, episode `e` to thread `e mod t`: the
/// estimate, the choice and the policy are the same whatever the count.
#[test]
fn the_selections_episodes_are_the_same_on_threads() {
    let path = common::project_model("tiger.sp");
    let opts = PerseusOptions {
        horizon: Some(Some(8)),
        iterations: 2,
        ..Default::default()
    };
    let run = |threads: usize| {
        let mut m = Model::load(&path).unwrap_or_else(|d| panic!("{}", d.render()));
        let before = perseus::shared_runs();
        let opts = PerseusOptions {
            threads,
            ..opts.clone()
        };
        let sol = common::solve_quietly(&mut m, &opts).unwrap();
        let sel = sol
            .selection
            .as_ref()
            .expect("a complete solve compares fills");
        let estimate = &sel.estimate;
        let text = sol.to_policy(&m, vec![]).unwrap().to_ron();
        let shared = perseus::shared_runs() - before;
        (text, (estimate.mean, estimate.episodes), shared)
    };
    let (one, est, none) = run(1);
    assert_eq!(none, 0, "one thread shares no run");
    assert!(
        est.1 >= 100,
        "{est:?}: the estimate should rest on many episodes"
    );
    for threads in [2, 3] {
        let (many, e, shared) = run(threads);
        assert!(
            shared > 0,
            "{threads} threads shared no run (the test would prove nothing)"
        );
        assert_eq!(e, est, "the estimate differs on {threads} threads");
        assert!(one == many, "the policy differs on {threads} threads");
    }
}
