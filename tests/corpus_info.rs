//! Loads (parses and compiles) every model file of the shared corpus (`../shared/models`, see its
//! MANIFEST.md) and snapshots what `sperseus info --json` reports for it, or, for the files that must
//! be rejected, the rendered error.
//!
//! Snapshots live in `tests/snapshots/corpus/`, named after the corpus-relative path
//! (`info__ippc2011__mdp__sysadmin_inst_mdp__1.spudd`, `error__symbolic-perseus__avl__AVL.txt`); the
//! absolute path of the checkout is replaced by the relative one, so they do not depend on where the
//! corpus lives. Regenerate with `INSTA_UPDATE=always cargo test --release --test corpus_info`.
//! Per-file load times are printed with `-- --nocapture`.

mod common;

use std::collections::BTreeSet;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use sperseus::format::{Diagnostic, ErrorKind};
use sperseus::info::Info;
use sperseus::Model;

/// Every file under `dir` (sorted), skipping `MANIFEST.md` and `reference-outputs` folders.
fn walk(dir: &Path, out: &mut Vec<PathBuf>) {
    let mut entries: Vec<PathBuf> = std::fs::read_dir(dir)
        .unwrap_or_else(|e| panic!("cannot list {}: {e}", dir.display()))
        .map(|e| e.expect("directory entry").path())
        .collect();
    entries.sort();
    for p in entries {
        let name = p.file_name().unwrap_or_default();
        if p.is_dir() {
            if name != "reference-outputs" {
                walk(&p, out);
            }
        } else if name != "MANIFEST.md" {
            out.push(p);
        }
    }
}

/// The files that must be rejected: MANIFEST.md's list, plus (a project decision) the three AVL
/// files that, like `AVL_simple_bu.txt`, put the reward on an observation variable.
const REJECTED: &[&str] = &[
    "spudd/mv/sand/nonstandard/loc1po.co.dat",
    "spudd/mv/sand/nonstandard/loc2po.co.dat",
    "spudd/mv/sand/nonstandard/loc3po.co.dat",
    "spudd/mv/sand/nonstandard/sand2.dat",
    "spudd/mv/sand/nonstandard/tiger1.co.txt",
    "spudd/mv/sand/nonstandard/tiger1.comb.txt",
    "spudd/mv/sand/nonstandard/tiger1.disc.txt",
    "symbolic-perseus/avl/AVL.txt",
    "symbolic-perseus/avl/AVL_simple_bu.txt",
    "symbolic-perseus/avl/AVL_simple_error.txt",
    "symbolic-perseus/avl/AVL_simple_runs.txt",
    "symbolic-perseus/avl/reward_func_alternative.txt",
    "symbolic-perseus/avl/studentsBehaviors.txt",
];

/// Files whose rejection must have a specific kind.
const REWARD_ON_OBSERVATION: &[&str] = &[
    "symbolic-perseus/avl/AVL.txt",
    "symbolic-perseus/avl/AVL_simple_bu.txt",
    "symbolic-perseus/avl/AVL_simple_error.txt",
    "symbolic-perseus/avl/AVL_simple_runs.txt",
];

/// Snapshot name of a corpus-relative path: `/` becomes `__`.
fn snapshot_name(prefix: &str, rel: &str) -> String {
    format!("{prefix}__{}", rel.replace('/', "__"))
}

fn settings() -> insta::Settings {
    let mut s = insta::Settings::clone_current();
    s.set_snapshot_path("snapshots/corpus");
    s.set_prepend_module_to_snapshot(false);
    s
}

/// The `Info` of a loaded model as JSON, with the checkout-dependent path made relative.
fn info_json(info: &Info, abs: &str, rel: &str) -> serde_json::Value {
    let mut v = serde_json::to_value(info).expect("Info serialises");
    v["file"] = serde_json::Value::String(rel.to_string());
    let warnings = v["warnings"].as_array_mut().expect("warnings is an array");
    for w in warnings {
        let s = w.as_str().expect("a warning is a string");
        assert!(
            s.starts_with(&format!("{abs}:")),
            "{rel}: warning does not start with the file name: {s}"
        );
        *w = serde_json::Value::String(s.replace(abs, rel));
    }
    v
}

/// Sanity checks on a loaded model's summary that hold for every well-formed file.
fn check_info(info: &Info, abs: &str, rel: &str) {
    assert_eq!(info.file, abs, "{rel}: Info.file");
    assert!(
        ["MDP", "POMDP", "POMDP-IR"].contains(&info.kind.as_str()),
        "{rel}: kind {}",
        info.kind
    );
    assert_eq!(
        info.kind == "MDP",
        info.observation_vars.is_empty(),
        "{rel}: kind {} with {} observation vars",
        info.kind,
        info.observation_vars.len()
    );
    assert_eq!(
        info.kind == "POMDP-IR",
        !info.ir_factors.is_empty(),
        "{rel}: kind vs IR factors"
    );
    assert!(!info.state_vars.is_empty(), "{rel}: no state variables");
    assert!(!info.actions.is_empty(), "{rel}: no actions");
    let states = info
        .state_vars
        .iter()
        .fold(1u128, |a, v| a.saturating_mul(v.values.len() as u128));
    assert_eq!(info.states, states, "{rel}: state count");
    let obs = info
        .observation_vars
        .iter()
        .fold(1u128, |a, v| a.saturating_mul(v.values.len() as u128));
    assert_eq!(
        info.joint_observations, obs,
        "{rel}: joint observation count"
    );
    for v in info.state_vars.iter().chain(&info.observation_vars) {
        assert!(v.values.len() >= 2, "{rel}: `{}` has < 2 values", v.name);
    }
    for a in &info.actions {
        assert_eq!(
            a.cpt_nodes.len(),
            info.state_vars.len(),
            "{rel}: {}",
            a.name
        );
        assert_eq!(
            a.observation_nodes.len(),
            info.observation_vars.len(),
            "{rel}: {}",
            a.name
        );
        assert!(a.cpt_nodes.iter().all(|&n| n >= 1), "{rel}: {}", a.name);
        assert!(a.reward_nodes >= 1, "{rel}: {}", a.name);
    }
    for f in &info.ir_factors {
        assert_eq!(f.values.len(), f.reward_nodes.len(), "{rel}: IR {}", f.name);
    }
    assert!(
        info.discount > 0.0 && info.discount <= 1.0,
        "{rel}: discount {}",
        info.discount
    );
    if info.discount == 1.0 {
        assert!(info.horizon.is_some(), "{rel}: discount 1 without horizon");
    }
    assert!(
        info.tolerance.is_finite() && info.tolerance >= 0.0,
        "{rel}: tolerance {}",
        info.tolerance
    );
    let (lo, hi) = info.reward_range;
    assert!(
        lo.is_finite() && hi.is_finite() && lo <= hi,
        "{rel}: reward range {lo}..{hi}"
    );
    assert!(info.init_nodes >= 1, "{rel}: init");
    assert!(!info.fingerprint.is_empty(), "{rel}: empty fingerprint");
}

fn check_rejection(d: &Diagnostic, abs: &str, rel: &str) {
    assert!(d.is_error(), "{rel}: rejected with a non-error diagnostic");
    assert_eq!(&*d.file, abs, "{rel}: diagnostic file");
    assert!(
        d.line >= 1 && d.column >= 1,
        "{rel}: error without a position"
    );
    assert_ne!(d.kind, ErrorKind::Io, "{rel}: I/O error\n{}", d.render());
    if REWARD_ON_OBSERVATION.contains(&rel) {
        assert_eq!(
            d.kind,
            ErrorKind::RewardOnObservation,
            "{rel}:\n{}",
            d.render()
        );
    }
    let r = d.render();
    assert!(r.contains(&format!(" --> {abs}:{}:{}", d.line, d.column)));
    assert!(r.contains('^'), "{rel}: no caret line\n{r}");
}

#[test]
fn corpus_info() {
    let Some(root) = common::corpus() else {
        return;
    };
    let mut files = Vec::new();
    walk(&root, &mut files);
    assert!(files.len() > 100, "only {} corpus files", files.len());

    let mut rejected = BTreeSet::new();
    let mut loaded = 0usize;
    let mut kinds = std::collections::BTreeMap::<String, usize>::new();
    let mut times: Vec<(Duration, u64, String)> = Vec::new();
    let settings = settings();
    for path in &files {
        let rel = path
            .strip_prefix(&root)
            .expect("under the corpus root")
            .to_string_lossy()
            .replace('\\', "/");
        let abs = path.display().to_string();
        let size = std::fs::metadata(path).map(|m| m.len()).unwrap_or(0);
        let t0 = Instant::now();
        let result = Model::load(path);
        let dt = t0.elapsed();
        times.push((dt, size, rel.clone()));
        match result {
            Ok(mut model) => {
                loaded += 1;
                let info =
                    Info::of(&mut model).unwrap_or_else(|e| panic!("{rel}: Info::of failed: {e}"));
                check_info(&info, &abs, &rel);
                *kinds.entry(info.kind.clone()).or_default() += 1;
                let json = info_json(&info, &abs, &rel);
                println!(
                    "ok       {:>9.3} ms {size:>8} B  {rel} ({})",
                    dt.as_secs_f64() * 1e3,
                    info.kind
                );
                settings.bind(|| {
                    insta::assert_json_snapshot!(snapshot_name("info", &rel), json);
                });
            }
            Err(d) => {
                check_rejection(&d, &abs, &rel);
                rejected.insert(rel.clone());
                let rendered = d.render().replace(&abs, &rel);
                println!(
                    "rejected {:>9.3} ms {size:>8} B  {rel}",
                    dt.as_secs_f64() * 1e3
                );
                settings.bind(|| {
                    insta::assert_snapshot!(snapshot_name("error", &rel), rendered);
                });
            }
        }
    }

    let expected: BTreeSet<String> = REJECTED.iter().map(|s| s.to_string()).collect();
    let wrongly_rejected: Vec<_> = rejected.difference(&expected).collect();
    let wrongly_accepted: Vec<_> = expected.difference(&rejected).collect();
    assert!(
        wrongly_rejected.is_empty() && wrongly_accepted.is_empty(),
        "rejected but should load: {wrongly_rejected:?}; loaded but must be rejected: {wrongly_accepted:?}"
    );
    assert_eq!(loaded + rejected.len(), files.len());
    // The corpus has all three kinds of model.
    for k in ["MDP", "POMDP", "POMDP-IR"] {
        assert!(
            kinds.get(k).copied().unwrap_or(0) >= 1,
            "no {k} in {kinds:?}"
        );
    }

    times.sort_by_key(|t| std::cmp::Reverse(t.0));
    println!("slowest loads:");
    for (dt, size, rel) in times.iter().take(8) {
        println!("  {:>9.3} ms {size:>8} B  {rel}", dt.as_secs_f64() * 1e3);
    }
}

/// Manifest figures that the summaries must match (independently of the snapshots).
#[test]
fn corpus_manifest_figures() {
    let Some(root) = common::corpus() else {
        return;
    };
    let info = |rel: &str| {
        let mut m = Model::load(&root.join(rel)).unwrap_or_else(|d| panic!("{}", d.render()));
        Info::of(&mut m).unwrap()
    };
    // (file, kind, states, joint observations, actions, discount)
    let cases: &[(&str, &str, u128, u128, usize, f64)] = &[
        (
            "symbolic-perseus/coffee/coffee3po.txt",
            "POMDP",
            432,
            6,
            9,
            -1.0,
        ),
        (
            "symbolic-perseus/handwashing/cppo3.txt",
            "POMDP",
            180,
            6,
            6,
            -1.0,
        ),
        ("symbolic-perseus/robot/robot.txt", "POMDP", 11, 11, 5, 0.99),
        (
            "symbolic-perseus/network/cycle4.txt",
            "POMDP",
            16,
            2,
            9,
            0.95,
        ),
        (
            "symbolic-perseus/network/3legs25.txt",
            "POMDP",
            1 << 25,
            2,
            51,
            0.95,
        ),
        ("hoey/vera-light.txt", "POMDP", 0, 0, 3, 0.95),
        ("pomdp-ir/patrol.dat", "POMDP-IR", 16, 2, 5, -1.0),
        ("dtp4tc/fullTree.dat", "MDP", 0, 1, 4, -1.0),
    ];
    for &(rel, kind, states, obs, actions, discount) in cases {
        let i = info(rel);
        assert_eq!(i.kind, kind, "{rel}");
        if states > 0 {
            assert_eq!(i.states, states, "{rel}");
        }
        if obs > 0 {
            assert_eq!(i.joint_observations, obs, "{rel}");
        }
        assert_eq!(i.actions.len(), actions, "{rel}");
        if discount > 0.0 {
            assert_eq!(i.discount, discount, "{rel}");
        }
    }
    let vera = info("hoey/vera-light.txt");
    assert_eq!(vera.state_vars.len(), 4);
    assert_eq!(vera.observation_vars.len(), 2);
    let dtp = info("dtp4tc/fullTree.dat");
    assert_eq!(dtp.state_vars.len(), 25);
    assert!(dtp.states > 1_000_000_000_000, "{}", dtp.states);
    let patrol = info("pomdp-ir/patrol.dat");
    assert_eq!(patrol.ir_factors.len(), 1);
    assert_eq!(patrol.ir_factors[0].name, "commitPerson");
    // IPPC-2011: all-Boolean, discount 1.0 with horizon 40.
    for rel in [
        "ippc2011/mdp/sysadmin_inst_mdp__1.spudd",
        "ippc2011/pomdp/traffic_inst_pomdp__1.sperseus",
    ] {
        let i = info(rel);
        assert_eq!(i.discount, 1.0, "{rel}");
        assert_eq!(i.horizon, Some(40), "{rel}");
        assert!(
            i.state_vars.iter().all(|v| v.values.len() == 2),
            "{rel}: not all Boolean"
        );
    }
}
