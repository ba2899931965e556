//! `Manager::multiply_sum_out_merging` (leaves of intermediate results merged
//! inside the eliminations) on random value functions and CPT-like factors
//! (seeded): with `eps = 0` it is `multiply_sum_out` exactly; otherwise the
//! result is within the returned error of the exact one at every assignment.

mod common;

use add::{Add, Manager, Var};
use common::assignments;
use rand::rngs::StdRng;
use rand::seq::SliceRandom;
use rand::{Rng, SeedableRng};

/// A conditional distribution of `child` given a random subset of `parents`
/// (random positive weights, normalised over `child`).
fn random_cpt(m: &mut Manager, rng: &mut StdRng, child: Var, parents: &[Var]) -> Add {
    let mut vars: Vec<Var> = parents
        .iter()
        .copied()
        .filter(|_| rng.gen_bool(0.5))
        .collect();
    vars.push(child);
    let k = m.arity(child);
    let rows: usize = vars[..vars.len() - 1].iter().map(|&v| m.arity(v)).product();
    let mut table = Vec::with_capacity(rows * k);
    for _ in 0..rows {
        let w: Vec<f64> = (0..k).map(|_| rng.gen_range(0.05..1.0)).collect();
        let t: f64 = w.iter().sum();
        table.extend(w.iter().map(|x| x / t));
    }
    m.from_dense(&vars, &table).unwrap()
}

#[test]
fn merging_inside_eliminations_stays_within_its_error() {
    let mut merged_somewhere = false;
    for seed in 0..30 {
        let mut rng = StdRng::seed_from_u64(7100 + seed);
        let mut m = Manager::new();
        let cur: Vec<Var> = (0..rng.gen_range(1..=3))
            .map(|i| m.new_var(&format!("c{i}"), rng.gen_range(2..=3)).unwrap())
            .collect();
        let next: Vec<Var> = (0..rng.gen_range(2..=4))
            .map(|i| m.new_var(&format!("y{i}"), rng.gen_range(2..=3)).unwrap())
            .collect();
        // The value: distinct random leaves over every next variable and some
        // current ones.
        let mut fv: Vec<Var> = next.clone();
        fv.extend(cur.iter().copied().filter(|_| rng.gen_bool(0.5)));
        fv.sort_by_key(|v| v.index());
        let size: usize = fv.iter().map(|&v| m.arity(v)).product();
        let table: Vec<f64> = (0..size).map(|_| rng.gen_range(-5.0..5.0)).collect();
        let f = m.from_dense(&fv, &table).unwrap();
        let mut factors = vec![f];
        for &y in &next {
            factors.push(random_cpt(&mut m, &mut rng, y, &cur));
        }
        let mut order = next.clone();
        order.shuffle(&mut rng);
        let exact = m.multiply_sum_out(&factors, &order).unwrap();
        let (same, none) = m.multiply_sum_out_merging(&factors, &order, 0.0).unwrap();
        assert_eq!(same, exact, "seed {seed}: eps 0 is the exact elimination");
        assert_eq!(none, 0.0);
        for eps in [0.05, 0.3, 2.0] {
            let (approx, err) = m.multiply_sum_out_merging(&factors, &order, eps).unwrap();
            assert!(
                err <= eps * order.len() as f64 + 1e-12,
                "seed {seed} eps {eps}: error {err} over {} merges",
                order.len()
            );
            merged_somewhere |= err > 0.0;
            for a in assignments(&m, &cur) {
                let (x, y) = (m.eval(exact, &a).unwrap(), m.eval(approx, &a).unwrap());
                assert!(
                    (x - y).abs() <= err + 1e-9,
                    "seed {seed} eps {eps}: |{x} - {y}| > reported {err}"
                );
            }
        }
    }
    assert!(merged_somewhere, "no case merged anything");
    let mut m = Manager::new();
    let x = m.new_var("x", 2).unwrap();
    let one = m.one();
    assert!(m.multiply_sum_out_merging(&[one], &[x], -1.0).is_err());
    assert!(m.multiply_sum_out_merging(&[one], &[x], f64::NAN).is_err());
}
