//! Dense eliminations (`Manager::dense_eliminator`, `run_dense`) and tabulated
//! frontiers (`FrontierPlan::tabulate`, `expect_table`) against the diagram
//! operations they stand in for, on seeded random functions.

mod common;

use add::{AddError, Manager, Var};
use common::*;
use rand::rngs::StdRng;
use rand::seq::SliceRandom;
use rand::{Rng, SeedableRng};

const POOL: [f64; 8] = [-2.0, -1.0, -0.5, 0.0, 0.5, 1.0, 2.0, 3.0];

/// `run_dense` with a random input table equals `multiply_sum_out` with the
/// input as a diagram, over the result's variables and over a superset.
#[test]
fn eliminator_matches_multiply_sum_out() {
    let mut compiled = 0;
    for seed in 0..40u64 {
        let mut rng = StdRng::seed_from_u64(9100 + seed);
        let mut m = Manager::new();
        m.set_dense_range(0, 0);
        let s = Space::random(&mut m, &mut rng, 4, 8);
        // The input: a table over a random sorted set of variables.
        let mut input_vars = s.random_vars(&mut rng, 1, 4);
        input_vars.sort_unstable();
        let iv: Vec<Var> = s.vars_of(&input_vars);
        let len: usize = iv.iter().map(|&v| m.arity(v)).product();
        let input: Vec<f64> = (0..len).map(|_| rng.gen_range(-3.0..3.0)).collect();
        let as_diagram = m.from_dense(&iv, &input).unwrap();
        let k = rng.gen_range(0..=3);
        let factors: Vec<_> = (0..k)
            .map(|_| s.random_add(&mut m, &mut rng, 3, &POOL).0)
            .collect();
        let mut order = s.random_vars(&mut rng, 0, 4);
        order.shuffle(&mut rng);
        let order = s.vars_of(&order);
        let mut all = vec![as_diagram];
        all.extend_from_slice(&factors);
        let want = m.multiply_sum_out(&all, &order).unwrap();
        let what = format!("seed {seed}");
        let Some(e) = m
            .dense_eliminator(Some(&iv), &factors, &order, None, usize::MAX)
            .unwrap()
        else {
            panic!("{what}: no eliminator without a limit");
        };
        compiled += 1;
        let got = m.run_dense(&e, &input).unwrap();
        let want_t = m.to_dense(want, e.vars()).unwrap();
        assert_eq!(got.len(), want_t.len(), "{what}");
        for (g, w) in got.iter().zip(&want_t) {
            assert!(close(*g, *w), "{what}: got {g}, want {w}");
        }
        // Over every variable: the same function, broadcast.
        let e = m
            .dense_eliminator(Some(&iv), &factors, &order, Some(&s.vars), usize::MAX)
            .unwrap()
            .expect("no limit");
        let got = m.run_dense(&e, &input).unwrap();
        let want_all = m.to_dense(want, &s.vars).unwrap();
        for (g, w) in got.iter().zip(&want_all) {
            assert!(close(*g, *w), "{what} (all variables): got {g}, want {w}");
        }
        // A wrong input length is refused.
        assert!(m.run_dense(&e, &input[1..]).is_err(), "{what}: short input");
        // A batch of inputs: each result bit for bit the single run's.
        let others: Vec<Vec<f64>> = (0..rng.gen_range(2..=5))
            .map(|_| (0..len).map(|_| rng.gen_range(-3.0..3.0)).collect())
            .collect();
        let refs: Vec<&[f64]> = others.iter().map(Vec::as_slice).collect();
        let batch = m.run_dense_batch(&e, &refs).unwrap();
        assert_eq!(batch.len(), refs.len(), "{what}: batch size");
        for (x, got) in refs.iter().zip(&batch) {
            let one = m.run_dense(&e, x).unwrap();
            let bits = |v: &[f64]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
            assert_eq!(bits(got), bits(&one), "{what}: batched run");
        }
    }
    assert_eq!(compiled, 40);
}

/// Tables that would pass the limit give no eliminator; unsorted variables and
/// results outside `over` are errors.
#[test]
fn eliminator_limits_and_errors() {
    let mut m = Manager::new();
    let s = Space::declare(&mut m, &[3, 3, 3, 3]);
    let table: Vec<f64> = (0..81).map(|i| i as f64).collect();
    let f = m.from_dense(&s.vars, &table).unwrap();
    assert!(m
        .dense_eliminator(None, &[f], &[s.vars[0]], None, 26)
        .unwrap()
        .is_none());
    assert!(m
        .dense_eliminator(None, &[f], &[s.vars[0]], None, 81)
        .unwrap()
        .is_some());
    let backwards = [s.vars[1], s.vars[0]];
    assert!(matches!(
        m.dense_eliminator(Some(&backwards), &[], &[], None, 81),
        Err(AddError::Invalid(_))
    ));
    assert!(matches!(
        m.dense_eliminator(None, &[f], &[s.vars[0]], Some(&s.vars[..2]), 81),
        Err(AddError::Invalid(_))
    ));
}

/// Infinities: the dense path keeps `0 * inf = 0` and refuses `inf - inf`, like
/// the diagram path.
#[test]
fn dense_and_diagram_paths_agree_on_infinities() {
    for limit in [0, usize::MAX] {
        let mut m = Manager::new();
        m.set_dense_range(0, limit);
        let x = m.new_var("x", 2).unwrap();
        let y = m.new_var("y", 2).unwrap();
        let inf = m
            .from_dense(&[x, y], &[f64::INFINITY, 1.0, 2.0, 3.0])
            .unwrap();
        let gate = m.from_dense(&[x], &[0.0, 1.0]).unwrap();
        let r = m.multiply_sum_out(&[inf, gate], &[x]).unwrap();
        assert_eq!(
            m.to_dense(r, &[y]).unwrap(),
            vec![2.0, 3.0],
            "limit {limit}"
        );
        let both = m
            .from_dense(&[x, y], &[f64::INFINITY, 1.0, f64::NEG_INFINITY, 3.0])
            .unwrap();
        let e = m.multiply_sum_out(&[both, gate], &[y]);
        assert!(e.is_ok(), "limit {limit}: no sum of opposite infinities");
        let e = m.multiply_sum_out(&[both], &[x]);
        assert_eq!(e, Err(AddError::NaN), "limit {limit}");
    }
}

/// `expect_table` equals the frontier combination with each frontier diagram
/// tabulated, and `E_b[f(., o)]` computed densely.
#[test]
fn tabulated_frontier_matches_combination() {
    for seed in 0..30u64 {
        let mut rng = StdRng::seed_from_u64(9300 + seed);
        let mut m = Manager::new();
        let s = Space::random(&mut m, &mut rng, 3, 7);
        // The last one or two variables play the observations.
        let n_obs = rng.gen_range(1..=2).min(s.n() - 1);
        let (state, obs) = s.vars.split_at(s.n() - n_obs);
        let (f, df) = s.random_add(&mut m, &mut rng, 5, &POOL);
        let Some(mut plan) = m.frontier_plan(f, state).unwrap() else {
            panic!("seed {seed}: the observations are at the bottom");
        };
        plan.tabulate(&m, obs).unwrap();
        let marg: Vec<Vec<f64>> = s
            .arities
            .iter()
            .map(|&a| {
                let w: Vec<f64> = (0..a).map(|_| rng.gen_range(0.0..1.0)).collect();
                let t: f64 = w.iter().sum();
                w.iter().map(|x| x / t).collect()
            })
            .collect();
        let mut weights = vec![Vec::new(); m.var_count()];
        for (i, &v) in state.iter().enumerate() {
            weights[v.index()] = marg[i].clone();
        }
        let j: usize = obs.iter().map(|&v| m.arity(v)).product();
        let mut got = vec![0.0; j];
        plan.expect_table(&weights, &mut got).unwrap();
        // Dense: sum over state assignments of prod marginals * f.
        let mut want = vec![0.0; j];
        for (idx, &f_at) in df.iter().enumerate() {
            let a = s.assignment(idx);
            let p: f64 = (0..state.len()).map(|i| marg[i][a[i]]).product();
            let o = (state.len()..s.n()).fold(0, |o, i| o * s.arities[i] + a[i]);
            want[o] += p * f_at;
        }
        for (g, w) in got.iter().zip(&want) {
            assert!(
                (g - w).abs() <= 1e-9 * w.abs().max(1.0),
                "seed {seed}: {g} vs {w}"
            );
        }
        let mut short = vec![0.0; j + 1];
        assert!(plan.expect_table(&weights, &mut short).is_err());
    }
}

/// `to_sparse` lists exactly the nonzero entries of `to_dense`, in index
/// order, for random functions with many zeros (shared operands, products and
/// sums of them) over random variable orders, supersets of the support included.
#[test]
fn sparse_tables_are_the_nonzero_dense_entries() {
    const ZEROS: [f64; 8] = [0.0, 0.0, 0.0, 0.0, 0.5, 1.0, -2.0, 3.0];
    let mut entries = 0usize;
    for seed in 0..60u64 {
        let mut rng = StdRng::seed_from_u64(9700 + seed);
        let mut m = Manager::new();
        let s = Space::random(&mut m, &mut rng, 2, 7);
        let f = s.random_add(&mut m, &mut rng, 3, &ZEROS).0;
        let g = s.random_add(&mut m, &mut rng, 3, &ZEROS).0;
        let fg = m.times(f, g).unwrap();
        let sum = m.plus(fg, f).unwrap();
        for h in [f, fg, sum] {
            let mut order: Vec<usize> = (0..s.vars.len()).collect();
            order.shuffle(&mut rng);
            let vars = s.vars_of(&order);
            let dense = m.to_dense(h, &vars).unwrap();
            let want: Vec<(usize, f64)> = dense
                .iter()
                .enumerate()
                .filter(|e| *e.1 != 0.0)
                .map(|(i, &x)| (i, x))
                .collect();
            let got = m.to_sparse(h, &vars, usize::MAX).unwrap().unwrap();
            assert_eq!(got, want, "seed {seed}");
            // A limit below the count gives up; at the count, all.
            if let Some(n) = want.len().checked_sub(1) {
                assert_eq!(m.to_sparse(h, &vars, n).unwrap(), None, "seed {seed}");
            }
            assert_eq!(
                m.to_sparse(h, &vars, want.len()).unwrap(),
                Some(want),
                "seed {seed}"
            );
            entries += got.len();
        }
        // A variable the function depends on, left out: an error, as to_dense.
        let support = m.support(sum).unwrap();
        if let Some(&v) = support.first() {
            let rest: Vec<Var> = s.vars.iter().copied().filter(|&w| w != v).collect();
            assert!(m.to_sparse(sum, &rest, usize::MAX).is_err(), "seed {seed}");
        }
    }
    assert!(
        entries > 1000,
        "the functions had too few nonzero entries: {entries}"
    );
}
