//! Inputs the fuzz targets of `fuzz/` found (or that exercise what they found),
//! replayed as their targets do: `tests/fuzz_regressions/TARGET-*` goes through
//! the same calls as `fuzz/fuzz_targets/TARGET.rs` and must not panic (the
//! `policy-*` files are replayed by `tests/policy_binary.rs`). Each file's
//! expected outcome is checked below.

mod common;

use std::path::PathBuf;

use sperseus::policy::PolicyFile;
use sperseus::run::controller::Controller;
use sperseus::run::session::{serve, Protocol};
use sperseus::solve::{mdp, perseus, Limits};
use sperseus::Model;

fn inputs(prefix: &str) -> Vec<(String, Vec<u8>)> {
    let dir = PathBuf::from(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/tests/fuzz_regressions"
    ));
    let mut v: Vec<(String, Vec<u8>)> = std::fs::read_dir(&dir)
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter_map(|p| {
            let name = p.file_name()?.to_string_lossy().into_owned();
            name.starts_with(prefix)
                .then(|| (name, std::fs::read(&p).unwrap()))
        })
        .collect();
    v.sort();
    v
}

/// What the `model_*` targets do: load, render the diagnostics.
fn load(name: &str, data: &[u8]) -> Result<Model, String> {
    match Model::from_bytes(name, data) {
        Ok(m) => {
            for w in &m.warnings {
                let _ = w.render();
            }
            Ok(m)
        }
        Err(e) => Err(e.render()),
    }
}

/// The file name each model target gives its input.
const MODEL_TARGETS: [(&str, &str); 3] = [
    ("model_sp-", "fuzz.dat"),
    ("model_pomdp-", "fuzz.pomdp"),
    ("model_pomdpx-", "fuzz.pomdpx"),
];

#[test]
fn model_loader_regressions() {
    let mut n = 0;
    for (prefix, file) in MODEL_TARGETS {
        for (name, data) in inputs(prefix) {
            let r = std::panic::catch_unwind(|| load(file, &data))
                .unwrap_or_else(|_| panic!("{name}: panicked"));
            let expected_error = expected_model_error(&name);
            match (r, expected_error) {
                (Err(e), Some(want)) => assert!(e.contains(want), "{name}: {e}"),
                (Ok(_), None) => {}
                (Ok(_), Some(want)) => panic!("{name}: loaded, expected an error `{want}`"),
                (Err(e), None) => panic!("{name}: {e}"),
            }
            n += 1;
        }
    }
    println!("{n} model inputs");
}

/// The error each regression input must give (absent: it loads).
const MODEL_ERRORS: &[(&str, &str)] = &[
    // `\x06\r`: the error's span starts past the shown line (after its `\r`);
    // building the diagnostic panicked (found by model_pomdp).
    (
        "model_pomdp-span-after-cr",
        "the preamble has no `discount:` line",
    ),
    // 361,363 actions of 92 states: the tables alone passed the fuzzer's
    // 2 GiB (found by model_pomdp as an out-of-memory).
    ("model_pomdp-many-actions", "92 states times 361363 actions"),
];

fn expected_model_error(name: &str) -> Option<&'static str> {
    MODEL_ERRORS
        .iter()
        .find(|(n, _)| *n == name)
        .map(|&(_, want)| want)
}

/// A model and a small policy, as the `run_json` target prepares them.
fn prepared(name: &str) -> (Model, PolicyFile) {
    let mut m = Model::load(&common::project_model(name)).unwrap();
    let limits = Limits {
        max_iterations: Some(5),
        ..Limits::default()
    };
    let policy = if m.is_pomdp() {
        let opts = perseus::PerseusOptions {
            iterations: 3,
            rounds: 1,
            beliefs: 20,
            ..Default::default()
        };
        perseus::solve(&mut m, &opts, &limits, &mut |_| {}, &mut |_, _| {})
            .unwrap()
            .to_policy(&m, Vec::new())
    } else {
        mdp::solve(&mut m, &mdp::MdpOptions::default(), &limits, &mut |_| {})
            .unwrap()
            .to_policy(&m, Vec::new())
    }
    .unwrap();
    (m, policy)
}

#[test]
fn run_json_regressions() {
    let mut models = [prepared("tiger.sp"), prepared("machine.spudd")];
    let all = inputs("run_json-");
    assert!(!all.is_empty());
    for (name, data) in all {
        let (&pick, lines) = data.split_first().unwrap();
        let (model, policy) = &mut models[usize::from(pick & 1)];
        let ctrl = Controller::new(model.replica().unwrap(), policy).unwrap();
        let mut out = Vec::new();
        let served = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
            serve(ctrl, lines, &mut out, Protocol::Json, "")
        }))
        .unwrap_or_else(|_| panic!("{name}: panicked"));
        served.unwrap_or_else(|e| panic!("{name}: the loop failed: {e}"));
        let out = String::from_utf8(out).unwrap();
        let replies: Vec<serde_json::Value> = out
            .lines()
            .map(|l| serde_json::from_str(l).unwrap_or_else(|e| panic!("{name}: {e}: {l}")))
            .collect();
        let inputs = lines.split(|&b| b == b'\n').count();
        assert!(replies.len() <= inputs, "{name}: {out}");
        check_run_json(&name, &replies);
    }
}

/// What each `run_json-*` input must answer.
fn check_run_json(name: &str, replies: &[serde_json::Value]) {
    if name == "run_json-not-utf8" {
        // A line that is not UTF-8 used to end the loop with a read error;
        // it is a bad command like any other, and the loop goes on.
        assert_eq!(replies.len(), 3, "{replies:?}");
        assert!(replies[0]["action"].is_string(), "{replies:?}");
        let e = replies[1]["error"].as_str().unwrap();
        assert!(e.contains("not UTF-8"), "{e}");
        assert!(replies[2]["marginals"].is_object(), "{replies:?}");
    }
}
