//! `Manager::max_abs_difference` and `Manager::leaf_range` against dense
//! evaluation on random diagrams (seeded), with shared sub-diagrams (the second
//! operand is often built from the first) and equal infinities.

mod common;

use add::Manager;
use common::Space;
use rand::rngs::StdRng;
use rand::{Rng, SeedableRng};

#[test]
fn distance_and_leaf_range_match_dense() {
    let pool = [-3.0, -1.0, 0.0, 0.25, 1.0, 2.0, 7.5];
    for seed in 0..60 {
        let mut rng = StdRng::seed_from_u64(9300 + seed);
        let mut m = Manager::new();
        let sp = Space::random(&mut m, &mut rng, 1, 5);
        let (f, fd) = sp.random_add(&mut m, &mut rng, 4, &pool);
        let (g, gd) = if rng.gen_bool(0.4) {
            // f with one more term on part of the space: much shared structure.
            let (h, hd) = sp.random_add(&mut m, &mut rng, 2, &pool);
            let g = m.max(f, h).unwrap();
            let gd: Vec<f64> = fd.iter().zip(&hd).map(|(a, b)| a.max(*b)).collect();
            (g, gd)
        } else {
            sp.random_add(&mut m, &mut rng, 4, &pool)
        };
        let want = fd
            .iter()
            .zip(&gd)
            .map(|(a, b)| (a - b).abs())
            .fold(0.0, f64::max);
        assert_eq!(m.max_abs_difference(f, g).unwrap(), want, "seed {seed}");
        assert_eq!(m.max_abs_difference(g, f).unwrap(), want, "seed {seed}");
        assert_eq!(m.max_abs_difference(f, f).unwrap(), 0.0);
        // The same as building the difference.
        let d = m.minus(f, g).unwrap();
        let (lo, hi) = m.leaf_range(d).unwrap();
        assert_eq!(lo.abs().max(hi.abs()), want, "seed {seed}");
        let lo_d = fd.iter().copied().fold(f64::INFINITY, f64::min);
        let hi_d = fd.iter().copied().fold(f64::NEG_INFINITY, f64::max);
        assert_eq!(m.leaf_range(f).unwrap(), (lo_d, hi_d), "seed {seed}");
        assert_eq!(m.leaf_min(f).unwrap(), lo_d);
        assert_eq!(m.leaf_max(f).unwrap(), hi_d);
    }
}

#[test]
fn equal_infinities_are_at_distance_zero() {
    let mut m = Manager::new();
    let x = m.new_var("x", 3).unwrap();
    let f = m.var_table(x, &[f64::INFINITY, 1.0, -2.0]).unwrap();
    let g = m.var_table(x, &[f64::INFINITY, 1.5, -2.0]).unwrap();
    assert_eq!(m.max_abs_difference(f, g).unwrap(), 0.5);
    let h = m.var_table(x, &[f64::NEG_INFINITY, 1.0, -2.0]).unwrap();
    assert_eq!(m.max_abs_difference(f, h).unwrap(), f64::INFINITY);
    assert_eq!(m.leaf_range(h).unwrap(), (f64::NEG_INFINITY, 1.0));
}
