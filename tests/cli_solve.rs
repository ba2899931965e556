//! The `sperseus` binary as a child process: `solve` with a JSON report,
//! `policy show` (with `--dot`), stopping by time limit and by SIGINT (a valid
//! policy is written either way, never a half-written one), and refusing an
//! undiscounted infinite-horizon problem.

mod common;

use common::{sperseus, text};

use std::path::{Path, PathBuf};
use std::process::{Command, Output, Stdio};
use std::time::{Duration, Instant};

use sperseus::policy::{PolicyBody, PolicyFile};

const BIN: &str = env!("CARGO_BIN_EXE_sperseus");

fn temp_dir(test: &str) -> PathBuf {
    common::temp_dir("cli", test)
}

fn assert_success(what: &str, out: &Output) {
    assert!(
        out.status.success(),
        "{what}: {:?}\nstdout:\n{}\nstderr:\n{}",
        out.status,
        text(&out.stdout),
        text(&out.stderr)
    );
}

/// No temporary file of the atomic write is left in `dir`.
fn assert_no_temp_files(dir: &Path) {
    for e in std::fs::read_dir(dir).unwrap().flatten() {
        let name = e.file_name().to_string_lossy().into_owned();
        assert!(!name.contains(".tmp"), "temporary file left: {name}");
    }
}

#[test]
fn solve_with_report() {
    let dir = temp_dir("report");
    let p = dir.join("machine.policy");
    let r = dir.join("machine.json");
    let model = common::project_model("machine.spudd");
    let out = sperseus(&[&"solve", &model, &"-o", &p, &"--report", &r, &"--quiet"]);
    assert_success("solve", &out);
    assert!(
        out.stderr.is_empty(),
        "--quiet prints nothing: {}",
        text(&out.stderr)
    );

    let report: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&r).unwrap()).unwrap();
    let obj = report.as_object().expect("a JSON object");
    for key in [
        "iterations",
        "bellman_error",
        "value_nodes",
        "policy_nodes",
        "initial_value",
        "value_min",
        "value_max",
        "value_mean",
        "seconds",
        "peak_memory_bytes",
    ] {
        assert!(obj.contains_key(key), "report lacks `{key}`: {report}");
    }
    // POMDP-only fields are left out of an MDP report.
    for key in ["vectors", "vector_nodes", "belief_points"] {
        assert!(!obj.contains_key(key), "MDP report has `{key}`");
    }
    let f = |k: &str| obj[k].as_f64().unwrap_or_else(|| panic!("{k} is a number"));
    let u = |k: &str| {
        obj[k]
            .as_u64()
            .unwrap_or_else(|| panic!("{k} is an integer"))
    };
    assert_eq!(u("iterations"), 49);
    assert!(f("bellman_error") >= 0.0 && f("bellman_error") <= 0.01);
    assert_eq!(u("value_nodes"), 10);
    assert_eq!(u("policy_nodes"), 5);
    assert!(f("value_min") <= f("value_mean") && f("value_mean") <= f("value_max"));
    assert!(f("value_min") < f("value_max"));
    // machine.spudd has no `init`: uniform, so V(init) is the mean over states.
    assert!((f("initial_value") - f("value_mean")).abs() < 1e-9);
    assert!(f("seconds") >= 0.0 && f("seconds") < 60.0);
    assert!(u("peak_memory_bytes") > 0, "VmHWM on Linux");
    assert_eq!(obj["converged"], serde_json::json!(true));
    assert_eq!(obj["stop_reason"], serde_json::json!("converged"));

    let file = PolicyFile::read(&p).unwrap();
    assert!(file.solver.converged);
    assert_eq!(file.solver.iterations, 49);
    assert_eq!(file.model.actions, ["run", "oil", "repair"]);
    let PolicyBody::Mdp { steps } = &file.body else {
        panic!("an MDP policy");
    };
    assert_eq!(steps.len(), 1);
    // The file and the report agree on the value range.
    let roots = file.table.roots();
    let mut leaves = vec![];
    let value = roots[steps[0].value.expect("the first value") as usize];
    file.table.visit(value, &mut add::Marks::default(), |_, e| {
        if let add::TableEntry::Leaf(x) = e {
            leaves.push(x);
        }
    });
    let lo = leaves.iter().cloned().fold(f64::INFINITY, f64::min);
    let hi = leaves.iter().cloned().fold(f64::NEG_INFINITY, f64::max);
    // (to 1e-12: serde_json's default float parsing is not exactly round-trip)
    assert!((lo - f("value_min")).abs() <= 1e-12 * lo.abs().max(1.0));
    assert!((hi - f("value_max")).abs() <= 1e-12 * hi.abs().max(1.0));
    assert_no_temp_files(&dir);

    // `policy show` summarises it.
    let out = sperseus(&[&"policy", &"show", &p]);
    assert_success("policy show", &out);
    let s = text(&out.stdout);
    assert!(s.contains("1 step(s) (stationary)"), "{s}");
    assert!(s.contains("49 iterations"), "{s}");
    assert!(s.contains("3 actions"), "{s}");
    assert!(s.contains(&file.model.fingerprint), "{s}");

    // ... and writes Graphviz files.
    let dot = dir.join("dot");
    let out = sperseus(&[&"policy", &"show", &p, &"--dot", &dot]);
    assert_success("policy show --dot", &out);
    let value = std::fs::read_to_string(dot.join("value.dot")).unwrap();
    let policy = std::fs::read_to_string(dot.join("policy.dot")).unwrap();
    assert!(
        value.starts_with("digraph") && value.contains("wear"),
        "{value}"
    );
    assert!(policy.starts_with("digraph"), "{policy}");
    // machine's optimal policy uses all three actions.
    for a in ["run", "oil", "repair"] {
        assert!(
            policy.contains(&format!("\"{a}\"")),
            "{a} in policy.dot:\n{policy}"
        );
    }
    assert!(text(&out.stdout).contains("policy.dot"));
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn policy_show_non_stationary() {
    let dir = temp_dir("finite");
    let m = dir.join("tiny.spudd");
    std::fs::write(&m, common::tiny_finite(3)).unwrap();
    let p = dir.join("tiny.policy");
    assert_success("solve", &sperseus(&[&"solve", &m, &"-o", &p, &"--quiet"]));
    let out = sperseus(&[&"policy", &"show", &p, &"--dot", &dir.join("dot")]);
    assert_success("policy show", &out);
    let s = text(&out.stdout);
    assert!(s.contains("3 step(s)") && !s.contains("stationary"), "{s}");
    assert!(s.contains("horizon 3"), "{s}");
    for t in 0..3 {
        for f in [format!("value-{t}.dot"), format!("policy-{t}.dot")] {
            let d = std::fs::read_to_string(dir.join("dot").join(&f)).unwrap();
            assert!(d.starts_with("digraph"), "{f}");
        }
    }
    // 1 step to go: every action ties, `wait` (declared last) wins.
    let last = std::fs::read_to_string(dir.join("dot/policy-2.dot")).unwrap();
    assert!(
        last.contains("\"wait\"") && !last.contains("\"flip\""),
        "{last}"
    );
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn discount_one_infinite_horizon_is_refused() {
    let dir = temp_dir("refuse");
    let m = dir.join("tiny.spudd");
    std::fs::write(&m, common::tiny_finite(3)).unwrap();
    let p = dir.join("never.policy");
    let out = sperseus(&[&"solve", &m, &"-o", &p, &"--horizon", &"0", &"--quiet"]);
    assert!(!out.status.success(), "must fail: {:?}", out.status);
    assert_ne!(out.status.code(), Some(101), "a panic is not a refusal");
    let err = text(&out.stderr);
    assert!(
        err.contains("discount 1") && err.contains("finite horizon"),
        "a clear message: {err}"
    );
    assert!(!p.exists(), "no policy written");
    // With a discount below 1 the same override is accepted.
    let out = sperseus(&[
        &"solve",
        &m,
        &"-o",
        &p,
        &"--horizon",
        &"0",
        &"--discount",
        &"0.9",
        &"--quiet",
    ]);
    assert_success("discount 0.9, infinite horizon", &out);
    let f = PolicyFile::read(&p).unwrap();
    assert_eq!(f.model.horizon, None);
    assert_eq!(f.model.discount, 0.9);
    let _ = std::fs::remove_dir_all(&dir);
}

/// A time limit that no duration holds is refused by the option parser
/// (exit 2, the value named), not a panic.
#[test]
fn bad_time_limits_are_refused() {
    let dir = temp_dir("bad-time");
    let m = dir.join("tiny.spudd");
    std::fs::write(&m, common::tiny_finite(3)).unwrap();
    let p = dir.join("never.policy");
    for bad in ["-1", "nan", "inf", "1e300", "soon"] {
        let arg = format!("--time-limit={bad}");
        let out = sperseus(&[&"solve", &m, &"-o", &p, &arg, &"--quiet"]);
        assert_eq!(out.status.code(), Some(2), "{bad}: {:?}", out.status);
        let err = text(&out.stderr);
        assert!(err.contains(bad), "{bad}: {err}");
        assert!(!p.exists(), "{bad}: no policy written");
    }
    let out = sperseus(&[&"solve", &m, &"-o", &p, &"--time-limit", &"0", &"--quiet"]);
    assert_success("a zero time limit", &out);
    let _ = std::fs::remove_dir_all(&dir);
}

/// `solve MODEL -o DIR/NAME.policy --report DIR/NAME.json --quiet EXTRA...`,
/// which must succeed: the report, and the policy file's path.
fn solve_quietly(
    dir: &Path,
    model: &Path,
    name: &str,
    extra: &[&str],
) -> (serde_json::Value, PathBuf) {
    let p = dir.join(format!("{name}.policy"));
    let r = dir.join(format!("{name}.json"));
    let mut args: Vec<&dyn AsRef<std::ffi::OsStr>> =
        vec![&"solve", &model, &"-o", &p, &"--report", &r, &"--quiet"];
    for x in extra {
        args.push(x);
    }
    let out = sperseus(&args);
    assert_success(name, &out);
    let report = serde_json::from_str(&std::fs::read_to_string(&r).unwrap()).unwrap();
    (report, p)
}

/// `--backups dense` solves an included model with every backup on tables:
/// the report counts them, the policy file records the option, and the value
/// is the diagrams' (machine.spudd, 49 iterations and the policy sweep).
#[test]
fn solve_with_dense_backups() {
    let dir = temp_dir("dense");
    let model = common::project_model("machine.spudd");
    let mut values = Vec::new();
    for mode in ["dense", "diagrams"] {
        let (report, p) = solve_quietly(&dir, &model, mode, &["--backups", mode]);
        let dense = if mode == "dense" { 50 } else { 0 };
        assert_eq!(
            report["dense_backups"],
            serde_json::json!(dense),
            "{report}"
        );
        assert_eq!(report["iterations"], serde_json::json!(49), "{report}");
        values.push(report["value_mean"].as_f64().unwrap());
        let file = PolicyFile::read(&p).unwrap();
        let opt = ("backups".to_string(), mode.to_string());
        assert!(
            file.solver.options.contains(&opt),
            "{:?}",
            file.solver.options
        );
    }
    assert!(
        (values[0] - values[1]).abs() <= 1e-9 * values[1].abs(),
        "{values:?}"
    );
    let _ = std::fs::remove_dir_all(&dir);
}

/// `--reachable`: the report counts the reachable states and gives the
/// statistics over the first decision's (courier.spudd starts in one state),
/// the policy file records the option and `policy show` says what it means,
/// and V(init) is the full solve's. A POMDP is refused.
#[test]
fn solve_reachable_states_only() {
    let dir = temp_dir("reachable");
    let model = common::project_model("courier.spudd");
    let mut reports = Vec::new();
    for (name, extra) in [("full", None), ("reachable", Some("--reachable"))] {
        let flags: Vec<&str> = extra.into_iter().collect();
        let (report, p) = solve_quietly(&dir, &model, name, &flags);
        let shown = sperseus(&[&"policy", &"show", &p]);
        assert_success("show", &shown);
        let mentions = text(&shown.stdout).contains("reachable from the initial state only");
        assert_eq!(mentions, extra.is_some(), "{}", text(&shown.stdout));
        let file = PolicyFile::read(&p).unwrap();
        let opt = ("reachable".to_string(), "true".to_string());
        assert_eq!(file.solver.options.contains(&opt), extra.is_some());
        reports.push(report);
    }
    let (full, reach) = (&reports[0], &reports[1]);
    assert!(full.get("reachable_states").is_none(), "{full}");
    assert_eq!(
        reach["reachable_states"],
        serde_json::json!(12.0),
        "{reach}"
    );
    let v = full["initial_value"].as_f64().unwrap();
    assert!((reach["initial_value"].as_f64().unwrap() - v).abs() <= 1e-12);
    for key in ["value_min", "value_max", "value_mean"] {
        assert!(
            (reach[key].as_f64().unwrap() - v).abs() <= 1e-12,
            "{key}: {reach}"
        );
    }
    assert!(full["value_min"].as_f64().unwrap() < v, "{full}");
    // `info --reachable` counts what the solve restricts to.
    for (flag, want) in [
        (None, serde_json::Value::Null),
        (Some("--reachable"), {
            serde_json::json!({"states": 12.0, "steps": 8, "closed": true})
        }),
    ] {
        let mut args: Vec<&dyn AsRef<std::ffi::OsStr>> = vec![&"info", &model, &"--json"];
        if let Some(f) = &flag {
            args.push(f);
        }
        let out = sperseus(&args);
        assert_success("info", &out);
        let info: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
        assert_eq!(info["reachable"], want, "{info}");
    }
    let pomdp = sperseus(&[
        &"solve",
        &common::project_model("tiger.sp"),
        &"-o",
        &dir.join("tiger.policy"),
        &"--reachable",
    ]);
    assert_eq!(pomdp.status.code(), Some(2));
    assert!(text(&pomdp.stderr).contains("--reachable applies to MDPs only"));
    let _ = std::fs::remove_dir_all(&dir);
}

/// A model that takes several seconds to solve (~5 s unloaded; elevators_1
/// took that long on diagrams, and takes 0.5 s with dense backups).
fn slow_model() -> Option<PathBuf> {
    Some(common::corpus()?.join("ippc2011/mdp/skill_teaching_inst_mdp__3.spudd"))
}

/// Reads the policy of an interrupted solve: a valid 40-step policy, not converged.
fn check_stopped(p: &Path, reason: &str) -> PolicyFile {
    let f = PolicyFile::read(p).unwrap();
    assert!(!f.solver.converged, "{:?}", f.solver);
    assert_eq!(f.solver.stop_reason, reason);
    assert!(f.solver.iterations < 40, "{:?}", f.solver);
    assert_eq!(f.solver.error_bound, None, "no bound for a partial solve");
    let PolicyBody::Mdp { steps } = &f.body else {
        panic!("an MDP policy");
    };
    assert_eq!(steps.len(), 40, "one decision per step even when stopped");
    f
}

#[test]
fn time_limit_writes_best_policy() {
    let Some(model) = slow_model() else {
        return;
    };
    let dir = temp_dir("time");
    let p = dir.join("p.policy");
    let r = dir.join("r.json");
    let t = Instant::now();
    let out = sperseus(&[
        &"solve",
        &model,
        &"-o",
        &p,
        &"--report",
        &r,
        &"--time-limit",
        &"0.5",
        &"--quiet",
    ]);
    let secs = t.elapsed().as_secs_f64();
    assert_success("solve --time-limit 0.5", &out);
    println!("--time-limit 0.5: exited after {secs:.2}s");
    // One backup of elevators takes ~0.1-0.3 s; allow for a loaded machine.
    assert!(secs < 4.0, "time limit 0.5 s, took {secs:.2}s");
    let f = check_stopped(&p, "time limit reached");
    assert!(f.solver.iterations >= 1, "some backups in 0.5 s");
    assert!(
        f.solver
            .options
            .contains(&("time_limit".to_string(), "0.5".to_string())),
        "options as given: {:?}",
        f.solver.options
    );
    let report: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&r).unwrap()).unwrap();
    assert_eq!(report["converged"], serde_json::json!(false));
    assert_eq!(
        report["stop_reason"],
        serde_json::json!("time limit reached")
    );
    assert_no_temp_files(&dir);
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn sigint_writes_best_policy() {
    let Some(model) = slow_model() else {
        return;
    };
    let dir = temp_dir("sigint");
    let p = dir.join("p.policy");
    let mut child = Command::new(BIN)
        .arg("solve")
        .arg(&model)
        .arg("-o")
        .arg(&p)
        .arg("--quiet")
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    std::thread::sleep(Duration::from_secs(1));
    // Still running (the full solve takes several seconds), nothing written yet.
    assert!(
        child.try_wait().unwrap().is_none(),
        "solve ended within 1 s"
    );
    assert!(!p.exists(), "policy written before the solve ended");
    let t = Instant::now();
    let kill = Command::new("kill")
        .arg("-INT")
        .arg(child.id().to_string())
        .status()
        .unwrap();
    assert!(kill.success());
    // While it winds down, the output either does not exist or parses.
    let mut polls = 0;
    let out = loop {
        if let Some(_status) = child.try_wait().unwrap() {
            break child.wait_with_output().unwrap();
        }
        if p.exists() {
            PolicyFile::read(&p).expect("no half-written policy file");
        }
        polls += 1;
        assert!(
            t.elapsed() < Duration::from_secs(20),
            "no exit 20 s after SIGINT"
        );
        std::thread::sleep(Duration::from_millis(5));
    };
    println!(
        "SIGINT: exited {:.2}s after the signal ({polls} polls)",
        t.elapsed().as_secs_f64()
    );
    assert_success("solve after SIGINT", &out);
    check_stopped(&p, "interrupted");
    assert_no_temp_files(&dir);
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn policy_show_refuses_corrupted_files() {
    let dir = temp_dir("corrupt");
    // RON text (by the extension), to corrupt it by editing.
    let p = dir.join("p.ron");
    let model = common::project_model("machine.spudd");
    assert_success(
        "solve",
        &sperseus(&[&"solve", &model, &"-o", &p, &"--quiet"]),
    );
    let good = std::fs::read_to_string(&p).unwrap();
    let bad = dir.join("bad.policy");
    for (what, text_) in [
        ("truncated", good[..good.len() / 2].to_string()),
        (
            "wrong format",
            good.replace("\"sperseus-policy\"", "\"other\""),
        ),
        ("wrong version", good.replace("version: 1,", "version: 9,")),
        ("empty", String::new()),
    ] {
        std::fs::write(&bad, &text_).unwrap();
        let out = sperseus(&[&"policy", &"show", &bad]);
        assert_eq!(out.status.code(), Some(2), "{what}: {:?}", out.status);
        let err = text(&out.stderr);
        assert!(
            err.contains("not a valid sperseus policy file"),
            "{what}: {err}"
        );
        assert!(out.stdout.is_empty(), "{what}: nothing shown");
    }
    let out = sperseus(&[&"policy", &"show", &dir.join("missing.policy")]);
    assert_eq!(out.status.code(), Some(2));
    let _ = std::fs::remove_dir_all(&dir);
}

/// Regression: a policy file whose step refers to a diagram that the table does
/// not hold must be reported as corrupted by `policy show`, not panic.
#[test]
fn policy_show_bad_step_index_does_not_panic() {
    let dir = temp_dir("badindex");
    let p = dir.join("p.ron");
    let model = common::project_model("machine.spudd");
    assert_success(
        "solve",
        &sperseus(&[&"solve", &model, &"-o", &p, &"--quiet"]),
    );
    let good = std::fs::read_to_string(&p).unwrap();
    let needle = "(value: 0, policy: 1)";
    assert!(good.contains(needle));
    std::fs::write(&p, good.replace(needle, "(value: 7, policy: 1)")).unwrap();
    let out = sperseus(&[&"policy", &"show", &p]);
    assert_ne!(
        out.status.code(),
        Some(101),
        "panicked: {}",
        text(&out.stderr)
    );
    assert!(!out.status.success());
    let _ = std::fs::remove_dir_all(&dir);
}

/// `solve -o x.policy` writes compressed binary, `.ron` or `--format ron`
/// text; `policy convert` goes between them without loss (RON -> zst -> RON
/// gives the same bytes); `policy show` and `simulate` read either; a
/// truncated binary file is a clear error.
#[test]
fn policy_formats_and_convert() {
    let dir = temp_dir("formats");
    let model = common::project_model("tiger.sp");
    let solve = |out: &Path, extra: &[&str]| {
        let mut args: Vec<&dyn AsRef<std::ffi::OsStr>> = vec![
            &"solve",
            &model,
            &"-o",
            &out,
            &"--quiet",
            &"--iterations",
            &"20",
        ];
        for a in extra {
            args.push(a);
        }
        assert_success("solve", &sperseus(&args));
    };
    let zst = dir.join("t.policy");
    let ron = dir.join("t.ron");
    let forced = dir.join("forced.policy");
    solve(&zst, &[]);
    solve(&ron, &[]);
    solve(&forced, &["--format", "ron"]);
    let magic = sperseus::policy::binary::MAGIC;
    assert!(
        std::fs::read(&zst).unwrap().starts_with(magic),
        "binary by default"
    );
    let text_ = std::fs::read_to_string(&ron).unwrap();
    assert!(text_.starts_with("(\n format: \"sperseus-policy\""));
    assert_eq!(std::fs::read_to_string(&forced).unwrap(), text_);
    // The same solve, either encoding: the same policy.
    assert_eq!(
        PolicyFile::read(&zst).unwrap(),
        PolicyFile::read(&ron).unwrap()
    );
    // RON -> bin -> zst -> RON.
    let bin = dir.join("c.bin");
    let zst2 = dir.join("c.zst");
    let back = dir.join("back.ron");
    assert_success("convert", &sperseus(&[&"policy", &"convert", &ron, &bin]));
    assert_success("convert", &sperseus(&[&"policy", &"convert", &bin, &zst2]));
    assert_success("convert", &sperseus(&[&"policy", &"convert", &zst2, &back]));
    assert_eq!(std::fs::read_to_string(&back).unwrap(), text_);
    assert_eq!(std::fs::read(&zst2).unwrap(), std::fs::read(&zst).unwrap());
    let forced_ron = dir.join("forced-ron.zst");
    assert_success(
        "convert --format",
        &sperseus(&[
            &"policy",
            &"convert",
            &zst,
            &forced_ron,
            &"--format",
            &"ron",
        ]),
    );
    assert_eq!(std::fs::read_to_string(&forced_ron).unwrap(), text_);
    let out = sperseus(&[&"policy", &"convert", &zst, &back, &"--format", &"xml"]);
    assert_eq!(out.status.code(), Some(2), "unknown format");
    assert!(
        text(&out.stderr).contains("ron, bin or zst"),
        "{}",
        text(&out.stderr)
    );
    // show and simulate read both, with the same output.
    let show = |p: &Path| text(&sperseus(&[&"policy", &"show", &p]).stdout);
    assert_eq!(show(&zst), show(&ron));
    assert!(show(&zst).contains("POMDP policy"));
    let sim = |p: &Path| {
        let out = sperseus(&[
            &"simulate",
            &model,
            &p,
            &"--episodes",
            &"50",
            &"--seed",
            &"4",
            &"--json",
        ]);
        assert_success("simulate", &out);
        out.stdout
    };
    assert_eq!(sim(&zst), sim(&ron));
    // Truncated binary.
    let bytes = std::fs::read(&zst).unwrap();
    let cut = dir.join("cut.policy");
    std::fs::write(&cut, &bytes[..bytes.len() - 3]).unwrap();
    let out = sperseus(&[&"policy", &"show", &cut]);
    assert_eq!(out.status.code(), Some(2));
    let err = text(&out.stderr);
    assert!(err.contains("not a valid sperseus policy file"), "{err}");
    assert!(out.stdout.is_empty());
    assert_no_temp_files(&dir);
    let _ = std::fs::remove_dir_all(&dir);
}
