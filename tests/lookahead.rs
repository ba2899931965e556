//! Online lookahead (`--lookahead D`, `--step-time S`, `--lookahead-samples N`):
//! a depth-D expectimax search from the current belief with the policy's
//! vectors as leaf values.

mod common;

use std::path::{Path, PathBuf};

use common::{hand_policy, project_model, reward_policy, sperseus, temp_dir, text, tiny_finite};
use sperseus::policy::PolicyFile;
use sperseus::run::lookahead::LookaheadOptions;
use sperseus::run::Controller;
use sperseus::Model;

fn solve(model: &Path, out: &Path, extra: &[&str]) {
    let mut args: Vec<&dyn AsRef<std::ffi::OsStr>> =
        vec![&"solve", &model, &"-o", &out, &"--quiet"];
    for a in extra {
        args.push(a);
    }
    let o = sperseus(&args);
    assert!(o.status.success(), "solve failed: {}", text(&o.stderr));
}

/// `simulate MODEL POLICY ARGS... --json` (must succeed).
fn simulate_json(model: &Path, policy: &Path, extra: &[&str]) -> serde_json::Value {
    let mut args: Vec<&dyn AsRef<std::ffi::OsStr>> = vec![&"simulate", &model, &policy, &"--json"];
    for a in extra {
        args.push(a);
    }
    let o = sperseus(&args);
    assert!(o.status.success(), "simulate failed: {}", text(&o.stderr));
    serde_json::from_slice(&o.stdout).unwrap()
}

fn write_myopic(dir: &Path) -> PathBuf {
    let model = Model::load(&project_model("tiger.sp")).unwrap();
    let p = dir.join("myopic.policy");
    reward_policy(&model).write(&p).unwrap();
    p
}

/// The blind Tiger policy: listen forever, with its exact value
/// `-1 / (1 - 0.95) = -20` as its one vector. A weak policy (discounted
/// return -17.4 over 40 steps) whose vector is a true lower bound.
fn write_blind(dir: &Path) -> PathBuf {
    let mut model = Model::load(&project_model("tiger.sp")).unwrap();
    let listen = model.action_index("listen").unwrap();
    let v = model.mgr.constant(-1.0 / (1.0 - model.discount)).unwrap();
    let p = dir.join("blind.policy");
    hand_policy(&model, &[(v, listen)]).write(&p).unwrap();
    p
}

fn f(j: &serde_json::Value, k: &str) -> f64 {
    j[k].as_f64()
        .unwrap_or_else(|| panic!("no number `{k}` in {j}"))
}

/// Tiger with six independent ears (64 joint observations): more than the
/// search enumerates, so it samples observations.
fn six_ears() -> String {
    let mut s = String::from("(variables (tiger left right))\n(observations");
    for i in 1..=6 {
        s.push_str(&format!(" (e{i} hl hr)"));
    }
    s.push_str(")\ninit (tiger (left (0.5)) (right (0.5)))\n");
    for i in 1..=6 {
        s.push_str(&format!(
            "dd ear{i} (tiger' (left (e{i}' (hl (0.7)) (hr (0.3)))) (right (e{i}' (hl (0.3)) (hr (0.7))))) enddd\n\
             dd flat{i} (e{i}' (hl (0.5)) (hr (0.5))) enddd\n"
        ));
    }
    s.push_str("dd reset (tiger' (left (0.5)) (right (0.5))) enddd\n");
    let observe = |kind: &str| {
        (1..=6)
            .map(|i| format!("e{i} ({kind}{i})"))
            .collect::<Vec<_>>()
            .join(" ")
    };
    s.push_str(&format!(
        "action listen\n tiger (SAMEtiger)\n observe {} endobserve\n cost (1)\nendaction\n",
        observe("ear")
    ));
    for (name, left, right) in [("openLeft", 100, -10), ("openRight", -10, 100)] {
        s.push_str(&format!(
            "action {name}\n tiger (reset)\n observe {} endobserve\n cost (tiger (left ({left})) (right ({right})))\nendaction\n",
            observe("flat")
        ));
    }
    s.push_str("reward (0)\ndiscount 0.95\ntolerance 0.001\n");
    s
}

#[test]
fn depth_1_q_values_by_hand_on_the_myopic_tiger_policy() {
    let mut model = Model::load(&project_model("tiger.sp")).unwrap();
    let policy = reward_policy(&model);
    let listen = model.action_index("listen").unwrap();
    let open_left = model.action_index("openLeft").unwrap();
    let open_right = model.action_index("openRight").unwrap();
    let _ = &mut model;
    let mut c = Controller::new(model, &policy).unwrap();
    c.set_lookahead(Some(LookaheadOptions::new(1))).unwrap();
    c.reset().unwrap();
    let d = c.action().unwrap();
    let r = c.lookahead_report().expect("a search").clone();
    assert_eq!(r.depth, 1);
    assert_eq!(d.action, listen);
    // After one listen b' = (0.85, 0.15) or its mirror; the best myopic
    // vector there is listen's (-1 against -6.5 and -83.5), so
    // Q(listen) = -1 + 0.95 * -1. Opening: -45 now, then the uniform belief
    // where listening (-1) is best.
    let q = |a: usize| r.q.iter().find(|x| x.0 == a).unwrap().1;
    assert!((q(listen) - (-1.95)).abs() < 1e-9, "{:?}", r.q);
    assert!((q(open_left) - (-45.95)).abs() < 1e-9, "{:?}", r.q);
    assert!((q(open_right) - (-45.95)).abs() < 1e-9, "{:?}", r.q);
    assert!((d.value - (-1.95)).abs() < 1e-9);
    // Depth 3 sees that two agreeing listens (b = 0.97) make opening pay.
    c.set_lookahead(Some(LookaheadOptions::new(3))).unwrap();
    c.action().unwrap();
    c.observe(&[0]).unwrap(); // hearLeft
    c.action().unwrap();
    c.observe(&[0]).unwrap(); // hearLeft again: b(left) = 0.97
    let d = c.action().unwrap();
    assert_eq!(d.action, open_right, "{:?}", c.lookahead_report());
    assert_eq!(c.lookahead_report().unwrap().depth, 3);
}

#[test]
fn depth_2_improves_a_weak_policy_on_tiger() {
    let dir = temp_dir("lookahead", "weak");
    let model = project_model("tiger.sp");
    let weak = write_blind(&dir);
    let sim = ["--episodes", "300", "--steps", "40", "--seed", "3"];
    let base = simulate_json(&model, &weak, &sim);
    let mut la_args = sim.to_vec();
    la_args.extend(["--lookahead", "2"]);
    let la = simulate_json(&model, &weak, &la_args);
    println!(
        "tiger blind: {} without lookahead, {} with --lookahead 2 ({})",
        f(&base, "mean_discounted"),
        f(&la, "mean_discounted"),
        la["lookahead"]
    );
    assert!(f(&base, "mean_discounted") < -17.0, "{base}");
    assert!(
        f(&la, "ci95_low") > f(&base, "ci95_high") + 10.0,
        "lookahead {la} not better than {base}"
    );
    assert_eq!(la["lookahead"]["mean_depth"].as_f64(), Some(2.0));
    assert_eq!(la["lookahead"]["fallbacks"].as_u64(), Some(0));
    // A one-iteration solve is improved too (or, if already good, not made worse).
    let one = dir.join("one.policy");
    solve(&model, &one, &["--iterations", "1"]);
    let b1 = simulate_json(&model, &one, &sim);
    let l1 = simulate_json(&model, &one, &la_args);
    println!(
        "tiger --iterations 1: {} without, {} with --lookahead 2",
        f(&b1, "mean_discounted"),
        f(&l1, "mean_discounted")
    );
    assert!(f(&l1, "ci95_high") > f(&b1, "ci95_low"), "{l1} vs {b1}");
}

#[test]
fn depth_1_on_the_converged_tiger_policy_keeps_its_actions() {
    let dir = temp_dir("lookahead", "converged");
    let model = project_model("tiger.sp");
    let pol = dir.join("tiger.policy");
    solve(&model, &pol, &[]);
    let sim = ["--episodes", "200", "--steps", "30", "--seed", "5"];
    let base = simulate_json(&model, &pol, &sim);
    let mut args = sim.to_vec();
    args.extend(["--lookahead", "1"]);
    let la = simulate_json(&model, &pol, &args);
    assert_eq!(la["lookahead"]["changed"].as_u64(), Some(0), "{la}");
    assert_eq!(la["action_counts"], base["action_counts"]);
    assert_eq!(la["mean_discounted"], base["mean_discounted"]);
    // The one-step backup of converged vectors is their own value.
    let m = Model::load(&model).unwrap();
    let p = PolicyFile::read(&pol).unwrap();
    let mut c = Controller::new(m, &p).unwrap();
    c.reset().unwrap();
    let v0 = c.action().unwrap().value;
    c.set_lookahead(Some(LookaheadOptions::new(1))).unwrap();
    let v1 = c.action().unwrap().value;
    assert!((v1 - v0).abs() < 1e-2 * v0.abs(), "{v1} vs {v0}");
    assert!(
        v1 >= v0 - 1e-9,
        "a backup of a lower bound is no lower: {v1} vs {v0}"
    );
}

#[test]
fn same_seed_same_output_with_sampled_observations() {
    let dir = temp_dir("lookahead", "seed");
    let model = dir.join("ears.sp");
    std::fs::write(&model, six_ears()).unwrap();
    let pol = dir.join("ears.policy");
    solve(&model, &pol, &["--iterations", "3"]);
    let run = |seed: &str, samples: &str| {
        simulate_json(
            &model,
            &pol,
            &[
                "--episodes",
                "20",
                "--steps",
                "10",
                "--seed",
                seed,
                "--lookahead",
                "2",
                "--lookahead-samples",
                samples,
            ],
        )
    };
    let strip = |mut j: serde_json::Value| {
        let la = j["lookahead"].as_object_mut().unwrap();
        la.remove("mean_seconds");
        la.remove("max_seconds");
        j
    };
    let a = strip(run("7", "4"));
    let b = strip(run("7", "4"));
    assert_eq!(a, b);
    assert_eq!(a["lookahead"]["mean_depth"].as_f64(), Some(2.0));
    // `run` with the same seed and observations gives the same decisions.
    let lines = "{\"cmd\":\"reset\"}\n{\"cmd\":\"observe\",\"observation\":{\"e1\":\"hl\",\"e2\":\"hl\",\"e3\":\"hr\",\"e4\":\"hl\",\"e5\":\"hl\",\"e6\":\"hr\"}}\n";
    let go = |seed: &str| {
        let mut c = std::process::Command::new(common::BIN);
        c.args(["run"]).arg(&model).arg(&pol).args([
            "--json",
            "--lookahead",
            "2",
            "--lookahead-samples",
            "3",
            "--seed",
            seed,
        ]);
        c.stdin(std::process::Stdio::piped())
            .stdout(std::process::Stdio::piped());
        let mut child = c.spawn().unwrap();
        use std::io::Write;
        child
            .stdin
            .take()
            .unwrap()
            .write_all(lines.as_bytes())
            .unwrap();
        let o = child.wait_with_output().unwrap();
        assert!(o.status.success());
        text(&o.stdout)
    };
    let x = go("11");
    assert_eq!(x, go("11"));
    assert_eq!(x.lines().count(), 2, "{x}");
    assert!(x.contains("\"lookahead_depth\":2"), "{x}");
}

#[test]
fn bad_options_are_refused() {
    let dir = temp_dir("lookahead", "bad");
    let model = project_model("tiger.sp");
    let pol = write_myopic(&dir);
    for bad in [
        &["--lookahead", "0"][..],
        &["--lookahead", "-1"],
        &["--lookahead", "x"],
        &["--lookahead", "2", "--step-time", "0"],
        &["--lookahead", "2", "--step-time", "-1"],
        &["--lookahead", "2", "--step-time", "nan"],
        &["--lookahead", "2", "--step-time", "inf"],
        &["--lookahead", "2", "--step-time", "soon"],
        &["--lookahead", "2", "--lookahead-samples", "0"],
        &["--step-time", "1"],
        &["--lookahead-samples", "4"],
    ] {
        for cmd in ["simulate", "run"] {
            let mut args: Vec<&dyn AsRef<std::ffi::OsStr>> = vec![&cmd, &model, &pol];
            for a in bad {
                args.push(a);
            }
            let o = sperseus(&args);
            assert_eq!(
                o.status.code(),
                Some(2),
                "{cmd} {bad:?}: {}",
                text(&o.stderr)
            );
            assert!(!o.stderr.is_empty());
        }
    }
    // An MDP policy has no vectors to search with.
    let mdp = dir.join("tiny.sp");
    std::fs::write(&mdp, tiny_finite(3)).unwrap();
    let mpol = dir.join("tiny.policy");
    solve(&mdp, &mpol, &[]);
    let o = sperseus(&[
        &"simulate",
        &mdp,
        &mpol,
        &"--lookahead",
        &"1",
        &"--episodes",
        &"2",
    ]);
    assert_eq!(o.status.code(), Some(2));
    assert!(
        text(&o.stderr).contains("MDP policy"),
        "{}",
        text(&o.stderr)
    );
}

#[test]
fn finite_horizon_caps_the_depth_at_the_steps_to_go() {
    let dir = temp_dir("lookahead", "finite");
    let model = project_model("tiger.sp");
    let pol = dir.join("tiger3.policy");
    solve(&model, &pol, &["--horizon", "3"]);
    let lines = "{\"cmd\":\"reset\"}\n{\"cmd\":\"observe\",\"observation\":{\"growl\":\"hearLeft\"}}\n{\"cmd\":\"observe\",\"observation\":{\"growl\":\"hearLeft\"}}\n{\"cmd\":\"observe\",\"observation\":{\"growl\":\"hearLeft\"}}\n";
    let mut c = std::process::Command::new(common::BIN);
    c.arg("run")
        .arg(&model)
        .arg(&pol)
        .args(["--json", "--lookahead", "5"])
        .stdin(std::process::Stdio::piped())
        .stdout(std::process::Stdio::piped());
    let mut child = c.spawn().unwrap();
    use std::io::Write;
    child
        .stdin
        .take()
        .unwrap()
        .write_all(lines.as_bytes())
        .unwrap();
    let o = child.wait_with_output().unwrap();
    let out: Vec<serde_json::Value> = text(&o.stdout)
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    assert_eq!(out.len(), 4, "{out:?}");
    let depths: Vec<Option<u64>> = out[..3]
        .iter()
        .map(|j| j["lookahead_depth"].as_u64())
        .collect();
    assert_eq!(depths, [Some(3), Some(2), Some(1)], "{out:?}");
    assert_eq!(out[3]["done"], true);
    // A search to the horizon is exact: the same expected value as the
    // exact finite-horizon policy at the start.
    let m = Model::load(&model).unwrap();
    let p = PolicyFile::read(&pol).unwrap();
    let mut c = Controller::new(m, &p).unwrap();
    c.reset().unwrap();
    let v0 = c.action().unwrap().value;
    c.set_lookahead(Some(LookaheadOptions::new(9))).unwrap();
    let d = c.action().unwrap();
    assert_eq!(c.lookahead_report().unwrap().depth, 3);
    assert!((d.value - v0).abs() < 1e-6, "{} vs {v0}", d.value);
}

#[test]
fn a_budget_too_small_for_depth_1_keeps_the_policy_actions() {
    let dir = temp_dir("lookahead", "budget");
    let model = project_model("tiger.sp");
    let pol = write_myopic(&dir);
    let sim = ["--episodes", "20", "--steps", "10", "--seed", "2"];
    let base = simulate_json(&model, &pol, &sim);
    let mut args = sim.to_vec();
    args.extend(["--lookahead", "2", "--step-time", "1e-9"]);
    let la = simulate_json(&model, &pol, &args);
    assert_eq!(la["lookahead"]["fallbacks"], la["lookahead"]["decisions"]);
    assert_eq!(la["lookahead"]["mean_depth"].as_f64(), Some(0.0));
    assert_eq!(la["mean_discounted"], base["mean_discounted"]);
    assert_eq!(la["action_counts"], base["action_counts"]);
}

#[test]
fn information_reward_model_runs_with_lookahead() {
    let dir = temp_dir("lookahead", "ir");
    let model = project_model("patrol-ir.sp");
    let pol = dir.join("patrol.policy");
    solve(&model, &pol, &["--time-limit", "10"]);
    let sim = ["--episodes", "100", "--steps", "20", "--seed", "4"];
    let base = simulate_json(&model, &pol, &sim);
    let mut args = sim.to_vec();
    args.extend(["--lookahead", "1"]);
    let la = simulate_json(&model, &pol, &args);
    println!("patrol-ir: {} without, {} with --lookahead 1", base, la);
    // A one-step backup of good vectors is no worse than them (within noise).
    assert!(
        f(&la, "ci95_high") >= f(&base, "ci95_low"),
        "{la} vs {base}"
    );
    assert_eq!(la["lookahead"]["fallbacks"].as_u64(), Some(0));
}

#[test]
fn the_search_needs_exact_beliefs() {
    use sperseus::run::factored::BeliefMode;
    let model = Model::load(&project_model("tiger.sp")).unwrap();
    let policy = reward_policy(&model);
    let mut c = Controller::with_belief(model, &policy, BeliefMode::Factored).unwrap();
    let e = c
        .set_lookahead(Some(LookaheadOptions::new(1)))
        .expect_err("a factored belief cannot be searched");
    assert!(e.to_string().contains("exact beliefs"), "{e}");
    // `auto` on a small model tracks the exact belief, and searches.
    let model = Model::load(&project_model("tiger.sp")).unwrap();
    let mut c = Controller::with_belief(model, &policy, BeliefMode::Auto).unwrap();
    c.set_lookahead(Some(LookaheadOptions::new(1))).unwrap();
    c.reset().unwrap();
    c.action().unwrap();
    assert_eq!(c.lookahead_report().expect("a search").depth, 1);
}
