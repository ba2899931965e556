//! Policies of the shared corpus's models (`../shared/models`), from short
//! solves: RON -> binary -> RON gives the same text for both binary forms,
//! and simulations from the RON and the binary file agree exactly.
//!
//! A few small models run in CI; every model is an ignored test, for the
//! figures of the binary format (minutes):
//! `cargo test --release --test policy_corpus -- --ignored --nocapture`
//! prints one line per model (entries, RON / bin / zst bytes).

mod common;

use std::path::{Path, PathBuf};
use std::time::Duration;

use sperseus::policy::{Format, PolicyFile};
use sperseus::run::controller::Controller;
use sperseus::run::simulate::{simulate, SimOptions};
use sperseus::solve::mdp::{self, MdpOptions};
use sperseus::solve::perseus::{self, PerseusOptions};
use sperseus::solve::Limits;
use sperseus::Model;

fn walk(dir: &Path, out: &mut Vec<PathBuf>) {
    let Ok(rd) = std::fs::read_dir(dir) else {
        return;
    };
    let mut entries: Vec<_> = rd.flatten().map(|e| e.path()).collect();
    entries.sort();
    for p in entries {
        if p.is_dir() {
            if p.file_name().is_some_and(|n| n != "reference-outputs") {
                walk(&p, out);
            }
        } else if p.file_name().is_some_and(|n| n != "MANIFEST.md") {
            out.push(p);
        }
    }
}

/// Simulations (exact belief tracking) are run for models of at most this
/// many joint states; above, the policies read from either file are still
/// compared for equality, which the controller's determinism turns into
/// equal simulations.
const SIMULATED_STATES: f64 = 65536.0;

/// What one model's check found.
enum Outcome {
    /// Checked: table entries and the sizes of the RON, bin and zst files;
    /// whether it was simulated.
    Checked([usize; 4], bool),
    /// Not a model this build loads or solves (with why).
    Skipped(String),
}

/// Solves `path` briefly, then checks its policy's round trips and
/// simulations.
fn check(path: &Path, seconds: f64) -> Outcome {
    let mut model = match Model::load(path) {
        Ok(m) => m,
        Err(d) => return Outcome::Skipped(format!("does not load: {}", d.message)),
    };
    let (Ok(a), Ok(b)) = (model.replica(), model.replica()) else {
        return Outcome::Skipped("cannot copy the model".into());
    };
    let limits = Limits {
        time_limit: Some(Duration::from_secs_f64(seconds)),
        max_iterations: Some(5),
        ..Limits::default()
    };
    let policy = if model.is_pomdp() {
        let opts = PerseusOptions {
            iterations: 5,
            beliefs: 30,
            ..Default::default()
        };
        perseus::solve(&mut model, &opts, &limits, &mut |_| {}, &mut |_, _| {})
            .map_err(|e| e.to_string())
            .and_then(|s| s.to_policy(&model, vec![]).map_err(|e| e.to_string()))
    } else {
        mdp::solve(&mut model, &MdpOptions::default(), &limits, &mut |_| {})
            .map_err(|e| e.to_string())
            .and_then(|s| s.to_policy(&model, vec![]).map_err(|e| e.to_string()))
    };
    let policy = match policy {
        Ok(p) => p,
        Err(e) => return Outcome::Skipped(format!("does not solve: {e}")),
    };
    let what = path.display();
    let ron = policy.to_ron();
    let from_text = PolicyFile::from_ron("corpus", &ron).unwrap();
    let mut sizes = [policy.table.len(), ron.len(), 0, 0];
    for (k, format) in [(2, Format::Bin), (3, Format::Zst)] {
        let bytes = from_text.to_bytes(format);
        sizes[k] = bytes.len();
        let back = PolicyFile::from_bytes("corpus", bytes).unwrap();
        assert_eq!(back, policy, "{what} {format}");
        assert_eq!(back.to_ron(), ron, "{what}: RON -> {format} -> RON");
    }
    let zst = PolicyFile::from_bytes("corpus", policy.to_bytes(Format::Zst)).unwrap();
    let states: f64 = model
        .state_vars
        .iter()
        .map(|v| v.values.len() as f64)
        .product();
    if states > SIMULATED_STATES {
        return Outcome::Checked(sizes, false);
    }
    let sim = |m: Model, p: &PolicyFile| {
        let mut c = Controller::new(m, p).unwrap();
        // Short: exact belief tracking is slow on the largest models.
        let opts = SimOptions {
            episodes: 2,
            steps: 4,
            seed: 5,
        };
        simulate(&mut c, &opts, None).unwrap()
    };
    assert_eq!(sim(a, &from_text), sim(b, &zst), "{what}: simulations");
    Outcome::Checked(sizes, true)
}

#[test]
fn small_corpus_policies_round_trip() {
    let Some(corpus) = common::corpus() else {
        return;
    };
    let mut checked = 0;
    for rel in [
        "spudd/mv/coffee/coffee.cost.dat",
        "symbolic-perseus/coffee/coffee3po.txt",
        "ippc2011/pomdp/sysadmin_inst_pomdp__1.sperseus",
    ] {
        let path = corpus.join(rel);
        if !path.is_file() {
            println!("skipped: {rel} not in the corpus");
            continue;
        }
        match check(&path, 1.0) {
            Outcome::Checked(s, simulated) => {
                assert!(simulated, "{rel}");
                println!("{rel}: {s:?}");
                checked += 1;
            }
            Outcome::Skipped(why) => panic!("{rel}: {why}"),
        }
    }
    // A corpus without any of them is not a pass.
    assert!(
        checked > 0,
        "none of the three models is in {}",
        corpus.display()
    );
}

#[test]
#[ignore = "minutes: every corpus model (for the binary format's figures)"]
fn every_corpus_policy_round_trips() {
    let Some(corpus) = common::corpus() else {
        return;
    };
    let mut files = Vec::new();
    walk(&corpus, &mut files);
    let (mut checked, mut simulated, mut skipped) = (0, 0, 0);
    println!("model\tentries\tron\tbin\tzst\tsimulated");
    for path in files {
        let rel = path.strip_prefix(&corpus).unwrap().display().to_string();
        match check(&path, 3.0) {
            Outcome::Checked([n, ron, bin, zst], sim) => {
                checked += 1;
                simulated += usize::from(sim);
                println!("{rel}\t{n}\t{ron}\t{bin}\t{zst}\t{sim}");
            }
            Outcome::Skipped(why) => {
                skipped += 1;
                println!("{rel}\tskipped: {why}");
            }
        }
    }
    println!("{checked} models checked ({simulated} also simulated), {skipped} skipped");
    assert!(checked > 0);
}
