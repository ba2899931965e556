//! MDP solver benchmarks on corpus models (`../shared/models`): one full solve
//! (SPUDD value iteration with the file's settings) per sample, on a freshly
//! loaded model (loading is not timed).
//! - spudd/mv/factory/factory1.dat: infinite horizon, 45 iterations + policy sweep;
//! - ippc2011/mdp/sysadmin_inst_mdp__1.spudd: discount 1, horizon 40;
//!
//! each on one thread and on two (`--threads 2`: actions split between the
//! caller and a worker with its own copy of the model), side by side.
//!
//! `cargo bench --bench mdp`; prints a note and measures nothing when the corpus is
//! absent.

use std::path::PathBuf;
use std::time::Duration;

use criterion::{criterion_group, criterion_main, BatchSize, Criterion};
use sperseus::solve::mdp::{solve, MdpOptions};
use sperseus::solve::Limits;
use sperseus::Model;

const FILES: &[(&str, &str)] = &[
    ("factory1", "spudd/mv/factory/factory1.dat"),
    ("sysadmin_1", "ippc2011/mdp/sysadmin_inst_mdp__1.spudd"),
];

fn corpus() -> Option<PathBuf> {
    let p = PathBuf::from(concat!(env!("CARGO_MANIFEST_DIR"), "/../shared/models"));
    if p.is_dir() {
        Some(p)
    } else {
        println!("skipped: ../shared/models not found; no MDP benchmarks run");
        None
    }
}

fn benches(c: &mut Criterion) {
    let Some(root) = corpus() else {
        return;
    };
    let mut g = c.benchmark_group("mdp_solve");
    g.sample_size(10);
    g.measurement_time(Duration::from_secs(20));
    for &(name, rel) in FILES {
        let path = root.join(rel);
        let load = || Model::load(&path).unwrap_or_else(|d| panic!("{}", d.render()));
        for threads in [1, 2] {
            let opts = MdpOptions {
                threads,
                ..MdpOptions::default()
            };
            g.bench_function(format!("{name}/threads_{threads}"), |b| {
                b.iter_batched(
                    load,
                    |mut model| {
                        let sol = solve(&mut model, &opts, &Limits::default(), &mut |_| {})
                            .expect("solves");
                        assert!(sol.converged());
                        (model, sol)
                    },
                    BatchSize::PerIteration,
                )
            });
        }
    }
    g.finish();
}

criterion_group!(g, benches);
criterion_main!(g);
