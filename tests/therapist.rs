//! The robot therapist (issue 15): the POMDP-IR model loads and solves, its
//! policy is snapshotted, and over seeded runs of the four scripted patients
//! (spudd_models/therapist/A-D.ron) the robot behaves as the paper describes.
//! Averages are asserted with their 95% confidence intervals as margins.

mod common;

use std::path::PathBuf;
use std::process::Command;

use sperseus::policy::PolicyFile;
use sperseus::run::controller::Controller;
use sperseus::run::scenario::{RunStats, Scenario, ScenarioSource, Scripted};
use sperseus::run::simulate::{simulate_with, SimOptions, TraceStep};
use sperseus::Model;

const BIN: &str = env!("CARGO_BIN_EXE_sperseus");

/// The solve the README documents.
const SOLVE: [&str; 2] = ["--episode-length", "15"];

fn tmp(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("sperseus-therapist-{}", std::process::id()));
    std::fs::create_dir_all(&d).unwrap();
    d.join(name)
}

fn model_path() -> PathBuf {
    common::project_model("robot-therapist.sp")
}

fn scenario_path(name: &str) -> PathBuf {
    common::project_model("therapist").join(format!("{name}.ron"))
}

/// Solves the therapist once per test binary run (cached by path).
fn policy() -> PathBuf {
    static ONCE: std::sync::OnceLock<PathBuf> = std::sync::OnceLock::new();
    ONCE.get_or_init(|| {
        let p = tmp("therapist.policy");
        let r = tmp("therapist.json");
        let o = Command::new(BIN)
            .arg("solve")
            .arg(model_path())
            .arg("-o")
            .arg(&p)
            .arg("--report")
            .arg(&r)
            .arg("--quiet")
            .args(SOLVE)
            .output()
            .unwrap();
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        p
    })
    .clone()
}

/// Every step of `episodes` seeded runs of a scenario, and their counts.
fn run(name: &str, episodes: u64, seed: u64) -> (Vec<TraceStep>, RunStats, Model) {
    let model = Model::load(&model_path()).unwrap();
    let file = PolicyFile::read(&policy()).unwrap();
    let (sc, src) = Scenario::load(&scenario_path(name)).unwrap_or_else(|d| panic!("{d}"));
    let mut script = Scripted::new(&sc, &src, &model, None).unwrap_or_else(|d| panic!("{d}"));
    let end: Vec<usize> = sc
        .end
        .iter()
        .map(|a| model.action_index(a).unwrap())
        .collect();
    let mut stats = RunStats::new(&model, script.detect.clone(), script.groups.clone(), end);
    let mut ctrl = Controller::new(model, &file).unwrap();
    let opts = SimOptions {
        episodes,
        steps: script.steps,
        seed,
    };
    let mut steps = Vec::new();
    let mut sink = |_: &Model, st: &TraceStep| {
        stats.record(st);
        steps.push(st.clone());
        Ok(())
    };
    simulate_with(&mut ctrl, &opts, Some(&mut script), Some(&mut sink)).unwrap();
    stats.finish();
    (steps, stats, ctrl.into_model())
}

fn index(names: &[String], x: &str) -> usize {
    names.iter().position(|n| n == x).unwrap()
}

#[test]
fn the_model_loads_and_solves_with_default_options() {
    let mut m = Model::load(&model_path()).unwrap_or_else(|d| panic!("{}", d.render()));
    let info = sperseus::info::Info::of(&mut m).unwrap();
    assert_eq!(info.kind, "POMDP-IR");
    assert_eq!(info.states, 8);
    assert_eq!(info.joint_observations, 6);
    let names: Vec<_> = info.actions.iter().map(|a| a.name.as_str()).collect();
    assert_eq!(
        names,
        ["Nurture", "Challenge", "QueryPatient", "EndTherapy", "None"]
    );
    assert_eq!(info.ir_factors.len(), 1);
    assert_eq!(
        info.ir_factors[0].values,
        ["CommitTired", "CommitEnergized", "Null"]
    );
    assert_eq!(info.discount, 0.9);
    assert!(info.warnings.is_empty(), "{:?}", info.warnings);
    // beta = r_incorrect / (r_correct + r_incorrect) = 0.75 for both commits.
    let fat = index(
        &m.state_vars
            .iter()
            .map(|v| v.name.clone())
            .collect::<Vec<_>>(),
        "Fat",
    );
    let mut assign = vec![0usize; m.mgr.var_count()];
    let f = &m.ir_factors[0];
    for (k, right) in [(0usize, 0usize), (1, 1)] {
        assign[m.state_vars[fat].var.index()] = right;
        let rc = m.mgr.eval(f.rewards[k], &assign).unwrap();
        assign[m.state_vars[fat].var.index()] = 1 - right;
        let ri = -m.mgr.eval(f.rewards[k], &assign).unwrap();
        assert!(
            (ri / (rc + ri) - 0.75).abs() < 1e-12,
            "beta of {}",
            f.values[k]
        );
    }
    // The default solve.
    let p = tmp("default.policy");
    let r = tmp("default.json");
    let o = Command::new(BIN)
        .arg("solve")
        .arg(model_path())
        .arg("-o")
        .arg(&p)
        .arg("--report")
        .arg(&r)
        .arg("--quiet")
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let rep: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&r).unwrap()).unwrap();
    let secs = rep["seconds"].as_f64().unwrap();
    // Measured, not asserted (a shared machine's wall time is noise): about
    // 0.2 s on a quiet one.
    println!("default solve: {secs:.2}s, V(b0) {}", rep["initial_value"]);
    // The report's series ends at the reported value.
    let series = rep["series"].as_array().unwrap();
    assert_eq!(series.len() as u64, rep["iterations"].as_u64().unwrap());
    let last = series.last().unwrap()["initial_value"].as_f64().unwrap();
    assert!(last <= rep["initial_value"].as_f64().unwrap() + 1e-9);
}

#[test]
fn snapshot_therapist_policy() {
    let mut f = PolicyFile::read(&policy()).unwrap();
    f.model.file = "robot-therapist.sp".into();
    insta::assert_snapshot!("therapist_policy", f.to_ron());
}

/// Per-step rules, over all four patients: commits only above beta, no
/// EndTherapy while b(Energized) > 0.75, and the therapy style.
#[test]
fn commits_end_therapy_and_style_follow_the_beliefs() {
    for (name, extrovert) in [("A", true), ("B", true), ("C", false), ("D", false)] {
        let (steps, _, m) = run(name, 200, 11);
        let acts: Vec<String> = m.actions.iter().map(|a| a.name.clone()).collect();
        let ir = &m.ir_factors[0].values;
        let (tired, energized) = (0usize, 1usize);
        let fat = 2usize;
        assert_eq!(m.state_vars[fat].name, "Fat");
        let (mut style_right, mut motivating) = (0u64, 0u64);
        for st in &steps {
            let b = &st.marginals[fat];
            match ir[st.ir[0]].as_str() {
                "CommitTired" => assert!(b[tired] > 0.75, "{name}: {st:?}"),
                "CommitEnergized" => assert!(b[energized] > 0.75, "{name}: {st:?}"),
                _ => assert!(b[tired] <= 0.75 + 1e-9 && b[energized] <= 0.75 + 1e-9),
            }
            if acts[st.action] == "EndTherapy" {
                assert!(b[energized] <= 0.75, "{name}: EndTherapy at {st:?}");
            }
            let a = acts[st.action].as_str();
            if (a == "Nurture" || a == "Challenge") && (!extrovert || b[energized] > 0.75) {
                motivating += 1;
                let want = if extrovert { "Challenge" } else { "Nurture" };
                style_right += u64::from(a == want);
            }
        }
        let share = style_right as f64 / motivating as f64;
        println!("{name}: {style_right} of {motivating} motivation actions in the right style");
        assert!(
            motivating >= 100,
            "{name}: only {motivating} motivation actions"
        );
        assert!(
            share >= 0.9,
            "{name}: right style in {share:.2} of motivations"
        );
    }
}

/// The fatigue switch is detected (b(Tired) > 0.8) within 4 steps on average
/// in every scenario, the therapy ends within 3 steps of the detection on
/// average, and unfit patients get more motivation than athletic ones.
#[test]
fn detection_ending_and_motivation_over_the_four_patients() {
    let mut motivation = Vec::new();
    for name in ["A", "B", "C", "D"] {
        let (_, stats, _) = run(name, 300, 5);
        let (detect, act) = stats.latencies(0);
        let switched = stats
            .detections
            .iter()
            .filter(|e| e[0].switch.is_some())
            .count();
        let (dm, _, dh) = sperseus::run::simulate::mean_ci(&detect);
        let (am, _, ah) = sperseus::run::simulate::mean_ci(&act);
        let mot = stats.mean_count(&[0, 1]);
        let q = stats.mean_count(&[2]);
        let len = sperseus::run::simulate::mean_ci(
            &stats.lengths.iter().map(|&x| x as f64).collect::<Vec<_>>(),
        );
        println!(
            "{name}: motivation {:.2} ± {:.2}, query {:.2} ± {:.2}, detected {}/{switched} after \
             {dm:.2} ± {dh:.2} steps, EndTherapy {am:.2} ± {ah:.2} steps later, {:.2} steps",
            mot.0,
            mot.1,
            q.0,
            q.1,
            detect.len(),
            len.0
        );
        assert!(switched >= 290, "{name}: {switched} switches");
        assert!(detect.len() as f64 >= 0.95 * switched as f64, "{name}");
        assert!(dm + dh < 4.0, "{name}: detection after {dm} ± {dh} steps");
        assert!(act.len() as f64 >= 0.95 * detect.len() as f64, "{name}");
        assert!(
            am + ah < 3.0,
            "{name}: EndTherapy {am} ± {ah} steps after detection"
        );
        // Every episode ends on EndTherapy.
        assert!(stats.ended.iter().all(|&e| e), "{name}");
        motivation.push(mot);
    }
    let more =
        |unfit: (f64, f64), athletic: (f64, f64)| unfit.0 - athletic.0 > unfit.1 + athletic.1;
    assert!(more(motivation[1], motivation[0]), "B > A: {motivation:?}");
    assert!(more(motivation[3], motivation[2]), "D > C: {motivation:?}");
}

/// The same seed gives the same run; the command line prints the counts.
#[test]
fn scenario_runs_are_reproducible_and_the_cli_reports_them() {
    let a = run("B", 20, 3).1;
    let b = run("B", 20, 3).1;
    assert_eq!(a.actions, b.actions);
    assert_eq!(a.detections, b.detections);
    let sim = |extra: &[&str]| {
        let o = Command::new(BIN)
            .arg("simulate")
            .arg(model_path())
            .arg(policy())
            .arg("--scenario")
            .arg(scenario_path("A"))
            .args(["--episodes", "50", "--seed", "2", "--json"])
            .args(extra)
            .output()
            .unwrap();
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        serde_json::from_slice::<serde_json::Value>(&o.stdout).unwrap()
    };
    let j = sim(&[]);
    assert_eq!(j, sim(&[]));
    let per = &j["per_episode"];
    assert_eq!(per["episodes"], 50);
    assert_eq!(per["ended"], 50);
    for k in ["Nurture", "Challenge", "QueryPatient", "EndTherapy", "None"] {
        assert!(per["actions"][k]["mean"].is_number(), "{per}");
    }
    assert_eq!(per["actions"]["EndTherapy"]["mean"], 1.0);
    assert!(per["groups"]["motivation"]["ci95"].is_number());
    assert!(per["ir"]["AFat"]["CommitTired"]["mean"].is_number());
    let d = &per["detect"][0];
    assert_eq!(d["var"], "Fat");
    assert_eq!(d["then"], "EndTherapy");
    assert!(d["steps_to_detect"]["mean"].as_f64().unwrap() < 4.0);
    // --detect adds a watch.
    let j = sim(&["--detect", "Exer=Incorrect:0.9"]);
    assert_eq!(j["per_episode"]["detect"].as_array().unwrap().len(), 2);
}

fn src(file: &str, text: &str) -> ScenarioSource {
    ScenarioSource::new(file, text.to_string(), file.ends_with(".json"))
}

#[test]
fn scenario_files_round_trip() {
    for name in ["A", "B", "C", "D"] {
        let (s, _) = Scenario::load(&scenario_path(name)).unwrap_or_else(|d| panic!("{d}"));
        assert_eq!(s.end, ["EndTherapy"]);
        assert_eq!(
            s.known["Pers"],
            if name < "C" {
                "Extroverted"
            } else {
                "Introverted"
            }
        );
        let ron = s.to_ron();
        assert_eq!(src("x.ron", &ron).parse().unwrap(), s, "{ron}");
        let json = s.to_json();
        assert_eq!(src("x.json", &json).parse().unwrap(), s, "{json}");
        let m = Model::load(&model_path()).unwrap();
        let sc = Scripted::new(&s, &src("x.ron", &ron), &m, None).unwrap();
        assert_eq!(sc.steps, 40);
    }
}

/// Bad scenario files are positioned errors (rendered with the line and a caret).
#[test]
fn bad_scenario_files_are_positioned_errors() {
    let m = Model::load(&model_path()).unwrap();
    let cases: &[(&str, &str, &str)] = &[
        (
            "unknown_variable",
            "bad.ron",
            "(\n    known: {\"Pers\": \"Extroverted\"},\n    script: [(var: \"Fatigue\", hold: \"Tired\")],\n)\n",
        ),
        (
            "unknown_value",
            "bad.ron",
            "(\n    script: [\n        (var: \"Fat\", hold: \"Sleepy\", from: 3),\n    ],\n)\n",
        ),
        (
            "step_out_of_range",
            "bad.ron",
            "(\n    script: [(var: \"Fat\", hold: \"Tired\", from: 50)],\n    steps: 40,\n)\n",
        ),
        (
            "until_before_from",
            "bad.json",
            "{\n  \"script\": [{\"var\": \"Fat\", \"hold\": \"Tired\", \"from\": 5, \"until\": 2}]\n}\n",
        ),
        (
            "overlapping_entries",
            "bad.ron",
            "(script: [\n  (var: \"Fat\", hold: \"Energized\", until: 10),\n  (var: \"Fat\", hold: \"Tired\", from: 8),\n])\n",
        ),
        (
            "unknown_action",
            "bad.ron",
            "(\n    end: [\"EndTherapy\", \"Stop\"],\n)\n",
        ),
        (
            "probabilities_not_summing_to_one",
            "bad.ron",
            "(script: [(var: \"Exer\", transition: [\n    (probs: {\"Correct\": 0.5, \"Incorrect\": 0.6}),\n])])\n",
        ),
        (
            "unknown_known_variable",
            "bad.json",
            "{\"known\": {\"Personality\": \"Introverted\"}}",
        ),
        (
            "ron_syntax",
            "bad.ron",
            "(\n    known: {\"Pers\": \"Extroverted\"}\n    end: [\"EndTherapy\"],\n)\n",
        ),
        (
            "json_syntax",
            "bad.json",
            "{\n  \"end\": [\"EndTherapy\",]\n}\n",
        ),
        (
            "unknown_field",
            "bad.ron",
            "(\n    knwon: {\"Pers\": \"Extroverted\"},\n)\n",
        ),
        (
            "hold_and_transition",
            "bad.ron",
            "(script: [(var: \"Fat\")])\n",
        ),
    ];
    for (name, file, text) in cases {
        let s = src(file, text);
        let d = s
            .parse()
            .and_then(|sc| Scripted::new(&sc, &s, &m, None).map(|_| ()))
            .expect_err(name);
        let r = d.render();
        assert!(r.contains(&format!("--> {file}:")), "{name}: {r}");
        assert!(r.contains('^'), "{name}: {r}");
        insta::assert_snapshot!(format!("scenario_error_{name}"), r);
    }
}

/// A step limit of 0 given with a scenario (as `--steps 0` would) is an
/// error, not an underflow, whether or not the scenario scripts a step range;
/// the command line refuses `--steps 0` itself.
#[test]
fn a_zero_step_limit_is_refused() {
    let m = Model::load(&common::project_model("robot-therapist.sp")).unwrap();
    for text in [
        "()",
        "(script: [(var: \"Fat\", hold: \"Tired\", from: 0, until: 3)])",
    ] {
        let s = src("zero.ron", text);
        let d = Scripted::new(&s.parse().unwrap(), &s, &m, Some(0))
            .map(|_| ())
            .expect_err(text);
        assert!(d.render().contains("0 steps"), "{}", d.render());
    }
    let o = Command::new(BIN)
        .args(["simulate", "x.sp", "x.policy", "--steps", "0"])
        .output()
        .unwrap();
    assert_eq!(o.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&o.stderr).contains("--steps"));
}

/// A scenario on a model without information rewards (tiger) and on an MDP.
#[test]
fn scenarios_work_on_plain_pomdps_and_mdps() {
    // Tiger: the tiger is always behind the left door (even after a door is
    // opened, which resets it in the model); the run ends when a door opens.
    let tiger = common::project_model("tiger.sp");
    let pol = tmp("tiger.policy");
    let o = Command::new(BIN)
        .arg("solve")
        .arg(&tiger)
        .arg("-o")
        .arg(&pol)
        .arg("--quiet")
        .output()
        .unwrap();
    assert!(o.status.success());
    let text = "(script: [(var: \"tiger\", hold: \"left\")], end: [\"openLeft\", \"openRight\"], \
                detect: [(var: \"tiger\", value: \"left\", threshold: 0.9)], steps: 30)";
    let m = Model::load(&tiger).unwrap();
    let s = src("tiger.ron", text);
    let mut script = Scripted::new(&s.parse().unwrap(), &s, &m, None).unwrap();
    let mut ctrl = Controller::new(m, &PolicyFile::read(&pol).unwrap()).unwrap();
    let (mut left, mut heard_left, mut listens, mut opened_right, mut episodes_ended) =
        (0u64, 0u64, 0u64, 0u64, 0u64);
    let mut sink = |m: &Model, st: &TraceStep| {
        left += u64::from(st.state[0] == 0);
        let a = m.actions[st.action].name.as_str();
        if a == "listen" {
            listens += 1;
            heard_left += u64::from(st.observation[0] == 0);
        } else {
            episodes_ended += 1;
            opened_right += u64::from(a == "openRight");
        }
        Ok(())
    };
    let opts = SimOptions {
        episodes: 300,
        steps: script.steps,
        seed: 1,
    };
    let r = simulate_with(&mut ctrl, &opts, Some(&mut script), Some(&mut sink)).unwrap();
    let total: u64 = r.action_counts.iter().sum();
    assert_eq!(left, total, "the tiger is held behind the left door");
    assert_eq!(episodes_ended, 300, "every episode ends on a door");
    let p = heard_left as f64 / listens as f64;
    println!(
        "tiger held left: heard left {p:.3} of {listens} listens, opened right {opened_right}/300"
    );
    // Observations come from the model's (0.85 accurate) ears at the held state.
    assert!((p - 0.85).abs() < 0.03, "P(hear left) = {p}");
    assert!(opened_right >= 270, "opened right {opened_right} of 300");

    // An MDP: machine.spudd with `wear` held at `broken` from step 5.
    let machine = common::project_model("machine.spudd");
    let mp = tmp("machine.policy");
    let o = Command::new(BIN)
        .arg("solve")
        .arg(&machine)
        .arg("-o")
        .arg(&mp)
        .arg("--quiet")
        .output()
        .unwrap();
    assert!(o.status.success());
    let sc = tmp("machine.json");
    std::fs::write(
        &sc,
        r#"{"script": [{"var": "wear", "hold": "broken", "from": 5}], "steps": 12}"#,
    )
    .unwrap();
    let trace = tmp("machine.jsonl");
    let o = Command::new(BIN)
        .arg("simulate")
        .arg(&machine)
        .arg(&mp)
        .arg("--scenario")
        .arg(&sc)
        .args(["--episodes", "20", "--json", "--trace"])
        .arg(&trace)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let lines = std::fs::read_to_string(&trace).unwrap();
    let mut n = 0;
    for l in lines.lines() {
        let j: serde_json::Value = serde_json::from_str(l).unwrap();
        if j["step"].as_u64().unwrap() >= 5 {
            assert_eq!(j["state"]["wear"], "broken", "{l}");
            // An MDP's belief is the (scripted) true state.
            assert_eq!(j["belief"]["wear"]["broken"], 1.0, "{l}");
        }
        n += 1;
    }
    assert_eq!(n, 20 * 12);
}

/// `plot trace` writes a well-formed SVG whose lines are the trace's beliefs,
/// and `plot convergence` one whose line has a point per iteration.
#[test]
fn plots_are_svg_whose_series_match_their_input() {
    let trace = tmp("plot.jsonl");
    let o = Command::new(BIN)
        .arg("simulate")
        .arg(model_path())
        .arg(policy())
        .arg("--scenario")
        .arg(scenario_path("D"))
        .args(["--episodes", "2", "--seed", "4", "--trace"])
        .arg(&trace)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let svg_path = tmp("plot.svg");
    let o = Command::new(BIN)
        .args(["plot", "trace"])
        .arg(&trace)
        .arg("-o")
        .arg(&svg_path)
        .args([
            "--episode",
            "1",
            "--var",
            "Fat=Tired",
            "--var",
            "Exer=Correct",
        ])
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let text = std::fs::read_to_string(&trace).unwrap();
    let steps: Vec<serde_json::Value> = text
        .lines()
        .map(|l| serde_json::from_str::<serde_json::Value>(l).unwrap())
        .filter(|j| j["episode"] == 1)
        .collect();
    let beliefs = |var: &str, val: &str| -> Vec<f64> {
        steps
            .iter()
            .map(|j| j["belief"][var][val].as_f64().unwrap())
            .collect()
    };
    let svg = std::fs::read_to_string(&svg_path).unwrap();
    let doc = roxmltree::Document::parse(&svg).expect("well-formed SVG");
    assert_eq!(doc.root_element().tag_name().name(), "svg");
    let texts: Vec<String> = doc
        .descendants()
        .filter(|n| n.has_tag_name("text"))
        .filter_map(|n| n.text().map(|t| t.trim().to_string()))
        .collect();
    for label in [
        "b(Fat=Tired)",
        "b(Exer=Correct)",
        "action",
        "AFat",
        "OExer",
        "OFat",
    ] {
        assert!(texts.iter().any(|t| t == label), "no label {label}");
    }
    // Every action of the episode is written as a mark.
    for j in &steps {
        let a = j["action"].as_str().unwrap();
        assert!(texts.iter().any(|t| t == a), "no mark {a}");
    }
    let lines = polylines(&doc);
    for (var, val) in [("Fat", "Tired"), ("Exer", "Correct")] {
        let b = beliefs(var, val);
        assert!(
            lines.iter().any(|pts| matches_series(pts, &b)),
            "no polyline with the {} beliefs of {var}={val}",
            b.len()
        );
    }
    // Convergence.
    let report = tmp("therapist.json");
    let _ = policy();
    let conv = tmp("conv.svg");
    let o = Command::new(BIN)
        .args(["plot", "convergence"])
        .arg(&report)
        .arg("-o")
        .arg(&conv)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let rep: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&report).unwrap()).unwrap();
    let v: Vec<f64> = rep["series"]
        .as_array()
        .unwrap()
        .iter()
        .map(|p| p["initial_value"].as_f64().unwrap())
        .collect();
    let svg = std::fs::read_to_string(&conv).unwrap();
    let doc = roxmltree::Document::parse(&svg).expect("well-formed SVG");
    assert!(polylines(&doc).iter().any(|pts| matches_series(pts, &v)));
    // A bad input is an error, not a panic.
    let o = Command::new(BIN)
        .args(["plot", "trace"])
        .arg(&trace)
        .arg("-o")
        .arg(tmp("none.svg"))
        .args(["--episode", "9"])
        .output()
        .unwrap();
    assert_eq!(o.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&o.stderr).contains("no step of episode 9"));
}

/// The points of every `<polyline>` (pixel coordinates).
fn polylines(doc: &roxmltree::Document<'_>) -> Vec<Vec<(f64, f64)>> {
    doc.descendants()
        .filter(|n| n.has_tag_name("polyline"))
        .map(|n| {
            n.attribute("points")
                .unwrap_or_default()
                .split_whitespace()
                .filter_map(|p| {
                    let (x, y) = p.split_once(',')?;
                    Some((x.parse().ok()?, y.parse().ok()?))
                })
                .collect()
        })
        .collect()
}

/// Whether the polyline has one point per value, equally spaced in x, with
/// y an affine, decreasing function of the value (pixels are whole numbers).
fn matches_series(pts: &[(f64, f64)], values: &[f64]) -> bool {
    if pts.len() != values.len() || pts.len() < 3 {
        return false;
    }
    let (lo, hi) = values.iter().enumerate().fold((0, 0), |(l, h), (i, &v)| {
        (
            if v < values[l] { i } else { l },
            if v > values[h] { i } else { h },
        )
    });
    if values[hi] - values[lo] < 0.1 {
        return false;
    }
    let scale = (pts[hi].1 - pts[lo].1) / (values[hi] - values[lo]);
    if scale >= 0.0 {
        return false;
    }
    let dx = (pts[pts.len() - 1].0 - pts[0].0) / (pts.len() - 1) as f64;
    pts.iter().zip(values).enumerate().all(|(i, (p, &v))| {
        let y = pts[lo].1 + scale * (v - values[lo]);
        (p.1 - y).abs() <= 1.5 && (p.0 - pts[0].0 - dx * i as f64).abs() <= 1.5
    })
}
