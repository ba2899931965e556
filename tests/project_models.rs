//! The project's own models (`spudd_models/`): every file loads, its `sperseus info` summary is
//! snapshotted (`tests/snapshots/project_models__*.snap`), and the key figures are checked by hand.

mod common;

use std::path::Path;

use sperseus::info::Info;
use sperseus::Model;

const DIR: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/spudd_models");

/// Loads a model and summarises it, with `file` made relative to the checkout.
fn info_of(path: &Path) -> Info {
    let mut model = Model::load(path).unwrap_or_else(|d| panic!("{}", d.render()));
    let mut info = Info::of(&mut model).expect("Info::of");
    assert_eq!(info.file, path.display().to_string());
    let name = path.file_name().unwrap().to_string_lossy();
    let rel = format!("spudd_models/{name}");
    let abs = path.display().to_string();
    info.file = rel.clone();
    for w in &mut info.warnings {
        *w = w.replace(&abs, &rel);
    }
    info
}

#[test]
fn every_project_model_loads_and_matches_its_snapshot() {
    let mut files: Vec<_> = std::fs::read_dir(DIR)
        .expect("spudd_models/ exists")
        .map(|e| e.unwrap().path())
        .filter(|p| p.is_file())
        .collect();
    files.sort();
    let names: Vec<String> = files
        .iter()
        .map(|p| p.file_name().unwrap().to_string_lossy().into_owned())
        .collect();
    for expected in [
        "courier.spudd",
        "machine.spudd",
        "patrol-ir.sp",
        "robot-therapist.sp",
        "tiger.sp",
    ] {
        assert!(
            names.iter().any(|n| n == expected),
            "{expected} missing from {names:?}"
        );
    }
    for (path, name) in files.iter().zip(&names) {
        let info = info_of(path);
        assert!(
            info.warnings.is_empty(),
            "{name}: the project's own models load without warnings: {:?}",
            info.warnings
        );
        insta::assert_json_snapshot!(name.replace('.', "_"), info);
    }
}

#[test]
fn tiger_is_a_small_pomdp() {
    let i = info_of(&common::project_model("tiger.sp"));
    assert_eq!(i.kind, "POMDP");
    assert_eq!(i.states, 2);
    assert_eq!(i.joint_observations, 2);
    assert_eq!(i.actions.len(), 3);
    let names: Vec<_> = i.actions.iter().map(|a| a.name.as_str()).collect();
    assert_eq!(names, ["listen", "openLeft", "openRight"]);
    assert!(i.ir_factors.is_empty());
    assert_eq!(i.discount, 0.95);
    assert_eq!(i.horizon, None);
    assert_eq!(i.tolerance, 0.001);
    assert!(i.tolerance_given);
    // reward (0) minus costs: listen -1, opening the tiger's door -100, the other +10.
    assert_eq!(i.reward_range, (-100.0, 10.0));
}

#[test]
fn machine_is_an_mdp_with_six_states() {
    let i = info_of(&common::project_model("machine.spudd"));
    assert_eq!(i.kind, "MDP");
    assert_eq!(i.states, 6);
    assert_eq!(i.joint_observations, 1);
    assert!(i.observation_vars.is_empty());
    assert_eq!(i.state_vars.len(), 2);
    assert_eq!(i.state_vars[0].values, ["new", "worn", "broken"]);
    assert_eq!(i.actions.len(), 3);
    assert_eq!(i.discount, 0.9);
    // Numeric costs: repair 3.0 at a broken machine gives -1 - 3 = -4; run at a new one gives 2.
    assert_eq!(i.reward_range, (-4.0, 2.0));
}

#[test]
fn patrol_ir_is_a_pomdp_ir_with_one_four_valued_factor() {
    let i = info_of(&common::project_model("patrol-ir.sp"));
    assert_eq!(i.kind, "POMDP-IR");
    assert_eq!(i.states, 9);
    assert_eq!(i.joint_observations, 2);
    assert_eq!(i.actions.len(), 3);
    assert_eq!(i.ir_factors.len(), 1);
    let f = &i.ir_factors[0];
    assert_eq!(f.name, "report");
    assert_eq!(f.values, ["r1", "r2", "r3", "none"]);
    assert_eq!(f.reward_nodes.len(), 4);
    // `none` costs 0: a single leaf.
    assert_eq!(f.reward_nodes[3], 1);
}

#[test]
fn tiger_text_summary_names_the_essentials() {
    let i = info_of(&common::project_model("tiger.sp"));
    let text = i.to_text();
    assert!(
        text.starts_with("spudd_models/tiger.sp (POMDP)\n"),
        "{text}"
    );
    assert!(text.contains("states: 2 over 1 variables"), "{text}");
    assert!(
        text.contains("joint observations: 2 over 1 variables"),
        "{text}"
    );
    assert!(text.contains("actions: 3"), "{text}");
    assert!(text.contains("warnings: none"), "{text}");
}

/// `Model::replica` (the per-thread copy of a model) holds the same diagrams in a
/// manager of its own: CPTs, observation functions, rewards, information rewards
/// and the initial belief export to the same table, and the copy is independent
/// (a collection in the original leaves it intact).
#[test]
fn a_replica_holds_the_same_diagrams() {
    fn all(m: &Model) -> Vec<add::Add> {
        let mut v = Vec::new();
        for a in &m.actions {
            v.extend_from_slice(&a.cpts);
            v.extend_from_slice(&a.obs);
            v.push(a.reward);
        }
        for f in &m.ir_factors {
            v.extend_from_slice(&f.rewards);
        }
        v.push(m.init);
        v
    }
    for name in ["tiger.sp", "patrol-ir.sp", "machine.spudd"] {
        let mut model = Model::load(&common::project_model(name)).unwrap();
        let copy = model.replica().unwrap();
        let original = model.mgr.export(&all(&model)).unwrap();
        model.gc(&mut ()).unwrap();
        assert_eq!(copy.mgr.export(&all(&copy)).unwrap(), original, "{name}");
        assert_eq!(copy.fingerprint, model.fingerprint, "{name}");
        assert_eq!(copy.mgr.var_count(), model.mgr.var_count(), "{name}");
        assert!(
            !model.mgr.is_valid(copy.actions[0].reward),
            "{name}: separate managers"
        );
    }
}
