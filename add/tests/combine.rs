//! The POMDP-backup operations (weighted frontiers, sums of pointwise maxima of
//! linear combinations, sum of products, downward approximation) against dense
//! computations on random diagrams (seeded).

mod common;

use add::{Add, Manager, Var};
use common::assignments;
use rand::rngs::StdRng;
use rand::{Rng, SeedableRng};

/// `top` variables (the "state" part) above `bottom` ones (the "observation" part).
fn setup(rng: &mut StdRng) -> (Manager, Vec<Var>, Vec<Var>) {
    let mut m = Manager::new();
    let top: Vec<Var> = (0..4)
        .map(|i| m.new_var(&format!("s{i}"), rng.gen_range(2..4)).unwrap())
        .collect();
    let bottom: Vec<Var> = (0..3)
        .map(|i| m.new_var(&format!("o{i}"), rng.gen_range(2..4)).unwrap())
        .collect();
    (m, top, bottom)
}

fn size(m: &Manager, vs: &[Var]) -> usize {
    vs.iter().map(|&v| m.arity(v)).product()
}

fn random_add(m: &mut Manager, rng: &mut StdRng, vars: &[Var]) -> (Add, Vec<f64>) {
    let n = size(m, vars);
    let table: Vec<f64> = (0..n)
        .map(|_| f64::from(rng.gen_range(0..5u8)) * 0.25)
        .collect();
    (m.from_dense(vars, &table).unwrap(), table)
}

fn marginals(m: &Manager, rng: &mut StdRng, vars: &[Var]) -> Vec<Vec<f64>> {
    let mut w = vec![Vec::new(); m.var_count()];
    for &v in vars {
        let raw: Vec<f64> = (0..m.arity(v)).map(|_| rng.gen_range(0.0..1.0)).collect();
        let t: f64 = raw.iter().sum();
        w[v.index()] = raw.iter().map(|x| x / t).collect();
    }
    w
}

/// Row-major index of an assignment of `vars` (first most significant).
fn index(m: &Manager, vars: &[Var], a: &[usize]) -> usize {
    vars.iter()
        .fold(0, |acc, &v| acc * m.arity(v) + a[v.index()])
}

#[test]
fn frontier_and_sum_of_max_match_dense() {
    for seed in 0..20 {
        let mut rng = StdRng::seed_from_u64(seed);
        let (mut m, top, bottom) = setup(&mut rng);
        let all: Vec<Var> = top.iter().chain(&bottom).copied().collect();
        let w = marginals(&m, &mut rng, &top);
        let k = rng.gen_range(1..4);
        let mut combos = Vec::new();
        let mut dense_h = Vec::new();
        for _ in 0..k {
            let (g, table) = random_add(&mut m, &mut rng, &all);
            // Dense h(o) = sum_s prod w(s) g(s, o).
            let mut h = vec![0.0; size(&m, &bottom)];
            for a in assignments(&m, &all) {
                let p: f64 = top.iter().map(|v| w[v.index()][a[v.index()]]).product();
                h[index(&m, &bottom, &a)] += p * table[index(&m, &all, &a)];
            }
            let c1 = m
                .weighted_frontier(g, &top, &w)
                .unwrap()
                .expect("state vars above");
            let plan = m.frontier_plan(g, &top).unwrap().expect("state vars above");
            let c2 = plan.combination(&w);
            for c in [&c1, &c2] {
                for a in assignments(&m, &bottom) {
                    let v: f64 = c.iter().map(|&(f, x)| x * m.eval(f, &a).unwrap()).sum();
                    assert!((v - h[index(&m, &bottom, &a)]).abs() < 1e-12, "seed {seed}");
                }
            }
            let ws = m.weighted_sum_out(g, &top, &w).unwrap();
            for a in assignments(&m, &bottom) {
                assert!((m.eval(ws, &a).unwrap() - h[index(&m, &bottom, &a)]).abs() < 1e-12);
            }
            combos.push(c2);
            dense_h.push(h);
        }
        let (total, argmax) = m.sum_of_max_combination(&combos, &bottom).unwrap();
        let mut expect = 0.0;
        for a in assignments(&m, &bottom) {
            let i = index(&m, &bottom, &a);
            let (best, val) =
                dense_h
                    .iter()
                    .enumerate()
                    .fold((0, f64::NEG_INFINITY), |b, (kk, h)| {
                        if h[i] > b.1 {
                            (kk, h[i])
                        } else {
                            b
                        }
                    });
            expect += val;
            let chosen = m.eval(argmax, &a).unwrap() as usize;
            assert!(
                (dense_h[chosen][i] - val).abs() < 1e-12,
                "seed {seed}: argmax {chosen} vs {best}"
            );
        }
        assert!(
            (total - expect).abs() < 1e-9,
            "seed {seed}: {total} vs {expect}"
        );
    }
}

#[test]
fn sum_of_product_matches_dense() {
    for seed in 0..20 {
        let mut rng = StdRng::seed_from_u64(100 + seed);
        let (mut m, top, bottom) = setup(&mut rng);
        let all: Vec<Var> = top.iter().chain(&bottom).copied().collect();
        // Operands over random subsets, summed over all variables.
        let fv: Vec<Var> = all.iter().copied().filter(|_| rng.gen_bool(0.6)).collect();
        let gv: Vec<Var> = all.iter().copied().filter(|_| rng.gen_bool(0.6)).collect();
        let (f, _) = random_add(&mut m, &mut rng, &fv);
        let (g, _) = random_add(&mut m, &mut rng, &gv);
        let mut expect = 0.0;
        for a in assignments(&m, &all) {
            expect += m.eval(f, &a).unwrap() * m.eval(g, &a).unwrap();
        }
        let got = m.sum_of_product(f, g, &all).unwrap();
        assert!(
            (got - expect).abs() < 1e-9 * expect.abs().max(1.0),
            "seed {seed}: {got} vs {expect}"
        );
        // Same as the fused diagram operation.
        let fused = m.mul_sum_out(f, g, &all).unwrap();
        assert!(
            (m.constant_value(fused).unwrap().unwrap() - got).abs() < 1e-9 * got.abs().max(1.0)
        );
        // A variable outside the summed set is an error, not a wrong number.
        if let Some(&v) = fv.first() {
            let rest: Vec<Var> = all.iter().copied().filter(|&x| x != v).collect();
            assert!(m.sum_of_product(f, m.one(), &rest).is_err());
        }
    }
}

#[test]
fn approximate_down_stays_below_within_eps() {
    for seed in 0..20 {
        let mut rng = StdRng::seed_from_u64(200 + seed);
        let (mut m, top, bottom) = setup(&mut rng);
        let all: Vec<Var> = top.iter().chain(&bottom).copied().collect();
        let n = size(&m, &all);
        let table: Vec<f64> = (0..n).map(|_| rng.gen_range(-3.0..3.0)).collect();
        let f = m.from_dense(&all, &table).unwrap();
        let eps = rng.gen_range(0.01..0.5);
        let (g, err) = m.approximate_down(f, eps).unwrap();
        assert!(err <= eps);
        for a in assignments(&m, &all) {
            let (x, y) = (m.eval(f, &a).unwrap(), m.eval(g, &a).unwrap());
            assert!(y <= x && x - y <= eps + 1e-15, "seed {seed}: {y} vs {x}");
        }
        assert!(m.leaf_count(g).unwrap() <= m.leaf_count(f).unwrap());
    }
}
