//! Fuzz target: the `run --json` line handler ([`sperseus::run::session`]) on
//! arbitrary input lines must never panic; every input line gets at most one
//! reply, and every reply is one JSON object. The first byte picks the model:
//! even, the project's Tiger POMDP; odd, its machine MDP (each with a policy
//! solved once, in a few iterations). Seeds: `fuzz/seeds.sh`. Run with
//! `fuzz/run.sh run_json SECONDS`.
#![no_main]

use std::sync::{Mutex, OnceLock};

use libfuzzer_sys::fuzz_target;
use sperseus::policy::PolicyFile;
use sperseus::run::controller::Controller;
use sperseus::run::session::{serve, Protocol};
use sperseus::solve::{mdp, perseus, Limits};
use sperseus::Model;

const TIGER: &str = include_str!("../../spudd_models/tiger.sp");
const MACHINE: &str = include_str!("../../spudd_models/machine.spudd");

/// A model and its policy, loaded and solved once.
fn prepared(text: &str, name: &str) -> (Mutex<Model>, PolicyFile) {
    let mut m = Model::from_bytes(name, text.as_bytes()).expect("the project model loads");
    let limits = Limits {
        max_iterations: Some(5),
        ..Limits::default()
    };
    let policy = if m.is_pomdp() {
        // Small, so that the first input (which pays for it) stays far below
        // the timeout in an instrumented build.
        let opts = perseus::PerseusOptions {
            iterations: 3,
            rounds: 1,
            beliefs: 20,
            ..Default::default()
        };
        perseus::solve(&mut m, &opts, &limits, &mut |_| {}, &mut |_, _| {})
            .expect("solves")
            .to_policy(&m, Vec::new())
    } else {
        mdp::solve(&mut m, &mdp::MdpOptions::default(), &limits, &mut |_| {})
            .expect("solves")
            .to_policy(&m, Vec::new())
    }
    .expect("a policy");
    (Mutex::new(m), policy)
}

static MODELS: OnceLock<[(Mutex<Model>, PolicyFile); 2]> = OnceLock::new();

fuzz_target!(|data: &[u8]| {
    let Some((&pick, lines)) = data.split_first() else {
        return;
    };
    let models = MODELS.get_or_init(|| {
        [
            prepared(TIGER, "tiger.sp"),
            prepared(MACHINE, "machine.spudd"),
        ]
    });
    let (model, policy) = &models[usize::from(pick & 1)];
    let replica = model.lock().unwrap().replica().expect("a replica");
    let ctrl = Controller::new(replica, policy).expect("a controller");
    let mut out = Vec::new();
    serve(ctrl, lines, &mut out, Protocol::Json, "").expect("reading from memory");
    let out = String::from_utf8(out).expect("UTF-8 replies");
    let inputs = lines.split(|&b| b == b'\n').count();
    let replies = out.lines().count();
    assert!(replies <= inputs, "{replies} replies to {inputs} lines");
    for r in out.lines() {
        let v: serde_json::Value = serde_json::from_str(r).expect("a JSON reply");
        assert!(v.is_object(), "{r}");
    }
});
