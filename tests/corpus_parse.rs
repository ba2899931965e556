//! Parses every model file of the shared corpus (`../shared/models`, see its MANIFEST.md).
//!
//! Files the manifest says must be rejected (and three AVL files whose reward is on an observation
//! variable, which `format.md` makes an error) must fail with a diagnostic; all others must parse.
//! Per-file parse times are printed (`cargo test --release --test corpus_parse -- --nocapture`).

use sperseus::format::{parse_str, ErrorKind};
use std::path::{Path, PathBuf};
use std::time::Instant;

const CORPUS: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/../shared/models");

fn walk(dir: &Path, out: &mut Vec<PathBuf>) {
    let Ok(rd) = std::fs::read_dir(dir) else {
        return;
    };
    let mut entries: Vec<_> = rd.flatten().map(|e| e.path()).collect();
    entries.sort();
    for p in entries {
        if p.is_dir() {
            if p.file_name().is_some_and(|n| n == "reference-outputs") {
                continue;
            }
            walk(&p, out);
        } else if p.file_name().is_some_and(|n| n != "MANIFEST.md") {
            out.push(p);
        }
    }
}

/// Expected rejection for a corpus-relative path, if any.
fn expected_rejection(rel: &str) -> Option<Option<ErrorKind>> {
    if rel.starts_with("spudd/mv/sand/nonstandard/") {
        return Some(None);
    }
    match rel {
        "symbolic-perseus/avl/reward_func_alternative.txt"
        | "symbolic-perseus/avl/studentsBehaviors.txt" => Some(None),
        // Reward on an observation variable: the manifest names AVL_simple_bu.txt; AVL.txt,
        // AVL_simple_error.txt and AVL_simple_runs.txt have the same defect (`reward (correct_answer ...)`
        // where `correct_answer` is declared under `observations`), which format.md makes an error.
        "symbolic-perseus/avl/AVL_simple_bu.txt"
        | "symbolic-perseus/avl/AVL.txt"
        | "symbolic-perseus/avl/AVL_simple_error.txt"
        | "symbolic-perseus/avl/AVL_simple_runs.txt" => Some(Some(ErrorKind::RewardOnObservation)),
        _ => None,
    }
}

#[test]
fn corpus_parses() {
    let root = Path::new(CORPUS);
    if !root.is_dir() {
        println!("skipped: ../shared/models not found");
        return;
    }
    let mut files = Vec::new();
    walk(root, &mut files);
    assert!(!files.is_empty(), "corpus folder is empty");
    let mut failures = Vec::new();
    let mut times = Vec::new();
    for path in &files {
        let rel = path
            .strip_prefix(root)
            .unwrap()
            .to_string_lossy()
            .replace('\\', "/");
        let bytes = std::fs::read(path).unwrap();
        let t0 = Instant::now();
        let result = std::panic::catch_unwind(|| parse_str(&rel, &bytes));
        let dt = t0.elapsed();
        times.push((dt, bytes.len(), rel.clone()));
        let Ok(result) = result else {
            failures.push(format!("{rel}: PANIC"));
            continue;
        };
        match (expected_rejection(&rel), result) {
            (None, Ok(m)) => {
                println!(
                    "ok       {:>9.3} ms {:>8} B  {rel}: {} state vars, {} obs vars, {} actions, {} dds, {} warnings",
                    dt.as_secs_f64() * 1e3,
                    bytes.len(),
                    m.state_vars.len(),
                    m.obs_vars.len(),
                    m.actions.len(),
                    m.dds.len(),
                    m.warnings.len()
                );
            }
            (None, Err(e)) => failures.push(format!("{rel}: unexpected error\n{}", e.render())),
            (Some(_), Ok(_)) => failures.push(format!("{rel}: parsed but must be rejected")),
            (Some(kind), Err(e)) => {
                println!(
                    "rejected {:>9.3} ms {rel}:\n{}",
                    dt.as_secs_f64() * 1e3,
                    e.render()
                );
                if e.line < 1 || e.column < 1 {
                    failures.push(format!("{rel}: error without a position"));
                }
                if let Some(k) = kind {
                    if e.kind != k {
                        failures.push(format!(
                            "{rel}: expected {k:?}, got {:?}\n{}",
                            e.kind,
                            e.render()
                        ));
                    }
                }
            }
        }
    }
    times.sort_by_key(|t| std::cmp::Reverse(t.1));
    println!("largest files:");
    for (dt, len, rel) in times.iter().take(5) {
        println!("  {:>9.3} ms {:>8} B  {rel}", dt.as_secs_f64() * 1e3, len);
    }
    assert!(
        failures.is_empty(),
        "{} failures:\n{}",
        failures.len(),
        failures.join("\n\n")
    );
}
