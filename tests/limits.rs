//! Limits that hold: `solve --max-memory` stops a solve cleanly (a valid
//! policy, the memory-limit reason), its byte counts parse in human forms and
//! bad ones are clap errors; `simulate` and `run` honour Ctrl-C (SIGINT to a
//! child process) and a library stop flag.

mod common;

use common::{sperseus, text};

use std::io::Write;
use std::path::{Path, PathBuf};
use std::process::{Command, Output, Stdio};
use std::time::{Duration, Instant};

use sperseus::policy::PolicyFile;

const BIN: &str = env!("CARGO_BIN_EXE_sperseus");

fn temp_dir(test: &str) -> PathBuf {
    common::temp_dir("limits", test)
}

/// Solves `model` with `--max-memory cap` (and a time limit as a safety net),
/// checks the report and the policy and returns the report.
fn solve_capped(dir: &Path, model: &Path, cap: &str, time_limit: &str) -> serde_json::Value {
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
        &"--quiet",
        &"--max-memory",
        &cap,
        &"--time-limit",
        &time_limit,
    ]);
    assert!(
        out.status.success(),
        "solve --max-memory {cap}: {:?}\n{}",
        out.status,
        text(&out.stderr)
    );
    println!(
        "{} --max-memory {cap}: {:.2}s",
        model.display(),
        t.elapsed().as_secs_f64()
    );
    let report: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&r).unwrap()).unwrap();
    assert_eq!(report["stop_reason"], "memory limit reached", "{report}");
    assert_eq!(report["converged"], false);
    let f = PolicyFile::read(&p).expect("a valid policy file");
    assert!(!f.solver.converged);
    assert_eq!(f.solver.stop_reason, "memory limit reached");
    assert!(
        f.solver.options.iter().any(|(k, _)| k == "max_memory"),
        "{:?}",
        f.solver.options
    );
    // The file is usable: simulate runs it.
    let sim = sperseus(&[
        &"simulate",
        &model,
        &p,
        &"--episodes",
        &"3",
        &"--steps",
        &"5",
        &"--json",
    ]);
    assert!(sim.status.success(), "{}", text(&sim.stderr));
    report
}

#[test]
fn a_cap_below_the_process_size_stops_at_once_with_a_valid_policy() {
    // Any process is larger than 1 MiB: the first check stops the solve.
    let dir = temp_dir("tiny-cap");
    for m in ["tiger.sp", "courier.spudd"] {
        let report = solve_capped(&dir, &common::project_model(m), "1M", "60");
        assert!(report["seconds"].as_f64().unwrap() < 20.0, "{report}");
    }
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_cap_stops_solves_that_would_exceed_it() {
    let Some(corpus) = common::corpus() else {
        return;
    };
    let dir = temp_dir("cap");
    // skill_teaching_3 (MDP): about 185 MB and 11 s unlimited; sysadmin_1
    // (finite-horizon POMDP) grows past 60 MB in its first seconds.
    for (m, cap) in [
        ("ippc2011/mdp/skill_teaching_inst_mdp__3.spudd", "40M"),
        ("ippc2011/pomdp/sysadmin_inst_pomdp__1.sperseus", "60M"),
    ] {
        let report = solve_capped(&dir, &corpus.join(m), cap, "120");
        assert!(
            report["seconds"].as_f64().unwrap() < 60.0,
            "{m}: stopped by memory, not by time: {report}"
        );
    }
    let _ = std::fs::remove_dir_all(&dir);
}

/// A node limit that the QMDP phase reaches (and, on sysadmin_1, the prefix
/// bound's backups after it) stops the solve with a policy: before, the diagrams
/// that phase left filled the manager, and the solve failed with "node limit
/// reached" and wrote nothing (teresa at 500 nodes, sysadmin_1 at 1M and 200k
/// nodes).
#[test]
fn a_node_limit_reached_early_stops_with_a_valid_policy() {
    let dir = temp_dir("node-limit");
    let mut cases = vec![
        (common::project_model("teresa.sp"), "500", "12"),
        (common::project_model("robot-therapist.sp"), "200", "12"),
    ];
    match common::corpus() {
        Some(c) => {
            let m = c.join("ippc2011/pomdp/sysadmin_inst_pomdp__1.sperseus");
            cases.push((m.clone(), "200000", "40"));
            cases.push((m, "1000000", "40"));
        }
        None => println!("sysadmin_1 skipped: ../shared/models is absent"),
    }
    for (m, nodes, horizon) in cases {
        let p = dir.join("p.policy");
        let r = dir.join("r.json");
        let out = sperseus(&[
            &"solve",
            &m,
            &"-o",
            &p,
            &"--report",
            &r,
            &"--quiet",
            &"--iterations",
            &"0",
            &"--horizon",
            &horizon,
            &"--max-nodes",
            &nodes,
        ]);
        assert!(
            out.status.success(),
            "{} --max-nodes {nodes}: {}",
            m.display(),
            text(&out.stderr)
        );
        let report: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(&r).unwrap()).unwrap();
        assert_eq!(report["stop_reason"], "node limit reached", "{report}");
        assert!(report["initial_value"].as_f64().unwrap().is_finite());
        let f = PolicyFile::read(&p).expect("a valid policy file");
        assert_eq!(f.solver.stop_reason, "node limit reached");
        let sim = sperseus(&[
            &"simulate",
            &m,
            &p,
            &"--episodes",
            &"2",
            &"--steps",
            &"5",
            &"--json",
        ]);
        assert!(sim.status.success(), "{}", text(&sim.stderr));
        let _ = std::fs::remove_file(&p);
        let _ = std::fs::remove_file(&r);
    }
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn max_memory_accepts_human_forms_and_rejects_others() {
    let dir = temp_dir("forms");
    let p = dir.join("p.policy");
    // (form, bytes); 100 KiB is less than any process: it stops at once.
    for (good, bytes) in [
        ("4G", 4u64 << 30),
        ("512M", 512 << 20),
        ("100K", 100 << 10),
        ("1000000000", 1_000_000_000),
        ("2GiB", 2 << 30),
        ("1.5g", 3 << 29),
    ] {
        let out = sperseus(&[
            &"solve",
            &common::project_model("tiger.sp"),
            &"-o",
            &p,
            &"--quiet",
            &"--iterations",
            &"2",
            &"--max-memory",
            &good,
        ]);
        assert!(out.status.success(), "{good}: {}", text(&out.stderr));
        let f = PolicyFile::read(&p).unwrap();
        assert!(
            f.solver
                .options
                .contains(&("max_memory".to_string(), bytes.to_string())),
            "{good}: {:?}",
            f.solver.options
        );
        assert_eq!(
            f.solver.stop_reason == "memory limit reached",
            bytes < 1 << 20,
            "{good}: {}",
            f.solver.stop_reason
        );
    }
    for bad in ["4X", "-1G", "0", "G", "lots", "1e400"] {
        let out = sperseus(&[
            &"solve",
            &common::project_model("tiger.sp"),
            &"-o",
            &p,
            &format!("--max-memory={bad}"),
        ]);
        assert_eq!(out.status.code(), Some(2), "{bad}: {:?}", out.status);
        let err = text(&out.stderr);
        assert!(
            err.contains("invalid value") && err.contains("--max-memory"),
            "{bad}: {err}"
        );
    }
    let _ = std::fs::remove_dir_all(&dir);
}

/// Sends SIGINT to a child.
fn interrupt(child: &std::process::Child) {
    let kill = Command::new("kill")
        .arg("-INT")
        .arg(child.id().to_string())
        .status()
        .unwrap();
    assert!(kill.success());
}

/// Waits for a child to exit, at most `secs` seconds.
fn wait_for(mut child: std::process::Child, secs: u64) -> Output {
    let t = Instant::now();
    loop {
        if child.try_wait().unwrap().is_some() {
            return child.wait_with_output().unwrap();
        }
        if t.elapsed() > Duration::from_secs(secs) {
            let _ = child.kill();
            panic!("no exit {secs} s after SIGINT");
        }
        std::thread::sleep(Duration::from_millis(10));
    }
}

/// A tiger policy, solved once per test.
fn tiger_policy(dir: &Path) -> PathBuf {
    let p = dir.join("tiger.policy");
    let out = sperseus(&[
        &"solve",
        &common::project_model("tiger.sp"),
        &"-o",
        &p,
        &"--quiet",
        &"--iterations",
        &"20",
    ]);
    assert!(out.status.success(), "{}", text(&out.stderr));
    p
}

#[test]
fn sigint_stops_simulate_with_the_episodes_so_far() {
    let dir = temp_dir("sim-sigint");
    let p = tiger_policy(&dir);
    // 10^9 episodes of 100 steps never end by themselves.
    let child = Command::new(BIN)
        .arg("simulate")
        .arg(common::project_model("tiger.sp"))
        .arg(&p)
        .args(["--episodes", "1000000000", "--steps", "100", "--json"])
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    std::thread::sleep(Duration::from_millis(1500));
    interrupt(&child);
    let out = wait_for(child, 20);
    assert_eq!(
        out.status.code(),
        Some(130),
        "exit code after SIGINT; stderr: {}",
        text(&out.stderr)
    );
    let j: serde_json::Value = serde_json::from_str(text(&out.stdout).trim())
        .unwrap_or_else(|e| panic!("{e}: {}", text(&out.stdout)));
    assert_eq!(j["interrupted"], true, "{j}");
    assert_eq!(j["episodes_requested"], 1_000_000_000u64, "{j}");
    let n = j["episodes"].as_u64().unwrap();
    assert!((1..1_000_000_000).contains(&n), "{j}");
    assert!(j["mean_discounted"].is_number(), "{j}");
    let steps: u64 = j["action_counts"]
        .as_object()
        .unwrap()
        .values()
        .map(|c| c.as_u64().unwrap())
        .sum();
    assert_eq!(steps, n * 100, "only whole episodes are counted: {j}");
    println!("simulate stopped after {n} episodes");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn sigint_stops_simulate_text_output_says_how_many() {
    let dir = temp_dir("sim-sigint-text");
    let p = tiger_policy(&dir);
    let child = Command::new(BIN)
        .arg("simulate")
        .arg(common::project_model("tiger.sp"))
        .arg(&p)
        .args(["--episodes", "1000000000", "--steps", "100"])
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    std::thread::sleep(Duration::from_millis(1500));
    interrupt(&child);
    let out = wait_for(child, 20);
    assert_eq!(out.status.code(), Some(130));
    let stdout = text(&out.stdout);
    assert!(
        stdout.contains("of 1000000000 episodes of 100 steps"),
        "{stdout}"
    );
    assert!(
        text(&out.stderr).contains("interrupted"),
        "{}",
        text(&out.stderr)
    );
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn sigint_ends_run_cleanly() {
    let dir = temp_dir("run-sigint");
    let p = tiger_policy(&dir);
    let mut child = Command::new(BIN)
        .arg("run")
        .arg(common::project_model("tiger.sp"))
        .arg(&p)
        .arg("--json")
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    // One command answered, then the loop waits for input (stdin stays open).
    let mut stdin = child.stdin.take().unwrap();
    writeln!(stdin, r#"{{"cmd":"reset"}}"#).unwrap();
    stdin.flush().unwrap();
    std::thread::sleep(Duration::from_millis(1000));
    interrupt(&child);
    let out = wait_for(child, 20);
    drop(stdin);
    assert_eq!(
        out.status.code(),
        Some(130),
        "stderr: {}",
        text(&out.stderr)
    );
    let lines: Vec<&str> = std::str::from_utf8(&out.stdout).unwrap().lines().collect();
    assert_eq!(lines.len(), 1, "{lines:?}");
    let j: serde_json::Value = serde_json::from_str(lines[0]).unwrap();
    assert!(j["action"].is_string(), "{j}");
    assert!(
        text(&out.stderr).contains("interrupted"),
        "{}",
        text(&out.stderr)
    );
    let _ = std::fs::remove_dir_all(&dir);
}

/// A controller of the tiger policy solved into `dir`.
fn tiger_controller(dir: &Path) -> sperseus::run::controller::Controller {
    let p = PolicyFile::read(&tiger_policy(dir)).unwrap();
    let m = sperseus::Model::load(&common::project_model("tiger.sp")).unwrap();
    sperseus::run::controller::Controller::new(m, &p).unwrap()
}

#[test]
fn a_stop_flag_ends_a_simulation_after_whole_episodes() {
    use sperseus::run::simulate::{simulate, simulate_hooked, SimHooks, SimOptions};
    let dir = temp_dir("sim-flag");
    let mut c = tiger_controller(&dir);
    let opts = SimOptions {
        episodes: 1000,
        steps: 20,
        seed: 7,
    };
    let stop = sperseus::solve::StopFlag::new();
    let asker = stop.clone();
    let mut seen = Vec::new();
    let mut on_episode = |done: u64, ret: f64| {
        seen.push(ret);
        if done == 5 {
            asker.stop();
        }
    };
    let r = simulate_hooked(
        &mut c,
        &opts,
        None,
        None,
        SimHooks {
            stop: Some(&stop),
            on_episode: Some(&mut on_episode),
            share: None,
        },
    )
    .unwrap();
    assert!(r.interrupted);
    assert_eq!((r.episodes, r.requested), (5, 1000));
    assert_eq!(r.discounted.len(), 5);
    assert_eq!(r.discounted, seen);
    assert_eq!(r.action_counts.iter().sum::<u64>(), 5 * 20);
    let j = r.to_json(c.model());
    assert_eq!(j["interrupted"], true);
    assert_eq!(j["episodes_requested"], 1000);
    assert!(r
        .to_text(c.model())
        .starts_with("interrupted: 5 of 1000 episodes"));
    // The same episodes as an uninterrupted run of 5 (same seeds).
    let full = simulate(
        &mut c,
        &SimOptions {
            episodes: 5,
            ..opts
        },
        None,
    )
    .unwrap();
    assert!(!full.interrupted);
    assert_eq!(full.discounted, r.discounted);
    assert!(full.to_json(c.model()).get("interrupted").is_none());
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn an_interrupt_ends_the_run_loop() {
    use sperseus::run::session::{serve_until, Interrupt, Protocol};
    let dir = temp_dir("run-flag");
    let c = tiger_controller(&dir);
    let input = "{\"cmd\":\"reset\"}\n{\"cmd\":\"belief\"}\n";
    // Not requested: both lines answered.
    let mut out = Vec::new();
    let (c, stopped) = serve_until(
        c,
        input.as_bytes(),
        &mut out,
        Protocol::Json,
        "",
        &Interrupt::new(),
    )
    .unwrap();
    assert!(!stopped);
    assert_eq!(text(&out).lines().count(), 2, "{}", text(&out));
    // Requested (while waiting for input, as the handler sees it): no line is read.
    let interrupt = Interrupt::new();
    assert!(!interrupt.request(), "the loop is not reading yet");
    let mut out = Vec::new();
    let (c, stopped) = serve_until(
        c,
        input.as_bytes(),
        &mut out,
        Protocol::Json,
        "",
        &interrupt,
    )
    .unwrap();
    assert!(stopped);
    assert!(out.is_empty(), "{}", text(&out));
    // The controller is usable afterwards (its interrupt is cleared).
    let mut out = Vec::new();
    let (_, stopped) = serve_until(
        c,
        input.as_bytes(),
        &mut out,
        Protocol::Json,
        "",
        &Interrupt::new(),
    )
    .unwrap();
    assert!(!stopped);
    assert_eq!(text(&out).lines().count(), 2);
    let _ = std::fs::remove_dir_all(&dir);
}
