//! Criterion benchmarks of the five add.md workloads at their reference sizes.
//! `cargo bench -p add` (the side-by-side JSON runner is the `workloads` example).

use add::workloads::*;
use criterion::{criterion_group, criterion_main, Criterion};

fn benches(c: &mut Criterion) {
    let mut g = c.benchmark_group("add");
    g.sample_size(10);
    g.bench_function("W1 wsum n=96 (one rep)", |b| b.iter(|| w1(96).unwrap()));
    g.bench_function("W2 maxplus n=24 k=16 500 rounds", |b| {
        b.iter(|| w2(24, 16, 500).unwrap())
    });
    g.bench_function("W3 sysadmin n=10", |b| b.iter(|| w3(10, 10, true).unwrap()));
    g.bench_function("W3 sysadmin n=12", |b| b.iter(|| w3(12, 10, true).unwrap()));
    g.bench_function("W4 matmul k=7 (product)", |b| {
        b.iter_batched(
            || w4_operands(7).unwrap(),
            |(mut m, a, bb, z)| m.mul_sum_out(a, bb, &z).unwrap(),
            criterion::BatchSize::LargeInput,
        )
    });
    g.bench_function("W4 matmul k=8 (product)", |b| {
        b.iter_batched(
            || w4_operands(8).unwrap(),
            |(mut m, a, bb, z)| m.mul_sum_out(a, bb, &z).unwrap(),
            criterion::BatchSize::LargeInput,
        )
    });
    g.bench_function("W5 ringpow k=10", |b| b.iter(|| w5(10, 8).unwrap()));
    g.finish();
}

criterion_group!(add_workloads, benches);
criterion_main!(add_workloads);
