//! POMDPX variables that are fully observed but uncertain at the start are known to the agent
//! at step 0, as in SARSOP's MOMDPs: the solver's V(b0) is the mean over their values of the
//! best vector at the initial belief given each, and `simulate` starts each episode from the
//! initial belief given the episode's value. `spudd_models/pomdpx/door.pomdpx` has its optimum
//! at 10 with the side known at step 0, and at 9.5 without.

use std::path::PathBuf;
use std::process::Command;

use sperseus::Model;

const BIN: &str = env!("CARGO_BIN_EXE_sperseus");

fn door() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("spudd_models/pomdpx/door.pomdpx")
}

fn tmp(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("sperseus-known-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    dir.join(name)
}

fn json_of(out: &std::process::Output) -> serde_json::Value {
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    serde_json::from_slice(&out.stdout).expect("JSON")
}

#[test]
fn the_model_knows_which_variables_start_known() {
    let mut m = Model::load(&door()).unwrap();
    assert_eq!(m.known_at_start, vec![0]);
    assert!(m.warnings.is_empty(), "{:?}", m.warnings);
    // One start belief per side, each with half the mass.
    let starts = m.start_beliefs().unwrap();
    assert_eq!(starts.len(), 2);
    let cur = m.current_vars();
    for f in starts {
        let mass = m.mgr.sum_out(f, &cur).unwrap();
        assert_eq!(m.mgr.constant_value(mass).unwrap(), Some(0.5));
    }
    // Given door = right (value 1): the coin stays uncertain, the door is certain.
    let b = m.start_given(&[1, 0]).unwrap().expect("a start");
    assert_eq!(m.mgr.eval(b, &assignment(&m, &[1, 0])).unwrap(), 0.5);
    assert_eq!(m.mgr.eval(b, &assignment(&m, &[1, 1])).unwrap(), 0.5);
    assert_eq!(m.mgr.eval(b, &assignment(&m, &[0, 0])).unwrap(), 0.0);
    let info = json_of(
        &Command::new(BIN)
            .args(["info", "--json"])
            .arg(door())
            .output()
            .unwrap(),
    );
    assert_eq!(info["known_at_start"], serde_json::json!(["door_0"]));
}

/// A full assignment of the manager's variables with the state variables' values.
fn assignment(m: &Model, state: &[usize]) -> Vec<usize> {
    let mut a = vec![0; m.mgr.var_count()];
    for (sv, &x) in m.state_vars.iter().zip(state) {
        a[sv.var.index()] = x;
    }
    a
}

#[test]
fn the_value_and_the_simulation_count_the_side_known_at_step_0() {
    let policy = tmp("door.policy");
    let report = tmp("door.json");
    let out = Command::new(BIN)
        .arg("solve")
        .arg(door())
        .arg("-o")
        .arg(&policy)
        .args(["--quiet", "--report"])
        .arg(&report)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let r: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&report).unwrap()).unwrap();
    let v = r["initial_value"].as_f64().unwrap();
    let u = r["upper_bound"].as_f64().unwrap();
    // 10 with the side known at step 0; an agent that did not know it could not pass 9.5.
    assert!((v - 10.0).abs() < 1e-6, "V(b0) {v}");
    assert!(u >= v - 1e-9 && u <= 10.0 + 1e-6, "upper bound {u}");
    let meaning = r["initial_value_meaning"].as_str().unwrap();
    assert!(meaning.contains("door_0 known at step 0"), "{meaning}");
    // Every simulated episode goes through the right door from the first step:
    // sum_{t<100} 0.9^t, where guessing at step 0 would average 0.5 less.
    let sim = json_of(
        &Command::new(BIN)
            .arg("simulate")
            .arg(door())
            .arg(&policy)
            .args(["--episodes", "50", "--steps", "100", "--json"])
            .output()
            .unwrap(),
    );
    let want = (1.0 - 0.9f64.powi(100)) / (1.0 - 0.9);
    let mean = sim["mean_discounted"].as_f64().unwrap();
    assert!((mean - want).abs() < 1e-9, "mean {mean}, want {want}");
}

/// Past `MAX_KNOWN_STARTS` joint values the start is not split: the variable is learned from the
/// first observation, and a warning says so (with its position).
#[test]
fn too_many_known_values_keep_the_warning() {
    let n = sperseus::model::MAX_KNOWN_STARTS + 1;
    let values: Vec<String> = (0..n).map(|i| format!("v{i}")).collect();
    let text = std::fs::read_to_string(door())
        .unwrap()
        .replace("<ValueEnum>left right</ValueEnum>", &format!("<ValueEnum>{}</ValueEnum>", values.join(" ")))
        .replace(
            "<Instance>-</Instance><ProbTable>0.5 0.5</ProbTable></Entry></Parameter></CondProb>\n<CondProb><Var>coin_0</Var>",
            "<Instance>-</Instance><ProbTable>uniform</ProbTable></Entry></Parameter></CondProb>\n<CondProb><Var>coin_0</Var>",
        )
        .replace("<Instance>go-left left</Instance>", "<Instance>go-left v0</Instance>")
        .replace("<Instance>go-left right</Instance>", "<Instance>go-left v1</Instance>")
        .replace("<Instance>go-right left</Instance>", "<Instance>go-right v0</Instance>")
        .replace("<Instance>go-right right</Instance>", "<Instance>go-right v1</Instance>");
    let m = Model::from_bytes("many.pomdpx", text.as_bytes()).unwrap();
    assert!(m.known_at_start.is_empty());
    assert_eq!(m.warnings.len(), 1, "{:?}", m.warnings);
    let w = &m.warnings[0];
    assert!(
        w.message.contains("more than 1024 joint values"),
        "{}",
        w.message
    );
    assert!(w.line > 1, "{}:{}", w.line, w.column);
}
