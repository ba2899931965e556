//! `Manager::max_with_choice` (the fused running maximum and argument of a
//! Bellman backup) against dense evaluation on random diagrams (seeded), folding
//! several functions in turn over shared operands: the maximum is pointwise, the
//! choice follows the sequential rule (the later function wins where it is
//! within `tie` of the running maximum), and both diagrams are the ones the four
//! separate operations build (finite values; equal infinities tie, where the
//! separate operations give NaN).

mod common;

use add::{AddError, Manager};
use common::Space;
use rand::rngs::StdRng;
use rand::{Rng, SeedableRng};

#[test]
fn fused_max_and_choice_match_dense_and_the_separate_operations() {
    // Few distinct values, so that exact ties are common; near ties within `tie`.
    let pool = [-2.0, -1.0, 0.0, 0.5, 1.0, 1.0 + 1e-13, 3.0];
    for seed in 0..40 {
        let mut rng = StdRng::seed_from_u64(9100 + seed);
        let mut m = Manager::new();
        let sp = Space::random(&mut m, &mut rng, 2, 5);
        let tie = if rng.gen_bool(0.5) { 1e-12 } else { 0.0 };
        let (mut best, mut best_d) = sp.random_add(&mut m, &mut rng, 4, &pool);
        let mut choice = m.constant(0.0).unwrap();
        let mut choice_d = sp.constant(0.0);
        let (mut sep_best, mut sep_choice) = (best, choice);
        let n = rng.gen_range(2..=6);
        let mut fs: Vec<(add::Add, Vec<f64>)> = Vec::new();
        for k in 1..n {
            // Sometimes reuse an earlier function (shared operands, equal values).
            let (f, fd) = if k > 1 && rng.gen_bool(0.3) {
                fs[rng.gen_range(0..fs.len())].clone()
            } else {
                sp.random_add(&mut m, &mut rng, 4, &pool)
            };
            fs.push((f, fd.clone()));
            let (nb, nc) = m.max_with_choice(best, choice, f, k as f64, tie).unwrap();
            for i in 0..sp.size {
                if fd[i] - best_d[i] >= -tie {
                    choice_d[i] = k as f64;
                }
                best_d[i] = best_d[i].max(fd[i]);
            }
            for i in 0..sp.size {
                let x = sp.assignment(i);
                assert_eq!(
                    m.eval(nb, &x).unwrap(),
                    best_d[i],
                    "seed {seed} step {k}: max"
                );
                assert_eq!(
                    m.eval(nc, &x).unwrap(),
                    choice_d[i],
                    "seed {seed} step {k}: choice"
                );
            }
            // The separate operations give the same diagrams (hash-consing).
            let diff = m.minus(f, sep_best).unwrap();
            let wins = m.threshold(diff, -tie).unwrap();
            let idx = m.constant(k as f64).unwrap();
            sep_choice = m.ite(wins, idx, sep_choice).unwrap();
            sep_best = m.max(sep_best, f).unwrap();
            assert_eq!(nb, sep_best, "seed {seed} step {k}");
            assert_eq!(nc, sep_choice, "seed {seed} step {k}");
            best = nb;
            choice = nc;
        }
    }
}

#[test]
fn equal_infinities_tie_and_shared_diagrams_are_ties() {
    let mut m = Manager::new();
    let x = m.new_var("x", 2).unwrap();
    let f = m.var_table(x, &[f64::INFINITY, 1.0]).unwrap();
    let zero = m.zero();
    // f against itself: a tie everywhere (the separate operations give NaN).
    let (b, c) = m.max_with_choice(f, zero, f, 1.0, 0.0).unwrap();
    assert_eq!(b, f);
    assert_eq!(m.constant_value(c).unwrap(), Some(1.0));
    assert!(matches!(m.minus(f, f), Err(AddError::NaN)));
    // Strict improvement wanted (negative tie): a tie keeps the old choice.
    let (_, c) = m.max_with_choice(f, zero, f, 1.0, -1e-9).unwrap();
    assert_eq!(c, zero);
    // Equal infinite leaves in distinct diagrams tie too.
    let g = m.var_table(x, &[f64::INFINITY, 0.0]).unwrap();
    let (b, c) = m.max_with_choice(f, zero, g, 1.0, 0.0).unwrap();
    assert_eq!(b, f);
    assert_eq!(m.eval(c, &[0]).unwrap(), 1.0);
    assert_eq!(m.eval(c, &[1]).unwrap(), 0.0);
    let ninf = m.var_table(x, &[f64::NEG_INFINITY, 2.0]).unwrap();
    let (b, c) = m.max_with_choice(f, zero, ninf, 1.0, 0.0).unwrap();
    assert_eq!(m.eval(b, &[0]).unwrap(), f64::INFINITY);
    assert_eq!(m.eval(b, &[1]).unwrap(), 2.0);
    assert_eq!(m.eval(c, &[0]).unwrap(), 0.0);
    assert_eq!(m.eval(c, &[1]).unwrap(), 1.0);
    assert!(matches!(
        m.max_with_choice(f, zero, g, 1.0, f64::NAN),
        Err(AddError::NaN)
    ));
}

/// The general form, where the new function brings its own choice diagram (how
/// partial maxima from worker threads are combined): dense rule and the
/// separate operations.
#[test]
fn partial_maxima_combine_with_their_choices() {
    let pool = [-1.0, 0.0, 0.5, 1.0, 2.0];
    let idx = [0.0, 1.0, 2.0, 3.0];
    for seed in 0..40 {
        let mut rng = StdRng::seed_from_u64(9500 + seed);
        let mut m = Manager::new();
        let sp = Space::random(&mut m, &mut rng, 2, 5);
        let (b, bd) = sp.random_add(&mut m, &mut rng, 4, &pool);
        let (c, cd) = sp.random_add(&mut m, &mut rng, 3, &idx);
        let (f, fd) = sp.random_add(&mut m, &mut rng, 4, &pool);
        let (fc, fcd) = sp.random_add(&mut m, &mut rng, 3, &idx);
        let (v, p) = m.max_with_choices(b, c, f, fc, 0.0).unwrap();
        for i in 0..sp.size {
            let x = sp.assignment(i);
            assert_eq!(m.eval(v, &x).unwrap(), bd[i].max(fd[i]), "seed {seed}");
            let want = if fd[i] - bd[i] >= 0.0 { fcd[i] } else { cd[i] };
            assert_eq!(m.eval(p, &x).unwrap(), want, "seed {seed}");
        }
        let diff = m.minus(f, b).unwrap();
        let wins = m.threshold(diff, 0.0).unwrap();
        assert_eq!(p, m.ite(wins, fc, c).unwrap(), "seed {seed}");
        assert_eq!(v, m.max(b, f).unwrap(), "seed {seed}");
    }
}
