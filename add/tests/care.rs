//! `Manager::simplify_on` against dense evaluation (seeded): the result agrees
//! with the diagram on the care set, is never larger, and is reused by later
//! operations on shared operands.

mod common;

use add::{Manager, UnaryOp};
use common::Space;
use rand::rngs::StdRng;
use rand::{Rng, SeedableRng};

#[test]
fn simplified_diagrams_agree_on_the_care_set() {
    let pool = [-2.0, 0.0, 0.5, 1.0, 3.0, 4.25];
    let mut shrunk = 0;
    for seed in 0..120 {
        let mut rng = StdRng::seed_from_u64(7100 + seed);
        let mut m = Manager::new();
        let sp = Space::random(&mut m, &mut rng, 2, 6);
        let (f, fd) = sp.random_add(&mut m, &mut rng, 6, &pool);
        // Care sets: a thresholded random function (often with few states),
        // sometimes a product of two, so they test variables f does not.
        let (c, cd) = sp.random_add(&mut m, &mut rng, 5, &pool);
        let (mut care, mut cared) = if rng.gen_bool(0.5) {
            (
                m.threshold(c, 3.0).unwrap(),
                cd.iter()
                    .map(|&x| (x >= 3.0) as u8 as f64)
                    .collect::<Vec<_>>(),
            )
        } else {
            (c, cd.clone())
        };
        if rng.gen_bool(0.3) {
            let (d, dd) = sp.random_add(&mut m, &mut rng, 3, &pool);
            care = m.times(care, d).unwrap();
            cared = cared.iter().zip(&dd).map(|(a, b)| a * b).collect();
        }
        let g = m.simplify_on(f, care).unwrap();
        let gd = m.to_dense(g, &sp.vars).unwrap();
        for i in 0..sp.size {
            if cared[i] != 0.0 {
                assert_eq!(gd[i], fd[i], "seed {seed} at {:?}", sp.assignment(i));
            }
        }
        let (nf, ng) = (m.node_count(f).unwrap(), m.node_count(g).unwrap());
        assert!(ng <= nf, "seed {seed}: {ng} nodes from {nf}");
        shrunk += usize::from(ng < nf);
        // Shared operands: the simplified diagram in later operations equals f
        // there too, and simplifying again changes nothing on the care set.
        let h = m.plus(g, f).unwrap();
        let hd = m.to_dense(h, &sp.vars).unwrap();
        let again = m.simplify_on(h, care).unwrap();
        let ad = m.to_dense(again, &sp.vars).unwrap();
        for i in 0..sp.size {
            if cared[i] != 0.0 {
                assert_eq!(hd[i], 2.0 * fd[i], "seed {seed}");
                assert_eq!(ad[i], 2.0 * fd[i], "seed {seed}");
            }
        }
        // The whole space cares: f itself; no state cares: f itself.
        let one = m.one();
        assert_eq!(m.simplify_on(f, one).unwrap(), f);
        let zero = m.zero();
        assert_eq!(m.simplify_on(f, zero).unwrap(), f);
        // A care set of one assignment: a constant, f's value there.
        let i = rng.gen_range(0..sp.size);
        let a = sp.assignment(i);
        let mut point = m.one();
        for (v, &x) in sp.vars.iter().zip(&a) {
            let ind = m.indicator(*v, x).unwrap();
            point = m.times(point, ind).unwrap();
        }
        let p = m.simplify_on(f, point).unwrap();
        assert_eq!(m.node_count(p).unwrap(), 1, "seed {seed}");
        assert_eq!(m.eval(p, &a).unwrap(), fd[i]);
        let nz = m.unary(UnaryOp::NonZero, care).unwrap();
        assert_eq!(
            m.simplify_on(f, nz).unwrap(),
            g,
            "seed {seed}: values of care"
        );
    }
    assert!(shrunk >= 20, "only {shrunk} of 120 shrank");
}

/// `and_exists` is `max_vars f * g` on 0/1 diagrams, and interleaves with the
/// other operations on shared operands.
#[test]
fn and_exists_matches_dense() {
    let pool = [0.0, 1.0];
    for seed in 0..80 {
        let mut rng = StdRng::seed_from_u64(7300 + seed);
        let mut m = Manager::new();
        let sp = Space::random(&mut m, &mut rng, 2, 6);
        let (f, fd) = sp.random_add(&mut m, &mut rng, 5, &pool);
        let (g, gd) = if rng.gen_bool(0.3) {
            // Shares f's structure.
            let (h, hd) = sp.random_add(&mut m, &mut rng, 3, &pool);
            let g = m.max(f, h).unwrap();
            (g, fd.iter().zip(&hd).map(|(a, b)| a.max(*b)).collect())
        } else {
            sp.random_add(&mut m, &mut rng, 5, &pool)
        };
        let vars = sp.random_vars(&mut rng, 0, 4);
        let vs: Vec<_> = vars.iter().map(|&v| sp.vars[v]).collect();
        let r = m.and_exists(f, g, &vs).unwrap();
        let prod: Vec<f64> = fd.iter().zip(&gd).map(|(a, b)| a * b).collect();
        let want = sp.abstract_vars(add::AbstractOp::Max, &prod, &vars);
        common::check(&m, &sp, r, &want, &format!("seed {seed}"));
        let p = m.times(f, g).unwrap();
        assert_eq!(m.max_out(p, &vs).unwrap(), r, "seed {seed}: canonical");
    }
}

/// `multiply_sum_out_on`: exact on the care set; a care set that mentions an
/// eliminated variable is refused.
#[test]
fn eliminations_on_a_care_set() {
    for seed in 0..40 {
        let mut rng = StdRng::seed_from_u64(7400 + seed);
        let mut m = Manager::new();
        let sp = Space::random(&mut m, &mut rng, 3, 6);
        let pool = [-1.0, 0.0, 0.5, 2.0, 3.0];
        let n = sp.n();
        let elim: Vec<usize> = (n / 2..n).collect();
        let keep: Vec<usize> = (0..n / 2).collect();
        let mut factors = Vec::new();
        let mut dense = sp.constant(1.0);
        for _ in 0..3 {
            let (f, fd) = sp.random_add(&mut m, &mut rng, 4, &pool);
            factors.push(f);
            dense = dense.iter().zip(&fd).map(|(a, b)| a * b).collect();
        }
        let order: Vec<_> = elim.iter().map(|&v| sp.vars[v]).collect();
        let exact = m.multiply_sum_out(&factors, &order).unwrap();
        let want = sp.abstract_vars(add::AbstractOp::Sum, &dense, &elim);
        common::check(&m, &sp, exact, &want, "exact");
        // A care set over the kept variables.
        let (c, cd) = {
            let sup: Vec<usize> = keep.iter().copied().filter(|_| rng.gen_bool(0.7)).collect();
            let (small, d) = sp.random_on(&mut rng, &sup, &[0.0, 1.0]);
            let vs: Vec<_> = sup.iter().map(|&v| sp.vars[v]).collect();
            (m.from_dense(&vs, &small).unwrap(), d)
        };
        let (r, err) = m
            .multiply_sum_out_on(&factors, &order, 0.0, Some(c))
            .unwrap();
        assert_eq!(err, 0.0);
        let rd = m.to_dense(r, &sp.vars).unwrap();
        for i in 0..sp.size {
            if cd[i] != 0.0 {
                let tol = 1e-9 * want[i].abs().max(1.0);
                assert!((rd[i] - want[i]).abs() <= tol, "seed {seed} at {i}");
            }
        }
        if !elim.is_empty() {
            let bad = m.indicator(sp.vars[elim[0]], 0).unwrap();
            assert!(m
                .multiply_sum_out_on(&factors, &order, 0.0, Some(bad))
                .is_err());
        }
    }
}
