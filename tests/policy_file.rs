//! Policy files: write/read round trips, re-import of the diagrams, snapshots of
//! the RON text (stationary and non-stationary), the model check, and corrupted
//! files (which must be `PolicyError::Parse`, never a panic).

mod common;

use std::path::{Path, PathBuf};

use sperseus::policy::{PolicyBody, PolicyError, PolicyFile, FORMAT, OLDEST_VERSION, VERSION};
use sperseus::run::controller::Controller;
use sperseus::run::simulate::{simulate, SimOptions};
use sperseus::solve::mdp::{solve, MdpOptions, MdpSolution};
use sperseus::solve::Limits;
use sperseus::Model;

/// A tiny finite-horizon MDP (2 state variables, horizon 3, discount 1) in the
/// SPUDD dialect: its policy is non-stationary (3 steps).
const TINY_FINITE: &str = "\
// Two switches; `flip` may turn `a` on, `wait` keeps everything as it is.
(variables (a on off) (b up down))
action flip
  a (a (on (0.9 0.1)) (off (0.6 0.4)))
  b (b (up (0.5 0.5)) (down (0.2 0.8)))
endaction
action wait
  a (a (on (1.0 0.0)) (off (0.0 1.0)))
  b (b (up (1.0 0.0)) (down (0.0 1.0)))
endaction
reward (a (on (b (up (2.0)) (down (1.0)))) (off (0.0)))
discount 1.0
horizon 3
";

/// Loads a model under a stable name (the name goes into the policy file, so an
/// absolute path would make snapshots depend on the checkout).
fn load_named(name: &str, text: &[u8]) -> Model {
    Model::from_bytes(name, text).unwrap_or_else(|d| panic!("{name}: {}", d.render()))
}

fn machine() -> Model {
    let text = std::fs::read(common::project_model("machine.spudd")).unwrap();
    load_named("spudd_models/machine.spudd", &text)
}

fn solve_default(model: &mut Model) -> MdpSolution {
    solve(
        model,
        &MdpOptions::default(),
        &Limits::default(),
        &mut |_| {},
    )
    .unwrap()
}

/// A fresh temporary directory for one test.
fn temp_dir(test: &str) -> PathBuf {
    common::temp_dir("policy", test)
}

/// Solve, write, read back; the file must be equal, serialise identically, and
/// its diagrams must be the solver's.
fn round_trip(mut model: Model, test: &str) {
    let sol = solve_default(&mut model);
    let file = sol
        .to_policy(
            &model,
            vec![("tolerance".to_string(), "default".to_string())],
        )
        .unwrap();
    assert_eq!(file.format, FORMAT);
    // Every value is kept, so the file is version 1 (readable by older builds).
    assert_eq!(file.version, OLDEST_VERSION);
    assert_eq!(file.model.fingerprint, model.fingerprint);
    assert_eq!(file.model.actions.len(), model.actions.len());
    assert_eq!(file.solver.iterations, sol.iterations);
    assert_eq!(file.solver.converged, sol.converged());
    let PolicyBody::Mdp { steps } = &file.body else {
        panic!("an MDP policy");
    };
    assert_eq!(steps.len(), sol.steps.len());

    let dir = temp_dir(test);
    let path = dir.join("policy.ron");
    file.write(&path).unwrap();
    // No temporary file is left behind.
    let left: Vec<_> = std::fs::read_dir(&dir).unwrap().flatten().collect();
    assert_eq!(left.len(), 1, "only the policy file in {}", dir.display());
    let back = PolicyFile::read(&path).unwrap();
    assert_eq!(back, file);
    assert_eq!(back.to_ron(), file.to_ron());
    assert_eq!(std::fs::read_to_string(&path).unwrap(), file.to_ron());
    back.check_model(&model).unwrap();

    let handles = back.diagrams(&mut model).unwrap();
    assert_eq!(handles.len(), 2 * sol.steps.len());
    let PolicyBody::Mdp { steps } = &back.body else {
        panic!("an MDP policy");
    };
    for (t, (st, &(v, p))) in steps.iter().zip(&sol.steps).enumerate() {
        // Hash-consing: the same function in the same manager is the same handle.
        let value = st.value.expect("every value kept") as usize;
        assert_eq!(Some(handles[value]), v, "value of step {t}");
        assert_eq!(handles[st.policy as usize], p, "policy of step {t}");
    }
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn round_trip_machine() {
    round_trip(machine(), "machine");
}

#[test]
fn round_trip_coffee_cost() {
    let Some(corpus) = common::corpus() else {
        return;
    };
    let model = Model::load(&corpus.join("spudd/mv/coffee/coffee.cost.dat")).unwrap();
    round_trip(model, "coffee");
}

#[test]
fn round_trip_tiny_finite_horizon() {
    round_trip(
        load_named("tiny-finite.spudd", TINY_FINITE.as_bytes()),
        "tiny",
    );
}

/// The RON text of a model's policy, computed twice from scratch: it must be the
/// same both times (no timing data or other nondeterminism in the file).
fn policy_text(make: impl Fn() -> Model) -> String {
    let texts: Vec<String> = (0..2)
        .map(|_| {
            let mut model = make();
            let sol = solve_default(&mut model);
            sol.to_policy(&model, Vec::new()).unwrap().to_ron()
        })
        .collect();
    assert_eq!(texts[0], texts[1], "policy files must be deterministic");
    texts[0].clone()
}

#[test]
fn snapshot_machine() {
    let text = policy_text(machine);
    assert!(text.contains("stop_reason: \"converged\""));
    insta::assert_snapshot!("machine_policy", text);
}

#[test]
fn snapshot_tiny_finite_horizon() {
    let text = policy_text(|| load_named("tiny-finite.spudd", TINY_FINITE.as_bytes()));
    let file = PolicyFile::from_ron("tiny", &text).unwrap();
    let PolicyBody::Mdp { steps } = &file.body else {
        panic!("an MDP policy");
    };
    assert_eq!(steps.len(), 3, "one step per decision");
    assert_eq!(file.model.horizon, Some(3));
    assert!(text.contains("stop_reason: \"horizon reached\""));
    insta::assert_snapshot!("tiny_finite_policy", text);
}

/// Values of the tiny model by hand: with `k` steps to go from (a=on, b=up),
/// `wait` keeps the reward 2 forever, so V_k(on, up) = 2k.
#[test]
fn tiny_finite_horizon_values() {
    let mut model = load_named("tiny-finite.spudd", TINY_FINITE.as_bytes());
    let sol = solve_default(&mut model);
    assert_eq!(sol.steps.len(), 3);
    let a = &model.state_vars[0];
    let b = &model.state_vars[1];
    let mut full = vec![0usize; model.mgr.var_count()];
    full[a.var.index()] = 0;
    full[b.var.index()] = 0;
    for (t, &(v, p)) in sol.steps.iter().enumerate() {
        let togo = (3 - t) as f64;
        let v = v.expect("every value kept");
        assert!((model.mgr.eval(v, &full).unwrap() - 2.0 * togo).abs() < 1e-12);
        let act = model.mgr.eval(p, &full).unwrap() as usize;
        assert_eq!(model.actions[act].name, "wait", "step {t}");
    }
    // From (off, down) with 1 step to go the reward is 0 whatever the action.
    full[a.var.index()] = 1;
    full[b.var.index()] = 1;
    assert_eq!(model.mgr.eval(sol.steps[2].0.unwrap(), &full).unwrap(), 0.0);
    // ... and with 2 steps to go `flip` earns 0.6 * (0.2 * 2 + 0.8 * 1) = 0.72.
    let v2 = model.mgr.eval(sol.steps[1].0.unwrap(), &full).unwrap();
    assert!((v2 - 0.72).abs() < 1e-12, "V_2(off, down) = {v2}");
}

#[test]
fn check_model_refuses_other_model() {
    let mut model = machine();
    let sol = solve_default(&mut model);
    let file = sol.to_policy(&model, Vec::new()).unwrap();
    file.check_model(&model).unwrap();
    // The same file reformatted: same model.
    let text = std::fs::read_to_string(common::project_model("machine.spudd")).unwrap();
    let spaced = text.replace("endaction", "\n\n endaction ");
    file.check_model(&load_named("spaced.spudd", spaced.as_bytes()))
        .unwrap();
    // One probability changed: `oil` now leaves the machine oiled with 0.9.
    let needle = "  oiled (1.0 0.0)\n";
    assert_eq!(text.matches(needle).count(), 1);
    let changed = text.replace(needle, "  oiled (0.9 0.1)\n");
    let other = load_named("spudd_models/machine.spudd", changed.as_bytes());
    match file.check_model(&other) {
        Err(PolicyError::WrongModel {
            expected,
            file: f,
            actual,
        }) => {
            assert_eq!(expected, model.fingerprint);
            assert_eq!(actual, other.fingerprint);
            assert_ne!(expected, actual);
            assert_eq!(f, "spudd_models/machine.spudd");
        }
        other => panic!("expected WrongModel, got {other:?}"),
    }
    // The discount is part of the model too.
    let g = text.replace("discount 0.9", "discount 0.95");
    assert!(matches!(
        file.check_model(&load_named("g.spudd", g.as_bytes())),
        Err(PolicyError::WrongModel { .. })
    ));
}

fn expect_parse_error(what: &str, text: &str) {
    let r = std::panic::catch_unwind(|| PolicyFile::from_ron(what, text));
    match r {
        Ok(Err(PolicyError::Parse { path, message })) => {
            assert_eq!(path, what);
            assert!(!message.is_empty(), "{what}: a message");
        }
        Ok(Err(e)) => panic!("{what}: expected PolicyError::Parse, got {e:?}"),
        Ok(Ok(_)) => panic!("{what}: a corrupted file was accepted"),
        Err(_) => panic!("{what}: panicked"),
    }
}

#[test]
fn corrupted_files_are_parse_errors() {
    let mut model = machine();
    let sol = solve_default(&mut model);
    let file = sol.to_policy(&model, Vec::new()).unwrap();
    let text = file.to_ron();
    PolicyFile::from_ron("good", &text).unwrap();

    // Truncated at many points (on char boundaries).
    let cuts: Vec<usize> = (0..text.len())
        .step_by(37)
        .chain([text.len() / 2, text.len() - 1, text.len() - 2])
        .filter(|&i| text.is_char_boundary(i))
        .collect();
    for i in cuts {
        expect_parse_error(&format!("truncated at {i}"), &text[..i]);
    }

    // Wrong format.
    let needle = format!("format: \"{FORMAT}\"");
    assert_eq!(text.matches(&needle).count(), 1, "format field in:\n{text}");
    let wrong = text.replace(&needle, "format: \"sperseus-model\"");
    expect_parse_error("wrong format", &wrong);
    match PolicyFile::from_ron("wrong format", &wrong) {
        Err(PolicyError::Parse { message, .. }) => {
            assert!(message.contains("sperseus-model"), "{message}")
        }
        other => panic!("{other:?}"),
    }

    // Wrong version (newer, older, not a number).
    let needle = format!("version: {OLDEST_VERSION},");
    assert_eq!(
        text.matches(&needle).count(),
        1,
        "version field in:\n{text}"
    );
    for v in ["3", "0", "4294967295"] {
        let wrong = text.replace(&needle, &format!("version: {v},"));
        expect_parse_error(&format!("version {v}"), &wrong);
        match PolicyFile::from_ron("v", &wrong) {
            Err(PolicyError::Parse { message, .. }) => {
                assert!(message.contains(v), "{message}")
            }
            other => panic!("{other:?}"),
        }
    }
    expect_parse_error("version -1", &text.replace(&needle, "version: -1,"));
    expect_parse_error("version string", &text.replace(&needle, "version: \"1\","));

    // Other garbage.
    expect_parse_error("empty", "");
    expect_parse_error("json", "{\"format\": \"sperseus-policy\"}");
    expect_parse_error("binary", "\u{0}\u{1}\u{2}\u{ff}");
    expect_parse_error(
        "missing body",
        &text[..text.find("body:").expect("a body field")],
    );
    expect_parse_error("unknown body", &text.replace("Mdp(", "Qmdp("));
}

/// Reading a file from disk: missing is `Io`, corrupted is `Parse`.
#[test]
fn read_errors() {
    let dir = temp_dir("read");
    let missing = dir.join("missing.ron");
    assert!(matches!(
        PolicyFile::read(&missing),
        Err(PolicyError::Io { .. })
    ));
    let bad = dir.join("bad.ron");
    std::fs::write(&bad, "(format: \"sperseus-policy\", version: 1").unwrap();
    match PolicyFile::read(&bad) {
        Err(PolicyError::Parse { path, .. }) => assert_eq!(Path::new(&path), bad),
        other => panic!("{other:?}"),
    }
    let _ = std::fs::remove_dir_all(&dir);
}

/// Regression: a file whose step points past the table's roots, or whose node has
/// a child that is not an earlier entry, must be refused as corrupted when read
/// (it used to be accepted, and `policy::show` then panicked).
#[test]
fn structurally_corrupted_files_are_parse_errors() {
    let mut model = machine();
    let sol = solve_default(&mut model);
    let text = sol.to_policy(&model, Vec::new()).unwrap().to_ron();
    let step = "(value: 0, policy: 1)";
    assert!(text.contains(step));
    let bad_step = text.replace(step, "(value: 7, policy: 1)");
    let r = std::panic::catch_unwind(|| {
        PolicyFile::from_ron("bad step", &bad_step).map(|f| sperseus::policy::show(&f))
    });
    assert!(r.is_ok(), "show() panicked on a bad step index");
    assert!(matches!(r.unwrap(), Err(PolicyError::Parse { .. })));
    let last_node = text.find("Node(1, [2, 5, 8])").expect("the value root");
    let bad_child = format!(
        "{}Node(1, [2, 5, 80]){}",
        &text[..last_node],
        &text[last_node + "Node(1, [2, 5, 8])".len()..]
    );
    expect_parse_error("bad child", &bad_child);
}

/// A finite-horizon solve keeps the values of the steps with fewest steps to
/// go only within its budget of value nodes; every policy stays. Such a file is
/// version 2, round-trips, and one without the first step's value is refused.
#[test]
fn values_past_the_budget_are_dropped() {
    let mut whole = load_named("tiny-finite.spudd", TINY_FINITE.as_bytes());
    let full = solve_default(&mut whole);
    let mut model = load_named("tiny-finite.spudd", TINY_FINITE.as_bytes());
    let opts = MdpOptions {
        kept_value_nodes: Some(0),
        ..Default::default()
    };
    let sol = solve(&mut model, &opts, &Limits::default(), &mut |_| {}).unwrap();
    assert_eq!(sol.steps.len(), 3);
    // Exported tables are canonical, so equal functions give equal tables.
    let same = |a: add::Add, b: add::Add| {
        model.mgr.export(&[a]).unwrap() == whole.mgr.export(&[b]).unwrap()
    };
    let (v0, w0) = (sol.steps[0].0.unwrap(), full.steps[0].0.unwrap());
    assert!(same(v0, w0), "the first step keeps its value");
    for t in 0..3 {
        assert!(same(sol.steps[t].1, full.steps[t].1), "step {t}'s policy");
    }
    for t in 1..3 {
        assert_eq!(sol.steps[t].0, None, "step {t}'s value is dropped");
    }
    let file = sol.to_policy(&model, vec![]).unwrap();
    assert_eq!(file.version, VERSION);
    let text = file.to_ron();
    assert_eq!(text.matches("value:").count(), 1, "{text}");
    let back = PolicyFile::from_ron("dropped", &text).unwrap();
    assert_eq!(back, file);
    back.check_model(&model).unwrap();

    // Executing it needs only the policies: the same returns as the full file.
    let sim = |file: &PolicyFile| {
        let m = load_named("tiny-finite.spudd", TINY_FINITE.as_bytes());
        let mut c = Controller::new(m, file).unwrap();
        let opts = SimOptions {
            episodes: 50,
            steps: 3,
            seed: 7,
        };
        simulate(&mut c, &opts, None).unwrap()
    };
    let full_file = full.to_policy(&whole, vec![]).unwrap();
    assert_eq!(sim(&back), sim(&full_file));

    let mut bad = file.clone();
    let PolicyBody::Mdp { steps } = &mut bad.body else {
        panic!("an MDP policy");
    };
    steps[0].value = None;
    match PolicyFile::from_ron("no first value", &bad.to_ron()) {
        Err(PolicyError::Parse { message, .. }) => {
            assert!(message.contains("step 0 has no value"), "{message}")
        }
        other => panic!("{other:?}"),
    }
}
