//! Loading benchmarks on the largest corpus files (`../shared/models`): `Model::load` (read, parse,
//! resolve and compile to ADDs) and `format::parse_file` (read, parse, resolve only).
//!
//! `cargo bench --bench load`; prints a note and measures nothing when the corpus is absent.
//! Targets: the ~1 MB files load in well under a second, traffic_inst_pomdp__1 (over 60 s with the
//! Java parser) in under 2 s.

use std::path::{Path, PathBuf};
use std::time::Duration;

use criterion::{criterion_group, criterion_main, BenchmarkId, Criterion};
use sperseus::Model;

const FILES: &[&str] = &[
    "ippc2011/pomdp/elevators_inst_pomdp__3.sperseus",
    "ippc2011/pomdp/game_of_life_inst_pomdp__3.sperseus",
    "ippc2011/pomdp/traffic_inst_pomdp__1.sperseus",
    "spudd/mv/factory/factory3.dat",
];

fn corpus() -> Option<PathBuf> {
    let p = PathBuf::from(concat!(env!("CARGO_MANIFEST_DIR"), "/../shared/models"));
    if p.is_dir() {
        Some(p)
    } else {
        println!("skipped: ../shared/models not found; no load benchmarks run");
        None
    }
}

fn short_name(rel: &str) -> &str {
    Path::new(rel)
        .file_name()
        .and_then(|n| n.to_str())
        .unwrap_or(rel)
}

fn benches(c: &mut Criterion) {
    let Some(root) = corpus() else {
        return;
    };
    let files: Vec<(String, PathBuf)> = FILES
        .iter()
        .map(|rel| (short_name(rel).to_string(), root.join(rel)))
        .filter(|(_, p)| {
            let ok = p.is_file();
            if !ok {
                println!("skipped: {} not found", p.display());
            }
            ok
        })
        .collect();
    // Fail early, outside the timing loops, if a file does not load.
    for (_, p) in &files {
        if let Err(d) = Model::load(p) {
            panic!("{}", d.render());
        }
    }

    let mut g = c.benchmark_group("load");
    g.sample_size(10)
        .warm_up_time(Duration::from_millis(500))
        .measurement_time(Duration::from_secs(2));
    for (name, p) in &files {
        g.bench_with_input(BenchmarkId::from_parameter(name), p, |b, p| {
            b.iter(|| Model::load(p).expect("loads"))
        });
    }
    g.finish();

    let mut g = c.benchmark_group("parse");
    g.sample_size(10)
        .warm_up_time(Duration::from_millis(500))
        .measurement_time(Duration::from_secs(2));
    for (name, p) in &files {
        g.bench_with_input(BenchmarkId::from_parameter(name), p, |b, p| {
            b.iter(|| sperseus::format::parse_file(p).expect("parses"))
        });
    }
    g.finish();
}

criterion_group!(g, benches);
criterion_main!(g);
