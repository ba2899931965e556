//! Policy files a POMDP solve writes are always valid: every checkpoint (the
//! file written after each iteration or round) passes the reader's validation,
//! says it is a checkpoint, and its policy graph is meaningful; a solve killed
//! (SIGKILL) at random moments leaves a file that loads; a solve resumed from a
//! checkpoint does not fall below the checkpoint's value.

mod common;

use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::Duration;

use add::{Add, UnaryOp};
use rand::{Rng, SeedableRng};
use sperseus::policy::{PolicyBody, PolicyFile};
use sperseus::solve::perseus::{self, PerseusOptions, PerseusSolution};
use sperseus::solve::{Limits, StopReason};
use sperseus::Model;

const BIN: &str = env!("CARGO_BIN_EXE_sperseus");

fn load(path: &Path) -> Model {
    Model::load(path).unwrap_or_else(|d| panic!("{}", d.render()))
}

fn temp_dir(test: &str) -> PathBuf {
    common::temp_dir("ckpt", test)
}

/// Solves `model`, checking every checkpoint the solver hands out: it builds a
/// policy file that validates, reads back from its RON text, and says it is a
/// checkpoint. Returns the final solution and the number of checkpoints.
fn solve_checking(model: &mut Model, opts: &PerseusOptions) -> (PerseusSolution, usize) {
    let mut seen = 0;
    let mut failure = None;
    let sol = perseus::solve(
        model,
        opts,
        &Limits::default(),
        &mut |_| {},
        &mut |model, sol| {
            seen += 1;
            if failure.is_some() {
                return;
            }
            let check = || -> Result<(), String> {
                if sol.stop_reason != StopReason::Checkpoint {
                    return Err(format!("stop reason {:?}", sol.stop_reason));
                }
                let f = sol.to_policy(model, vec![]).map_err(|e| e.to_string())?;
                f.validate()?;
                let back =
                    PolicyFile::from_ron("checkpoint", &f.to_ron()).map_err(|e| e.to_string())?;
                if back.solver.stop_reason != "in progress (checkpoint)" || back.solver.converged {
                    return Err(format!("recorded as {:?}", back.solver.stop_reason));
                }
                Ok(())
            };
            if let Err(e) = check() {
                failure = Some(format!("checkpoint {seen}: {e}"));
            }
        },
    )
    .unwrap();
    if let Some(f) = failure {
        panic!("{}: {f}", model.file);
    }
    let f = sol.to_policy(model, vec![]).unwrap();
    f.validate()
        .unwrap_or_else(|e| panic!("{}: final file: {e}", model.file));
    assert_ne!(sol.stop_reason, StopReason::Checkpoint);
    (sol, seen)
}

#[test]
fn every_checkpoint_of_the_project_models_validates() {
    for name in ["tiger.sp", "patrol-ir.sp"] {
        let mut model = load(&common::project_model(name));
        let (_, n) = solve_checking(&mut model, &PerseusOptions::default());
        assert!(n > 10, "{name}: only {n} checkpoints");
    }
}

/// The models where checkpoints were invalid (3legs7, seed 1: at iteration 68
/// a strategy leaf indexed a vector of the previous iteration's larger set).
#[test]
fn every_checkpoint_of_corpus_models_validates() {
    let Some(corpus) = common::corpus() else {
        return;
    };
    for rel in [
        "symbolic-perseus/network/3legs7.txt",
        "symbolic-perseus/network/cycle4.txt",
        "symbolic-perseus/handwashing/cppo3.txt",
    ] {
        let path = corpus.join(rel);
        if !path.exists() {
            println!("skipped: {rel} not found");
            continue;
        }
        let mut model = load(&path);
        let opts = PerseusOptions {
            iterations: 80,
            ..Default::default()
        };
        let (_, n) = solve_checking(&mut model, &opts);
        assert!(n >= 20, "{rel}: only {n} checkpoints");
    }
}

/// `sum_k [sigma(o) = k] alpha_k` as a function of next-state and observation
/// variables (`next` holds the next step's vectors, over current variables).
fn strategy_future(model: &mut Model, sigma: Add, next: &[Add]) -> Add {
    let prime = model.prime_map();
    let mut acc = model.mgr.zero();
    for k in model.mgr.leaf_values(sigma).unwrap() {
        let ind = model.mgr.unary(UnaryOp::Equal(k), sigma).unwrap();
        let a = model.mgr.rename(next[k as usize], &prime).unwrap();
        let t = model.mgr.times(ind, a).unwrap();
        acc = model.mgr.plus(acc, t).unwrap();
    }
    acc
}

/// Checks the policy graph of a finite-horizon solution: every vector with a
/// strategy is (up to the leaf merging, which only rounds down) the backup of
/// its strategy: `R_a + IR + gamma * sum_{s',o} T_a O_a alpha_{sigma(o)}`
/// against the next stored step. Returns how many vectors were checked.
fn check_policy_graph(model: &mut Model, sol: &PerseusSolution) -> usize {
    let gamma = sol.discount;
    let obs = model.observation_vars();
    let next_vars = model.next_vars();
    let mut checked = 0;
    for t in 0..sol.steps.len() {
        let next: Vec<Add> = match sol.steps.get(t + 1) {
            Some(s) => s.iter().map(|v| v.alpha).collect(),
            None => vec![model.mgr.zero()],
        };
        for (k, v) in sol.steps[t].iter().enumerate() {
            let Some(sigma) = v.strategy else {
                continue;
            };
            let a = v.action;
            let mut h = strategy_future(model, sigma, &next);
            for &o in &model.actions[a].obs.clone() {
                h = model.mgr.times(h, o).unwrap();
            }
            let h = model.mgr.sum_out(h, &obs).unwrap();
            let cpts = model.actions[a].cpts.clone();
            let future =
                sperseus::model::sum_over_next(&mut model.mgr, &[h], &cpts, &next_vars).unwrap();
            let future = model.mgr.scale(future, gamma).unwrap();
            let mut expected = model.mgr.plus(model.actions[a].reward, future).unwrap();
            for (f, &c) in v.ir.iter().enumerate() {
                let r = model.ir_factors[f].rewards[c];
                expected = model.mgr.plus(expected, r).unwrap();
            }
            let d = model.mgr.minus(v.alpha, expected).unwrap();
            let (lo, hi) = (
                model.mgr.leaf_min(d).unwrap(),
                model.mgr.leaf_max(d).unwrap(),
            );
            assert!(
                hi <= 1e-9 && lo >= -1e-3,
                "{}: step {t} vector {k}: alpha - backup(strategy) in [{lo}, {hi}]",
                model.file
            );
            checked += 1;
        }
    }
    checked
}

/// A finite-horizon solve stopped before the horizon reuses its longest set for
/// the remaining steps; those copies must not keep strategies that index the
/// set with one step less to go (the crossing_traffic_3 policy written at the
/// time limit failed its own validation so).
#[test]
fn finite_horizon_steps_reused_past_the_solved_ones_have_a_valid_policy_graph() {
    // Without the selection the floor's layout is written (solved steps with
    // their strategies after copies without); with it, whatever it chose.
    let cases = [
        ("tiger.sp", 12, 4, false),
        ("tiger.sp", 12, 4, true),
        ("patrol-ir.sp", 10, 3, false),
    ];
    for (name, horizon, iterations, select_fill) in cases {
        let mut model = load(&common::project_model(name));
        let opts = PerseusOptions {
            horizon: Some(Some(horizon)),
            iterations,
            select_fill,
            ..Default::default()
        };
        let (sol, n) = solve_checking(&mut model, &opts);
        assert!(n >= 1);
        assert_eq!(sol.steps.len(), horizon as usize);
        assert_eq!(sol.steps_solved, Some(iterations as u32));
        let checked = check_policy_graph(&mut model, &sol);
        assert!(checked > 0 || select_fill, "{name}: no strategy checked");
        let f = sol.to_policy(&model, vec![]).unwrap();
        let back = PolicyFile::from_ron("x", &f.to_ron()).unwrap();
        let PolicyBody::Pomdp { steps } = back.body else {
            panic!("not a POMDP policy")
        };
        assert_eq!(steps.len(), horizon as usize);
    }
}

/// The same identity on a finite-horizon solve that reaches the horizon.
#[test]
fn a_complete_finite_horizon_policy_graph_is_the_backup_of_its_strategies() {
    let mut model = load(&common::project_model("tiger.sp"));
    let opts = PerseusOptions {
        horizon: Some(Some(6)),
        ..Default::default()
    };
    let (sol, _) = solve_checking(&mut model, &opts);
    assert_eq!(sol.stop_reason, StopReason::HorizonReached);
    // The last step (one to go) has no observations to follow; the others do.
    assert!(check_policy_graph(&mut model, &sol) >= 5);
}

/// Kills `sperseus solve` with SIGKILL at seeded random moments; whatever policy
/// file is there must load (and `policy show` must read it).
#[test]
fn a_solve_killed_at_random_moments_leaves_a_valid_policy() {
    let model = match common::corpus() {
        Some(c) if c.join("symbolic-perseus/network/3legs7.txt").exists() => {
            c.join("symbolic-perseus/network/3legs7.txt")
        }
        _ => {
            println!("skipped: 3legs7 not found; killing a tiger solve instead");
            common::project_model("tiger.sp")
        }
    };
    let dir = temp_dir("kill");
    let mut rng = rand::rngs::StdRng::seed_from_u64(7);
    let mut loaded = 0;
    for round in 0..6 {
        let out = dir.join(format!("p{round}.policy"));
        let mut child = Command::new(BIN)
            .args(["solve", "-q"])
            .arg(&model)
            .arg("-o")
            .arg(&out)
            .spawn()
            .unwrap();
        // Kill at a random moment once the solve has written its first file
        // (a slow machine takes a while to get there), so every kill lands
        // during the iterations and checkpoint writes.
        let started = std::time::Instant::now();
        while !out.exists() && started.elapsed() < Duration::from_secs(60) {
            std::thread::sleep(Duration::from_millis(5));
        }
        let wait = Duration::from_millis(rng.gen_range(0..900));
        std::thread::sleep(wait);
        let _ = child.kill();
        let _ = child.wait();
        if !out.exists() {
            continue;
        }
        let p = PolicyFile::read(&out).unwrap_or_else(|e| panic!("killed after {wait:?}: {e}"));
        p.validate().unwrap();
        let show = Command::new(BIN)
            .args(["policy", "show"])
            .arg(&out)
            .output()
            .unwrap();
        assert!(
            show.status.success(),
            "policy show after a kill at {wait:?}: {}",
            String::from_utf8_lossy(&show.stderr)
        );
        loaded += 1;
    }
    assert_eq!(loaded, 6, "a kill left no file");
    let _ = std::fs::remove_dir_all(&dir);
}

/// Resuming from checkpoints taken at several iterations ends at a value at
/// least the checkpoint's.
#[test]
fn a_solve_resumed_from_a_checkpoint_does_not_fall_below_it() {
    let mut cases = vec![common::project_model("tiger.sp")];
    if let Some(c) = common::corpus() {
        let p = c.join("symbolic-perseus/network/cycle4.txt");
        if p.exists() {
            cases.push(p);
        }
    }
    for path in cases {
        let mut model = load(&path);
        let mut saved: Vec<(u64, PolicyFile, f64)> = Vec::new();
        let opts = PerseusOptions {
            iterations: 40,
            ..Default::default()
        };
        perseus::solve(
            &mut model,
            &opts,
            &Limits::default(),
            &mut |_| {},
            &mut |model, sol| {
                if [3, 10, 25].contains(&sol.iterations) {
                    let f = sol.to_policy(model, vec![]).unwrap();
                    saved.push((sol.iterations, f, sol.initial_value));
                }
            },
        )
        .unwrap();
        assert_eq!(saved.len(), 3, "{}", path.display());
        for (it, file, v) in saved {
            let mut m = load(&path);
            let resumed = PerseusOptions {
                iterations: 15,
                resume: Some(file),
                ..Default::default()
            };
            let (sol, _) = solve_checking(&mut m, &resumed);
            assert!(
                sol.initial_value >= v - 1e-9 * v.abs().max(1.0),
                "{}: resumed from iteration {it} (V(b0) {v}) ended at {}",
                path.display(),
                sol.initial_value
            );
        }
    }
}
