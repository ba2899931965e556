//! Bucket elimination on diagrams against dense tables, side by side, on a
//! back-projection-like workload: a value with distinct leaves over `n` next
//! variables (values 2 or 3), one CPT per next variable given it and its
//! neighbour's current variable, and a binary observation of the last next
//! variable. `cargo bench -p add --bench dense`.

use add::{Add, Manager, Var};
use criterion::{criterion_group, criterion_main, BatchSize, Criterion};

struct Workload {
    m: Manager,
    next: Vec<Var>,
    value: Vec<f64>,
    factors: Vec<Add>,
}

fn workload(n: usize) -> Workload {
    let mut m = Manager::new();
    let (mut cur, mut next) = (Vec::new(), Vec::new());
    for i in 0..n {
        let k = 2 + i % 2;
        cur.push(m.new_var(&format!("x{i}"), k).unwrap());
        next.push(m.new_var(&format!("x{i}'"), k).unwrap());
    }
    let obs = m.new_var("o", 2).unwrap();
    let mut factors = Vec::new();
    for i in 0..n {
        let j = (i + 1) % n;
        let mut vars = vec![cur[i], cur[j], next[i]];
        vars.sort_by_key(|v| v.index());
        let size: usize = vars.iter().map(|&v| m.arity(v)).product();
        // Deterministic positive weights (not normalised: the cost is the same).
        let t: Vec<f64> = (0..size)
            .map(|e| 0.1 + ((e * 7 + i * 3) % 11) as f64 / 11.0)
            .collect();
        factors.push(m.from_dense(&vars, &t).unwrap());
    }
    let last = next[n - 1];
    let o = m
        .from_dense(
            &[last, obs],
            &vec![0.8, 0.2, 0.3, 0.7, 0.5, 0.5][..2 * m.arity(last)],
        )
        .unwrap();
    factors.push(o);
    let len: usize = next.iter().map(|&v| m.arity(v)).product();
    let value = (0..len).map(|e| (e as f64 * 0.37).sin() * 10.0).collect();
    Workload {
        m,
        next,
        value,
        factors,
    }
}

fn benches(c: &mut Criterion) {
    let mut g = c.benchmark_group("elimination");
    g.sample_size(20);
    for n in [7, 9] {
        let order = |w: &Workload| -> Vec<Var> { w.next.iter().rev().copied().collect() };
        for (name, range) in [("diagrams", (0, 0)), ("dense", (0, usize::MAX))] {
            // A fresh manager per sample: the computed table would otherwise
            // answer the repeated elimination.
            g.bench_function(format!("n={n}/multiply_sum_out/{name}"), |b| {
                b.iter_batched(
                    || {
                        let mut w = workload(n);
                        w.m.set_dense_range(range.0, range.1);
                        let alpha = w.m.from_dense(&w.next, &w.value).unwrap();
                        let mut all = vec![alpha];
                        all.extend_from_slice(&w.factors);
                        let order = order(&w);
                        (w, all, order)
                    },
                    |(mut w, all, order)| w.m.multiply_sum_out(&all, &order).unwrap(),
                    BatchSize::LargeInput,
                )
            });
        }
        let mut w = workload(n);
        let order = order(&w);
        let e =
            w.m.dense_eliminator(Some(&w.next), &w.factors, &order, None, usize::MAX)
                .unwrap()
                .expect("no limit");
        g.bench_function(format!("n={n}/eliminator/one run"), |b| {
            b.iter(|| w.m.run_dense(&e, &w.value).unwrap())
        });
        let inputs: Vec<Vec<f64>> = (0..16)
            .map(|k| w.value.iter().map(|x| x + k as f64).collect())
            .collect();
        let refs: Vec<&[f64]> = inputs.iter().map(Vec::as_slice).collect();
        g.bench_function(format!("n={n}/eliminator/16 runs one by one"), |b| {
            b.iter(|| {
                for x in &refs {
                    w.m.run_dense(&e, x).unwrap();
                }
            })
        });
        g.bench_function(format!("n={n}/eliminator/16 runs batched"), |b| {
            b.iter(|| w.m.run_dense_batch(&e, &refs).unwrap())
        });
    }
    g.finish();
}

criterion_group!(dense, benches);
criterion_main!(dense);
