//! Upper bounds are sound: at the initial belief, the lower bound (the
//! vectors' value) is at most the optimum and the upper bound at least it, on
//! models with exact values, and on the corpus models SARSOP bracketed
//! (`../shared/spec/solver.md`); the report, the policy file and `--target-gap`
//! carry them.

mod common;

use std::path::Path;
use std::process::Command;

use sperseus::solve::perseus::{self, PerseusOptions, PerseusSolution, TargetGap, UpperKind};
use sperseus::solve::{Limits, StopReason};
use sperseus::Model;

const BIN: &str = env!("CARGO_BIN_EXE_sperseus");

fn load(path: &Path) -> Model {
    Model::load(path).unwrap_or_else(|d| panic!("{}", d.render()))
}

fn solve(m: &mut Model, opts: &PerseusOptions) -> PerseusSolution {
    perseus::solve(m, opts, &Limits::default(), &mut |_| {}, &mut |_, _| {}).unwrap()
}

/// `lower <= exact <= upper`, up to `margin` (the precision the exact value
/// is known to).
fn assert_brackets(name: &str, sol: &PerseusSolution, exact: f64, margin: f64) {
    let (u, kind) = sol.upper_bound.expect("an upper bound");
    let l = sol.initial_value;
    println!(
        "{name}: lower {l:.6} <= exact {exact} <= upper {u:.6} ({})",
        kind.name()
    );
    assert!(
        l <= exact + margin,
        "{name}: lower bound {l} above the optimum {exact}"
    );
    assert!(
        u >= exact - margin,
        "{name}: upper bound {u} below the optimum {exact}"
    );
}

#[test]
fn tiger_is_bracketed_tightly() {
    let mut m = load(&common::project_model("tiger.sp"));
    let sol = solve(&mut m, &PerseusOptions::default());
    assert_brackets("tiger", &sol, 19.371368, 1e-6);
    // The sawtooth bound closes on the optimum here (SARSOP's 60 s upper bound
    // is 19.3721).
    let (u, kind) = sol.upper_bound.unwrap();
    assert_eq!(kind, UpperKind::Sawtooth);
    assert!(u < 19.3721, "{u}");
}

#[test]
fn flat_models_with_exact_values_are_bracketed() {
    let Some(dir) = common::flat_models() else {
        return;
    };
    for (rel, exact) in [
        ("cassandra/tiger.95.POMDP", 19.3714),
        ("cassandra/cheese.95.POMDP", 3.4862),
        ("cassandra/parr95.95.POMDP", 7.2010),
        ("cassandra/shuttle.95.POMDP", 32.8897),
        ("cassandra/1d.POMDP", 1.2603),
    ] {
        let mut m = load(&dir.join(rel));
        let sol = solve(&mut m, &PerseusOptions::default());
        // The published values have four decimals.
        assert_brackets(rel, &sol, exact, 5e-5 + 1e-6 * exact.abs());
    }
}

/// SARSOP's 60 s bounds at b0 (solver.md): our upper bound is at least its
/// lower bound, our lower bound at most its upper bound.
#[test]
fn corpus_bounds_are_consistent_with_sarsops() {
    let Some(corpus) = common::corpus() else {
        return;
    };
    let sp = corpus.join("symbolic-perseus");
    for (rel, sarsop_lower, sarsop_upper) in [
        ("coffee/coffee3po.txt", 10.809, 12.97),
        ("handwashing/cppo3.txt", 14.642, 24.38),
        ("network/cycle4.txt", 43.618, 52.72),
        ("network/3legs4.txt", 54.913, 60.84),
        ("network/cycle7.txt", 61.228, 78.02),
        ("network/3legs7.txt", 73.865, 89.65),
        ("robot/robot.txt", 94.438, 94.439),
    ] {
        let mut m = load(&sp.join(rel));
        let opts = PerseusOptions {
            iterations: 40,
            ..Default::default()
        };
        let sol = solve(&mut m, &opts);
        let (u, kind) = sol.upper_bound.expect("an upper bound");
        let l = sol.initial_value;
        println!(
            "{rel}: ours [{l:.4}, {u:.4}] ({}), SARSOP [{sarsop_lower}, {sarsop_upper}]",
            kind.name()
        );
        assert!(
            u >= sarsop_lower,
            "{rel}: upper {u} below SARSOP's lower {sarsop_lower}"
        );
        assert!(
            l <= sarsop_upper,
            "{rel}: lower {l} above SARSOP's upper {sarsop_upper}"
        );
    }
    // robot's exact optimum (solver.md).
    let mut m = load(&sp.join("robot/robot.txt"));
    let sol = solve(&mut m, &PerseusOptions::default());
    assert_brackets("robot", &sol, 94.438944, 1e-6);
}

/// A finite horizon: the fast informed bound per step to go, below QMDP's.
#[test]
fn finite_horizon_upper_bound_is_above_the_exact_value() {
    let mut m = load(&common::project_model("tiger.sp"));
    for h in 1..=8 {
        let opts = PerseusOptions {
            horizon: Some(Some(h)),
            discount: Some(1.0),
            ..Default::default()
        };
        let sol = solve(&mut m, &opts);
        assert_eq!(sol.stop_reason, StopReason::HorizonReached);
        let exact = common::tiger_exact([0.5, 0.5], h);
        assert_brackets(&format!("tiger, {h} steps"), &sol, exact, 1e-9);
        let (u, kind) = sol.upper_bound.unwrap();
        assert_eq!(kind, UpperKind::Fib, "{h} steps");
        if h == 3 {
            // By hand: U_1 is the reward; U_2(listen, .) = -1 + 0.85 * 10 +
            // 0.15 * 10 = 9 (each observation picks the door it favours),
            // U_2(open the tiger's door) = -100 - 1, the other 10 - 1 (after
            // a door the observations say nothing, and listening is best at
            // -0.5 each); U_3(listen) = -1 + 0.85 * 9 + 0.15 * 9 = 8, and
            // opening a door at b0 is worth 0.5 (-91 + 19). QMDP's bound is
            // 19 (listen, then open the right door twice), the exact value
            // 2.72.
            assert!((u - 8.0).abs() < 1e-9, "{u}");
        }
    }
}

/// Information rewards: the fully informed agent collects them all.
#[test]
fn ir_models_get_bounds_above_their_value() {
    let mut m = load(&common::project_model("patrol-ir.sp"));
    let sol = solve(&mut m, &PerseusOptions::default());
    let (u, _) = sol.upper_bound.unwrap();
    assert!(u >= sol.initial_value);
    // Simulated returns of the policy stay below the upper bound too.
    let f = sol.to_policy(&m, vec![]).unwrap();
    let mut ctrl = sperseus::run::Controller::new(m, &f).unwrap();
    let r = sperseus::run::simulate::simulate(
        &mut ctrl,
        &sperseus::run::simulate::SimOptions {
            episodes: 2000,
            steps: 120,
            seed: 3,
        },
        None,
    )
    .unwrap();
    let (lo, hi) = r.ci95();
    println!(
        "patrol-ir: [{:.4}, {u:.4}], simulated [{lo:.4}, {hi:.4}]",
        sol.initial_value
    );
    assert!(
        lo <= u,
        "simulated return {lo}..{hi} above the upper bound {u}"
    );
}

#[test]
fn target_gap_stops_the_solve_and_the_report_and_file_carry_the_bounds() {
    let mut m = load(&common::project_model("tiger.sp"));
    let opts = PerseusOptions {
        target_gap: Some(TargetGap::Relative(0.05)),
        ..Default::default()
    };
    let sol = solve(&mut m, &opts);
    assert_eq!(sol.stop_reason, StopReason::TargetGap);
    assert!(sol.converged());
    let (g, rel) = sol.gap().unwrap();
    assert!(rel <= 0.05 && g >= 0.0);
    assert!(sol.iterations < 150);
    let f = sol.to_policy(&m, vec![]).unwrap();
    assert_eq!(f.solver.initial_value, Some(sol.initial_value));
    assert_eq!(f.solver.upper_bound, sol.upper_bound.map(|u| u.0));
    let shown = sperseus::policy::show(&f);
    assert!(shown.contains("upper bound"), "{shown}");

    // Through the command line: `--target-gap 1%` and the report's fields.
    let dir = std::env::temp_dir().join(format!("sperseus-bounds-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let (p, r) = (dir.join("t.policy"), dir.join("t.json"));
    let st = Command::new(BIN)
        .args(["solve", "-q"])
        .arg(common::project_model("tiger.sp"))
        .arg("-o")
        .arg(&p)
        .arg("--report")
        .arg(&r)
        .args(["--target-gap", "1%"])
        .status()
        .unwrap();
    assert!(st.success());
    let j: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&r).unwrap()).unwrap();
    assert_eq!(j["stop_reason"], "target gap reached");
    assert!(j["relative_gap"].as_f64().unwrap() <= 0.01);
    assert!(j["upper_bound"].as_f64().unwrap() >= j["initial_value"].as_f64().unwrap());
    assert!(j["initial_value_meaning"]
        .as_str()
        .unwrap()
        .contains("lower bound"));
    let bad = Command::new(BIN)
        .args(["solve", "-q"])
        .arg(common::project_model("tiger.sp"))
        .arg("-o")
        .arg(&p)
        .args(["--target-gap", "much"])
        .output()
        .unwrap();
    assert!(!bad.status.success());
    assert!(String::from_utf8_lossy(&bad.stderr).contains("is not a gap"));
    let _ = std::fs::remove_dir_all(&dir);
}

/// IPPC game_of_life_1 (512 states, 512 joint observations, each a
/// deterministic function of a cell's neighbours) gets the finite-horizon
/// fast informed bound, far below QMDP's 198.38 (the fully observable 40-step
/// value, `../shared/models/MANIFEST.md`), and still above the plans' V(b0).
#[test]
fn game_of_life_gets_the_finite_fast_informed_bound() {
    let Some(corpus) = common::corpus() else {
        return;
    };
    let mut m = load(&corpus.join("ippc2011/pomdp/game_of_life_inst_pomdp__1.sperseus"));
    let opts = PerseusOptions {
        iterations: 2,
        rounds: 1,
        beliefs: 20,
        select_fill: false,
        ..Default::default()
    };
    let sol = solve(&mut m, &opts);
    let (u, kind) = sol.upper_bound.expect("an upper bound");
    println!(
        "game_of_life_1: V(b0) {:.4}, upper {u:.4} ({})",
        sol.initial_value,
        kind.name()
    );
    assert_eq!(kind, UpperKind::Fib);
    assert!(u < 180.0, "{u}");
    assert!(
        u >= sol.initial_value,
        "{u} below V(b0) {}",
        sol.initial_value
    );
}
