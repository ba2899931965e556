//! The POMDP solver (Symbolic Perseus) through the `sperseus solve` binary:
//! reproducibility for a seed, the value of tiger and robot against their known
//! optima, snapshots of small policies, monotone V(b0) in the iteration budget,
//! the time limit, `--resume`, and exact finite-horizon solving.

mod common;

use common::{sperseus, text};

use std::path::{Path, PathBuf};
use std::process::Command;

use sperseus::policy::{PolicyBody, PolicyFile};

const BIN: &str = env!("CARGO_BIN_EXE_sperseus");

/// SARSOP's upper bound on tiger.95 at the uniform belief (solver.md).
const TIGER_UPPER: f64 = 19.3721;

/// Tiger with `discount 1.0` and `horizon 3` (the same dynamics as
/// `spudd_models/tiger.sp`).
const TIGER_FINITE: &str = "\
(variables (tiger left right))
(observations (growl hearLeft hearRight))
init (tiger (left (0.5)) (right (0.5)))
dd noisyEars
  (tiger' (left  (growl' (hearLeft (0.85)) (hearRight (0.15))))
          (right (growl' (hearLeft (0.15)) (hearRight (0.85)))))
enddd
dd uninformative (growl' (hearLeft (0.5)) (hearRight (0.5))) enddd
dd reset (tiger' (left (0.5)) (right (0.5))) enddd
action listen
  tiger (SAMEtiger)
  observe growl (noisyEars) endobserve
  cost (1)
endaction
action openLeft
  tiger (reset)
  observe growl (uninformative) endobserve
  cost (tiger (left (100)) (right (-10)))
endaction
action openRight
  tiger (reset)
  observe growl (uninformative) endobserve
  cost (tiger (left (-10)) (right (100)))
endaction
reward (0)
discount 1.0
horizon 3
";

fn temp_dir(test: &str) -> PathBuf {
    common::temp_dir("pomdp", test)
}

/// A finished solve: its policy file and JSON report.
struct Solved {
    policy: PathBuf,
    report: serde_json::Value,
}

impl Solved {
    fn value(&self) -> f64 {
        self.report["initial_value"]
            .as_f64()
            .expect("initial_value")
    }
    fn file(&self) -> PolicyFile {
        PolicyFile::read(&self.policy).expect("a readable policy file")
    }
}

/// `sperseus solve -q MODEL -o DIR/NAME.policy --report DIR/NAME.json EXTRA...`,
/// which must succeed.
fn solve(model: &Path, dir: &Path, name: &str, extra: &[&str]) -> Solved {
    let policy = dir.join(format!("{name}.policy"));
    let report = dir.join(format!("{name}.json"));
    let mut c = Command::new(BIN);
    c.arg("solve")
        .arg("-q")
        .arg(model)
        .arg("-o")
        .arg(&policy)
        .arg("--report")
        .arg(&report)
        .args(extra);
    let out = c.output().expect("run sperseus");
    assert!(
        out.status.success(),
        "solve {} {extra:?}: {:?}\nstderr:\n{}",
        model.display(),
        out.status,
        text(&out.stderr)
    );
    let report: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&report).unwrap()).expect("JSON report");
    Solved { policy, report }
}

/// The policy's RON text with the model path reduced to its file name, so the
/// snapshot does not depend on where the project is checked out.
fn snapshot_text(p: &Solved) -> String {
    let mut f = p.file();
    let name = Path::new(&f.model.file)
        .file_name()
        .unwrap()
        .to_string_lossy()
        .into_owned();
    f.model.file = name;
    f.to_ron()
}

fn pomdp_steps(f: &PolicyFile) -> &Vec<Vec<sperseus::policy::AlphaVector>> {
    match &f.body {
        PolicyBody::Pomdp { steps } => steps,
        other => panic!("not a POMDP policy: {other:?}"),
    }
}

#[test]
fn same_seed_same_policy_bytes() {
    let dir = temp_dir("seed");
    let tiger = common::project_model("tiger.sp");
    let opts = ["--seed", "7", "--iterations", "40"];
    let a = solve(&tiger, &dir, "a", &opts);
    let b = solve(&tiger, &dir, "b", &opts);
    assert_eq!(
        std::fs::read(&a.policy).unwrap(),
        std::fs::read(&b.policy).unwrap(),
        "two solves with the same seed and options wrote different policy files"
    );
    // Another seed may give another policy; it must still be a valid solve.
    let c = solve(&tiger, &dir, "c", &["--seed", "8", "--iterations", "40"]);
    assert!(c.value() <= TIGER_UPPER + 1e-9);
}

#[test]
fn tiger_value_with_defaults() {
    let dir = temp_dir("tiger");
    let s = solve(&common::project_model("tiger.sp"), &dir, "tiger", &[]);
    let v = s.value();
    assert!(
        (v - 19.37).abs() <= 0.005 * 19.37,
        "tiger V(b0) {v}, expected 19.37 within 0.5%"
    );
    assert!(
        v <= TIGER_UPPER + 1e-9,
        "tiger V(b0) {v} above SARSOP's upper bound {TIGER_UPPER}"
    );
    let f = s.file();
    assert_eq!(
        pomdp_steps(&f).len(),
        1,
        "a stationary policy: one vector set"
    );
}

#[test]
fn snapshot_tiger_policy() {
    let dir = temp_dir("snap-tiger");
    let s = solve(
        &common::project_model("tiger.sp"),
        &dir,
        "tiger",
        &["--iterations", "20", "--beliefs", "20", "--seed", "3"],
    );
    let f = s.file();
    let steps = pomdp_steps(&f);
    assert_eq!(steps.len(), 1);
    // Listening and both doors all appear in a sensible tiger policy.
    for a in 0..3 {
        assert!(
            steps[0].iter().any(|v| v.action == a),
            "no vector for action {a}"
        );
    }
    assert!(steps[0].iter().all(|v| v.ir.is_empty()));
    insta::assert_snapshot!("tiger_policy", snapshot_text(&s));
}

#[test]
fn snapshot_patrol_ir_policy() {
    let dir = temp_dir("snap-patrol");
    let s = solve(
        &common::project_model("patrol-ir.sp"),
        &dir,
        "patrol",
        &["--iterations", "10", "--beliefs", "20", "--seed", "1"],
    );
    let f = s.file();
    assert_eq!(f.model.state_vars.len(), 2);
    assert_eq!(f.model.ir_factors.len(), 1, "one IR factor (report)");
    let steps = pomdp_steps(&f);
    assert_eq!(steps.len(), 1);
    assert!(!steps[0].is_empty());
    for v in &steps[0] {
        assert!(v.action < 3, "a domain action (watch1..3): {v:?}");
        assert_eq!(v.ir.len(), 1, "one IR choice per vector: {v:?}");
        assert!(v.ir[0] < 4, "an IR value of r1 r2 r3 none: {v:?}");
    }
    // The best IR reward per step is 1 (a right report), so V <= 1 / (1 - gamma).
    let v = s.value();
    assert!(v <= 1.0 / (1.0 - 0.95) + 1e-9, "V(b0) {v}");
    // With QMDP bounds that left out the IR rewards of later steps, backups
    // skipped the best actions and this budget reached only V(b0) 2.95; without
    // any pruning it reaches 4.45.
    assert!(
        v > 4.0,
        "V(b0) {v}: were actions pruned by a bound that is too low?"
    );
    insta::assert_snapshot!("patrol_ir_policy", snapshot_text(&s));
}

#[test]
fn value_non_decreasing_in_iterations() {
    let dir = temp_dir("monotone");
    let tiger = common::project_model("tiger.sp");
    let mut last = f64::NEG_INFINITY;
    let mut seen = Vec::new();
    for n in [1u32, 2, 4, 8] {
        let n_s = n.to_string();
        let s = solve(
            &tiger,
            &dir,
            &format!("n{n}"),
            &["--rounds", "1", "--seed", "1", "--iterations", &n_s],
        );
        assert_eq!(s.report["iterations"].as_u64(), Some(n as u64));
        let v = s.value();
        seen.push((n, v));
        assert!(
            v >= last - 1e-9,
            "V(b0) decreased with more iterations: {seen:?}"
        );
        last = v;
    }
}

#[test]
fn time_limit_on_network_cycle7() {
    let Some(corpus) = common::corpus() else {
        return;
    };
    let dir = temp_dir("time-limit");
    let model = corpus.join("symbolic-perseus/network/cycle7.txt");
    let start = std::time::Instant::now();
    let s = solve(&model, &dir, "cycle7", &["--time-limit", "0.3"]);
    let wall = start.elapsed().as_secs_f64();
    assert_eq!(
        s.report["stop_reason"], "time limit reached",
        "{}",
        s.report
    );
    assert_eq!(s.report["converged"], false);
    let f = s.file();
    assert!(!pomdp_steps(&f)[0].is_empty());
    assert!(
        wall < 15.0,
        "--time-limit 0.3 took {wall:.1}s of wall time (model loading included)"
    );
}

#[test]
fn resume_does_not_lose_value() {
    let dir = temp_dir("resume");
    let tiger = common::project_model("tiger.sp");
    let first = solve(&tiger, &dir, "first", &["--iterations", "5"]);
    let first_p = first.policy.to_string_lossy().into_owned();
    let second = solve(
        &tiger,
        &dir,
        "second",
        &["--iterations", "5", "--resume", &first_p],
    );
    assert!(
        second.value() >= first.value() - 1e-9,
        "resumed V(b0) {} below the first run's {}",
        second.value(),
        first.value()
    );
    assert!(second.value() <= TIGER_UPPER + 1e-9);
}

#[test]
fn resume_refuses_other_models() {
    let dir = temp_dir("resume-other");
    let tiger = common::project_model("tiger.sp");
    // A policy of another model: patrol-ir (POMDP) and machine.spudd (MDP).
    let patrol = solve(
        &common::project_model("patrol-ir.sp"),
        &dir,
        "patrol",
        &["--iterations", "2"],
    );
    let machine = solve(
        &common::project_model("machine.spudd"),
        &dir,
        "machine",
        &[],
    );
    for other in [&patrol.policy, &machine.policy] {
        let out = dir.join("refused.policy");
        let o = sperseus(&[
            &"solve",
            &"-q",
            &tiger,
            &"-o",
            &out,
            &"--iterations",
            &"2",
            &"--resume",
            other,
        ]);
        let err = text(&o.stderr);
        assert!(
            !o.status.success(),
            "resuming tiger from {} succeeded",
            other.display()
        );
        assert!(
            err.contains("cannot resume") && err.contains("not for this model"),
            "unclear message resuming from {}: {err}",
            other.display()
        );
        assert!(!out.exists(), "a refused resume wrote a policy");
    }
}

#[test]
fn finite_horizon_tiger_is_exact() {
    let dir = temp_dir("finite");
    let model = dir.join("tiger3.sp");
    std::fs::write(&model, TIGER_FINITE).unwrap();
    let s = solve(&model, &dir, "tiger3", &[]);
    let f = s.file();
    assert_eq!(pomdp_steps(&f).len(), 3, "one vector set per step to go");
    assert_eq!(f.model.horizon, Some(3));
    assert_eq!(s.report["horizon"].as_u64(), Some(3));
    let exact = common::tiger_exact([0.5, 0.5], 3);
    let v = s.value();
    assert!(
        (v - exact).abs() <= 1e-6,
        "finite-horizon tiger V(b0) {v}, exact 3-step optimum {exact}"
    );
}

#[test]
fn robot_value_with_enough_iterations() {
    let Some(corpus) = common::corpus() else {
        return;
    };
    let dir = temp_dir("robot");
    let model = corpus.join("symbolic-perseus/robot/robot.txt");
    // gamma = 0.99: the default budget (150 iterations) is too short, see
    // `robot_value_with_defaults`.
    let s = solve(&model, &dir, "robot", &["--iterations", "1000"]);
    let v = s.value();
    let exact = 94.438944;
    assert!(
        (v - exact).abs() <= 0.01 * exact,
        "robot V(b0) {v}, exact {exact}"
    );
    assert!(
        v <= exact + 1e-6,
        "robot V(b0) {v} above the optimum {exact}"
    );
}

#[test]
fn robot_value_with_defaults() {
    let Some(corpus) = common::corpus() else {
        return;
    };
    let dir = temp_dir("robot-defaults");
    let model = corpus.join("symbolic-perseus/robot/robot.txt");
    let s = solve(&model, &dir, "robot", &[]);
    let v = s.value();
    let exact = 94.438944;
    assert!(
        (v - exact).abs() <= 0.01 * exact,
        "robot V(b0) {v}, exact {exact}"
    );
}

#[test]
fn predictive_strategy_search_on_tiger() {
    // The predictive search (observation trees from predicted beliefs) forced
    // on a model where the exact one is the default: near the optimum too, and
    // never above the upper bound.
    let dir = temp_dir("predictive-tiger");
    let tiger = common::project_model("tiger.sp");
    let s = solve(&tiger, &dir, "p", &["--strategy-search", "predictive"]);
    let v = s.value();
    assert!(
        (v - 19.37).abs() <= 0.005 * 19.37,
        "tiger V(b0) {v} with predictive strategies, expected 19.37 within 0.5%"
    );
    assert!(
        v <= TIGER_UPPER + 1e-9,
        "tiger V(b0) {v} above {TIGER_UPPER}"
    );
    // Every vector has a strategy into the set (the policy graph).
    let f = s.file();
    assert!(pomdp_steps(&f)[0].iter().all(|v| v.strategy.is_some()));
}

#[test]
fn predictive_refused_where_it_does_not_apply() {
    // coffee3po's observation functions mention current-state variables.
    let Some(corpus) = common::corpus() else {
        return;
    };
    let m = corpus.join("symbolic-perseus/coffee/coffee3po.txt");
    let dir = temp_dir("predictive-refused");
    let out = sperseus(&[
        &"solve",
        &"-q",
        &m,
        &"-o",
        &dir.join("x.policy"),
        &"--strategy-search",
        &"predictive",
    ]);
    assert!(!out.status.success());
    assert!(
        text(&out.stderr).contains("--strategy-search predictive needs"),
        "stderr: {}",
        text(&out.stderr)
    );
}

#[test]
fn sysadmin_with_many_observations_is_solved_and_reproducible() {
    // IPPC sysadmin_1: 10 observation variables (1024 joint observations). The
    // automatic choice is the predictive search; a short solve must improve on
    // its start and give the same policy file twice (no clock in the budget).
    let Some(corpus) = common::corpus() else {
        return;
    };
    let m = corpus.join("ippc2011/pomdp/sysadmin_inst_pomdp__1.sperseus");
    let dir = temp_dir("sysadmin");
    let opts = [
        "--discount",
        "0.95",
        "--horizon",
        "0",
        "--rounds",
        "1",
        "--iterations",
        "3",
        "--beliefs",
        "20",
    ];
    let a = solve(&m, &dir, "a", &opts);
    let b = solve(&m, &dir, "b", &opts);
    assert_eq!(
        std::fs::read(&a.policy).unwrap(),
        std::fs::read(&b.policy).unwrap(),
        "same seed and options, different policy files"
    );
    assert_eq!(a.report["iterations"], 3);
    let none = solve(&m, &dir, "z", &[&opts[..7], &["0"]].concat());
    assert!(
        a.value() >= none.value() - 1e-9,
        "V(b0) {} after 3 iterations below {} after none",
        a.value(),
        none.value()
    );
    // Java Symbolic Perseus reached 114.9 after 10 iterations of 50 points;
    // the pure strategies alone are far below. A loose sanity range:
    assert!(a.value() > 80.0 && a.value() < 200.0, "V(b0) {}", a.value());
}

#[test]
fn finite_horizon_iteration_budget_counts_steps() {
    // `--iterations N` with a horizon stops after N backed-up steps, also in the
    // middle of the first round; the policy still covers every decision step.
    let dir = temp_dir("finite-budget");
    let model = dir.join("tiger3.sp");
    std::fs::write(&model, TIGER_FINITE).unwrap();
    let s = solve(
        &model,
        &dir,
        "two",
        &["--iterations", "2", "--complete-cut", "false"],
    );
    assert_eq!(s.report["iterations"].as_u64(), Some(2));
    assert_eq!(s.report["steps_solved"].as_u64(), Some(2));
    assert_eq!(
        s.report["stop_reason"].as_str(),
        Some("iteration limit reached")
    );
    assert_eq!(pomdp_steps(&s.file()).len(), 3);
    // The reported lower bound is the written policy's exact value (its
    // tree of observations is small): above a 3-step plan's value, one
    // action whatever is heard (listening, -1, which keeps the uniform
    // belief) then the optimal 2-step plan, and at most the 3-step optimum.
    let two = common::tiger_exact([0.5, 0.5], 2);
    assert!(s.report["written_value_beliefs"].as_u64().is_some());
    assert!(
        s.value() >= two - 1.0 - 1e-9,
        "V(b0) {} is below one listen then the 2-step value {two}",
        s.value()
    );
    assert!(s.value() <= common::tiger_exact([0.5, 0.5], 3) + 1e-9);
    let meaning = s.report["initial_value_meaning"].as_str().unwrap();
    assert!(
        meaning.contains("the exact value at b0 of the policy written"),
        "{meaning}"
    );
    // So the report's bound on the written policy is that value, surely.
    let w = &s.report["written_lower_bound"];
    assert_eq!(w["kind"], "exact");
    assert_eq!(w["confidence"].as_f64(), Some(1.0));
    assert_eq!(w["value"].as_f64(), Some(s.value()));
    // The selection's 95% lower confidence bound on the written policy's
    // value (from its seeded episodes) is at most that exact value, and
    // far above the least return possible (3 steps of -100).
    let lb = &s.report["selection"]["estimate"]["lower_bound"];
    let (bound, least) = (
        lb["value"].as_f64().unwrap(),
        lb["returns_within"][0].as_f64().unwrap(),
    );
    assert!(least < -250.0, "least return {least}");
    assert!(
        bound <= s.value() + 1e-9 && bound > s.value() - 5.0,
        "95% lower bound {bound} against the exact value {}",
        s.value()
    );
    // With --complete-cut the first decision is completed by a backup at b0
    // against the 2-step set, written where the episodes find it at least as
    // good as QMDP: the value is then the written policy's, at least the
    // prefix bound and at most the 3-step optimum.
    let c = solve(
        &model,
        &dir,
        "completed",
        &["--iterations", "2", "--complete-cut", "true"],
    );
    assert_eq!(c.report["iterations"].as_u64(), Some(2));
    assert_eq!(c.report["steps_solved"].as_u64(), Some(2));
    assert_eq!(pomdp_steps(&c.file()).len(), 3);
    assert!(
        c.value() >= s.value() - 1e-9,
        "{} < {}",
        c.value(),
        s.value()
    );
    assert!(c.value() <= common::tiger_exact([0.5, 0.5], 3) + 1e-9);
    let meaning = c.report["initial_value_meaning"].as_str().unwrap();
    assert!(
        meaning.contains("on the value of the policy written"),
        "{meaning}"
    );
}

#[test]
fn time_limits_at_every_phase_of_a_large_finite_horizon_solve() {
    // IPPC navigation_3 (8M states, horizon 40, predictive strategies): limits that
    // land in QMDP, pure strategies, the first round's sampling and backups. Every
    // one must stop cleanly and write a readable policy covering the horizon.
    // (The interruption once escaped as an error from a second round's sampling,
    // with --time-limit 20; that case is too slow for this test and was checked by
    // hand.)
    let Some(corpus) = common::corpus() else {
        return;
    };
    let model = corpus.join("ippc2011/pomdp/navigation_inst_pomdp__3.sperseus");
    let dir = temp_dir("time-limits-nav3");
    for (i, limit) in ["0.2", "0.7", "1.5", "3", "6"].iter().enumerate() {
        let s = solve(&model, &dir, &format!("nav{i}"), &["--time-limit", limit]);
        let f = s.file();
        assert_eq!(pomdp_steps(&f).len(), 40, "--time-limit {limit}");
        assert!(s.report["initial_value"].as_f64().is_some());
    }
}

/// `--threads 2` (back-projections of new vectors split with a worker that has
/// its own copy of the model, the QMDP bound's backups, FIB's actions, the
/// sawtooth's refinement beside each iteration) writes the same policy, upper
/// bound included, as `--threads 1`, and the file does not record the thread
/// count (so the default, one per core, writes it too): on Tiger, and on
/// coffee3po (exact strategy search, 9 actions) and cycle4 (predictive
/// strategies, the joint phase) from the corpus.
#[test]
fn threads_write_the_same_policy() {
    let dir = temp_dir("threads");
    let mut models = vec![(common::project_model("tiger.sp"), "40")];
    if let Some(c) = common::corpus() {
        models.push((c.join("symbolic-perseus/coffee/coffee3po.txt"), "12"));
        models.push((c.join("symbolic-perseus/network/cycle4.txt"), "30"));
    }
    for (i, (m, its)) in models.iter().enumerate() {
        let one = solve(
            m,
            &dir,
            &format!("one{i}"),
            &["--iterations", its, "--threads", "1"],
        );
        let two = solve(
            m,
            &dir,
            &format!("two{i}"),
            &["--iterations", its, "--threads", "2"],
        );
        let (mut a, mut b) = (one.file(), two.file());
        assert!(!b.solver.options.iter().any(|(k, _)| k == "threads"));
        a.model.file.clear();
        b.model.file.clear();
        assert_eq!(a.to_ron(), b.to_ron(), "{}", m.display());
        assert_eq!(one.value(), two.value(), "{}", m.display());
    }
}

/// POMDP-IR ties go to the null value: patrol-ir's `report` pays +1 for the
/// person's room and -0.5 otherwise, so a commit pays exactly when b(room) >
/// 1/3. At the uniform initial belief committing and not committing are worth
/// the same, and the first decision is `none`; over simulated runs every commit
/// is made above the threshold and every `none` at or below it.
#[test]
fn ir_commits_only_above_the_threshold() {
    use sperseus::run::controller::Controller;
    use sperseus::run::simulate::{simulate, SimOptions, TraceStep};
    let dir = temp_dir("ir-ties");
    let model = common::project_model("patrol-ir.sp");
    let s = solve(&model, &dir, "patrol", &[]);
    let m = sperseus::Model::load(&model).unwrap();
    let none = m.ir_factors[0]
        .values
        .iter()
        .position(|v| v == "none")
        .unwrap();
    let mut c = Controller::new(m, &s.file()).unwrap();
    c.reset().unwrap();
    assert_eq!(c.action().unwrap().ir, vec![none]);
    let (mut commits, mut nulls) = (0u64, 0u64);
    let mut sink = |_: &sperseus::Model, st: &TraceStep| {
        let b = &st.marginals[1]; // person
        match st.ir[0] {
            k if k == none => {
                nulls += 1;
                assert!(b.iter().all(|&p| p <= 1.0 / 3.0 + 1e-9), "{st:?}");
            }
            k => {
                commits += 1;
                assert!(b[k] > 1.0 / 3.0, "{st:?}");
            }
        }
        Ok(())
    };
    let opts = SimOptions {
        episodes: 50,
        steps: 30,
        seed: 4,
    };
    simulate(&mut c, &opts, Some(&mut sink)).unwrap();
    assert!(commits > 0 && nulls > 0, "commits {commits}, nulls {nulls}");
}

#[test]
fn the_report_says_when_the_last_round_still_raised_the_value() {
    // patrol-ir with 10 iterations: 5 rounds of 2, each still rising, and a
    // wide gap between the bounds: a plateau of the iteration budget.
    let dir = temp_dir("plateau");
    let s = solve(
        &common::project_model("patrol-ir.sp"),
        &dir,
        "short",
        &["--iterations", "10"],
    );
    let rounds = s.report["rounds"].as_array().expect("rounds");
    let ends: Vec<u64> = rounds
        .iter()
        .map(|r| r["iterations"].as_u64().unwrap())
        .collect();
    assert_eq!(ends, [2, 4, 6, 8, 10]);
    assert!(!rounds[0]["raised"].as_bool().unwrap());
    for w in rounds.windows(2) {
        if w[1]["raised"].as_bool().unwrap() {
            assert!(w[1]["value"].as_f64() > w[0]["value"].as_f64(), "{w:?}");
        }
    }
    assert!(rounds[4]["raised"].as_bool().unwrap(), "{rounds:?}");
    let note = s.report["plateau"].as_str().expect("a plateau note");
    assert!(
        note.contains("still rose in the last of 5 rounds"),
        "{note}"
    );
    assert!(s.report["relative_gap"].as_f64().unwrap() > 1e-4);

    // Tiger's default solve ends with equal bounds: no note, whatever the rounds did.
    let t = solve(&common::project_model("tiger.sp"), &dir, "tiger", &[]);
    assert_eq!(t.report["rounds"].as_array().map(Vec::len), Some(5));
    assert!(t.report["relative_gap"].as_f64().unwrap() <= 1e-4);
    assert!(t.report.get("plateau").is_none(), "{}", t.report);
}

/// Models with bound-guided trials (Tiger) keep each round's points for the
/// rounds after it by default; `--keep-points false` backs up only the last
/// round's, and the choice is recorded in the policy's options.
#[test]
fn rounds_keep_their_points_where_trials_run() {
    let dir = temp_dir("keep-points");
    let tiger = common::project_model("tiger.sp");
    let args = ["--rounds", "3", "--beliefs", "10", "--iterations", "30"];
    let points = |s: &Solved| s.report["belief_points"].as_u64().expect("points");
    let kept = solve(&tiger, &dir, "kept", &args);
    let mut fresh_args = args.to_vec();
    fresh_args.extend(["--keep-points", "false"]);
    let fresh = solve(&tiger, &dir, "fresh", &fresh_args);
    println!("points kept {} fresh {}", points(&kept), points(&fresh));
    assert!(points(&fresh) <= 10 + 10 / 4 + 1, "{}", fresh.report);
    assert!(
        points(&kept) > points(&fresh),
        "{} {}",
        kept.report,
        fresh.report
    );
    let options = fresh.file().solver.options;
    assert!(
        options
            .iter()
            .any(|(k, v)| k == "keep_points" && v == "false"),
        "{options:?}"
    );
    assert!(kept.value() <= 19.3714 + 1e-6 && fresh.value() <= 19.3714 + 1e-6);
}
