//! `Manager::sum_of_products` (`sum_{vars} b * f_k` for many `f_k` at once)
//! against dense evaluation and against one `sum_of_product` per `f_k`, on
//! random diagrams over 2- to 4-valued variables (seeded).

mod common;

use add::{Add, AddError, Manager, Var};
use common::assignments;
use rand::rngs::StdRng;
use rand::seq::SliceRandom;
use rand::{Rng, SeedableRng};

/// A random diagram over a random subset of `vars`, with values from `pool`.
fn random_add(m: &mut Manager, rng: &mut StdRng, vars: &[Var], pool: &[f64]) -> Add {
    let sup: Vec<Var> = vars.iter().copied().filter(|_| rng.gen_bool(0.6)).collect();
    let n: usize = sup.iter().map(|&v| m.arity(v)).product();
    let table: Vec<f64> = (0..n).map(|_| *pool.choose(rng).unwrap()).collect();
    m.from_dense(&sup, &table).unwrap()
}

/// `sum_a b(a) f(a)` over the assignments of `vars`, with `0 * x = 0`, and the
/// sum of the magnitudes of the terms (the scale of the rounding error).
fn dense(m: &Manager, b: Add, f: Add, vars: &[Var]) -> (f64, f64) {
    let (mut s, mut mag) = (0.0, 0.0);
    for a in assignments(m, vars) {
        let (x, y) = (m.eval(b, &a).unwrap(), m.eval(f, &a).unwrap());
        if x != 0.0 && y != 0.0 {
            s += x * y;
            mag += (x * y).abs();
        }
    }
    (s, mag)
}

fn close(got: f64, want: f64, mag: f64) -> bool {
    got == want || (got - want).abs() <= 1e-12 * mag.max(f64::MIN_POSITIVE)
}

/// Random `b` and `f_k` (some built from others so that they share nodes, some
/// constant, some equal to `b`), summed over every variable and over unused ones.
#[test]
fn matches_dense_and_pairwise() {
    for seed in 0..40 {
        let mut rng = StdRng::seed_from_u64(9000 + seed);
        let mut m = Manager::new();
        let n = rng.gen_range(3..=6);
        let vars: Vec<Var> = (0..n)
            .map(|i| m.new_var(&format!("x{i}"), rng.gen_range(2..=4)).unwrap())
            .collect();
        // A variable no diagram mentions: it counts its number of values.
        let free = m.new_var("free", rng.gen_range(2..=4)).unwrap();
        let probs = [0.0, 0.0, 0.1, 0.25, 0.5, 1.0];
        let values = [-2.0, -0.5, 0.0, 0.75, 1.0, 3.0, 10.0];
        let b = random_add(&mut m, &mut rng, &vars, &probs);
        let k = rng.gen_range(0..10);
        let mut fs: Vec<Add> = Vec::new();
        for _ in 0..k {
            let f = match rng.gen_range(0..6) {
                0 if !fs.is_empty() => {
                    let g = *fs.choose(&mut rng).unwrap();
                    let h = random_add(&mut m, &mut rng, &vars, &values);
                    m.plus(g, h).unwrap()
                }
                1 if !fs.is_empty() => {
                    let g = *fs.choose(&mut rng).unwrap();
                    m.scale(g, 0.5).unwrap()
                }
                2 => m.constant(*values.choose(&mut rng).unwrap()).unwrap(),
                3 => b,
                _ => random_add(&mut m, &mut rng, &vars, &values),
            };
            fs.push(f);
        }
        let mut summed: Vec<Var> = vars.clone();
        if rng.gen_bool(0.5) {
            summed.push(free);
        }
        let got = m.sum_of_products(b, &fs, &summed).unwrap();
        assert_eq!(got.len(), fs.len());
        for (i, &f) in fs.iter().enumerate() {
            let (want, mag) = dense(&m, b, f, &summed);
            assert!(
                close(got[i], want, mag),
                "seed {seed} f{i}: {} vs {want}",
                got[i]
            );
            let pair = m.sum_of_product(b, f, &summed).unwrap();
            assert!(
                close(got[i], pair, mag),
                "seed {seed} f{i}: {} vs {pair}",
                got[i]
            );
        }
        // The order of the variable list and repeats do not matter.
        let mut shuffled = summed.clone();
        shuffled.push(summed[0]);
        shuffled.shuffle(&mut rng);
        assert_eq!(m.sum_of_products(b, &fs, &shuffled).unwrap(), got);
        // One call per diagram gives the same numbers.
        for (i, &f) in fs.iter().enumerate() {
            assert_eq!(m.sum_of_products(b, &[f], &summed).unwrap(), vec![got[i]]);
        }
    }
}

/// Diagrams large enough that the memo grows past its largest size and
/// overwrites entries (it is lossy; the values must not change).
#[test]
fn large_diagrams_exercise_the_memo() {
    for seed in 0..4 {
        let mut rng = StdRng::seed_from_u64(9100 + seed);
        let mut m = Manager::new();
        let vars: Vec<Var> = (0..9)
            .map(|i| m.new_var(&format!("x{i}"), rng.gen_range(2..=3)).unwrap())
            .collect();
        let n: usize = vars.iter().map(|&v| m.arity(v)).product();
        let table = |rng: &mut StdRng| -> Vec<f64> {
            (0..n)
                .map(|_| f64::from(rng.gen_range(0..40u8)) / 8.0)
                .collect()
        };
        let tb = table(&mut rng);
        let b = m.from_dense(&vars, &tb).unwrap();
        let mut fs = Vec::new();
        let mut tables = Vec::new();
        for _ in 0..3 {
            let t = table(&mut rng);
            fs.push(m.from_dense(&vars, &t).unwrap());
            tables.push(t);
        }
        let got = m.sum_of_products(b, &fs, &vars).unwrap();
        for (i, t) in tables.iter().enumerate() {
            let want: f64 = tb.iter().zip(t).map(|(x, y)| x * y).sum();
            let mag: f64 = tb.iter().zip(t).map(|(x, y)| (x * y).abs()).sum();
            assert!(
                close(got[i], want, mag),
                "seed {seed} f{i}: {} vs {want}",
                got[i]
            );
        }
    }
}

/// Diagrams with exponentially many paths and polynomially many nodes: `f` is
/// the sum of the variables' values and `b` a function of that sum modulo 3,
/// over 160 variables (about 25,000 nodes, so the pairs do not fit a small
/// memo). The memo must keep the traversal polynomial.
#[test]
fn shared_structure_over_many_variables() {
    let mut rng = StdRng::seed_from_u64(9200);
    let mut m = Manager::new();
    let vars: Vec<Var> = (0..160)
        .map(|i| m.new_var(&format!("x{i}"), rng.gen_range(2..=4)).unwrap())
        .collect();
    let mut f = m.zero();
    // count[s]: assignments whose values sum to s.
    let mut count = vec![1.0f64];
    for &v in &vars {
        let ar = m.arity(v);
        let vals: Vec<f64> = (0..ar).map(|j| j as f64).collect();
        let t = m.var_table(v, &vals).unwrap();
        f = m.plus(f, t).unwrap();
        let mut next = vec![0.0; count.len() + ar - 1];
        for (s, &c) in count.iter().enumerate() {
            for j in 0..ar {
                next[s + j] += c;
            }
        }
        count = next;
    }
    let w = [0.5, 0.0, 2.0];
    let b = m.map_leaves(f, |s| w[s as usize % 3]).unwrap();
    let want: f64 = count
        .iter()
        .enumerate()
        .map(|(s, &c)| c * w[s % 3] * s as f64)
        .sum();
    let mass: f64 = count.iter().enumerate().map(|(s, &c)| c * w[s % 3]).sum();
    let got = m.sum_of_products(b, &[f, m.one()], &vars).unwrap();
    assert!(
        (got[0] - want).abs() <= 1e-12 * want,
        "{} vs {want}",
        got[0]
    );
    assert!(
        (got[1] - mass).abs() <= 1e-12 * mass,
        "{} vs {mass}",
        got[1]
    );
}

/// `0 * x = 0` for every `x`, infinities included; otherwise infinities
/// propagate as in `sum_of_product`.
#[test]
fn zero_times_infinity_is_zero() {
    let mut m = Manager::new();
    let x = m.new_var("x", 3).unwrap();
    let y = m.new_var("y", 2).unwrap();
    let b = m
        .from_dense(&[x, y], &[0.0, 0.5, 0.25, 0.0, 0.0, 0.25])
        .unwrap();
    let inf = f64::INFINITY;
    let f_zero = m
        .from_dense(&[x, y], &[inf, 1.0, 2.0, -inf, inf, 4.0])
        .unwrap();
    let f_inf = m
        .from_dense(&[x, y], &[0.0, inf, 1.0, 0.0, 0.0, 0.0])
        .unwrap();
    let c_inf = m.constant(inf).unwrap();
    let b_inf = m.from_dense(&[x], &[inf, 0.0, 1.0]).unwrap();
    let g_zero = m.from_dense(&[x], &[0.0, 5.0, 2.0]).unwrap();
    let g_nan = m
        .from_dense(&[x, y], &[1.0, -1.0, 3.0, 3.0, 2.0, 2.0])
        .unwrap();
    let got = m
        .sum_of_products(b, &[f_zero, f_inf, c_inf], &[x, y])
        .unwrap();
    assert_eq!(got, vec![0.5 + 0.5 + 1.0, inf, inf]);
    for (i, &f) in [f_zero, f_inf, c_inf].iter().enumerate() {
        assert_eq!(got[i], m.sum_of_product(b, f, &[x, y]).unwrap());
    }
    // An infinite leaf of `b` against zeros of `f` (0), and against values of
    // both signs (inf - inf: NaN, as `sum_of_product` gives; the infinite leaf
    // is not factored out of the sum).
    let got = m.sum_of_products(b_inf, &[g_zero, g_nan], &[x, y]).unwrap();
    assert_eq!(got[0], 4.0);
    assert_eq!(got[0], m.sum_of_product(b_inf, g_zero, &[x, y]).unwrap());
    assert!(got[1].is_nan());
    assert!(m.sum_of_product(b_inf, g_nan, &[x, y]).unwrap().is_nan());
}

#[test]
fn errors() {
    let mut m = Manager::new();
    let x = m.new_var("x", 2).unwrap();
    let y = m.new_var("y", 4).unwrap();
    let fx = m.var_table(x, &[1.0, 2.0]).unwrap();
    let fy = m.var_table(y, &[1.0, 2.0, 3.0, 4.0]).unwrap();
    // Nothing to evaluate.
    assert_eq!(m.sum_of_products(fx, &[], &[x]).unwrap(), Vec::<f64>::new());
    // A diagram depends on a variable that is not summed over: an error, not a
    // wrong number, whichever side depends on it.
    for (b, fs) in [(fx, vec![fy]), (fy, vec![fx]), (fx, vec![fx, fy])] {
        match m.sum_of_products(b, &fs, &[x]) {
            Err(AddError::Invalid(msg)) => assert!(msg.contains("`y`"), "{msg}"),
            other => panic!("expected an error, got {other:?}"),
        }
    }
    assert!(matches!(
        m.sum_of_products(fx, &[fx], &[Var(7)]),
        Err(AddError::UnknownVar(7))
    ));
    // Handles of another manager, and stale ones.
    let mut other = Manager::new();
    let z = other.new_var("z", 2).unwrap();
    let fz = other.var_table(z, &[1.0, 0.0]).unwrap();
    assert!(matches!(
        m.sum_of_products(fx, &[fz], &[x]),
        Err(AddError::ForeignHandle)
    ));
    let mut keep = fx;
    m.gc(&mut keep).unwrap();
    assert!(matches!(
        m.sum_of_products(keep, &[fy], &[x, y]),
        Err(AddError::StaleHandle)
    ));
    assert_eq!(
        m.sum_of_products(keep, &[keep], &[x, y]).unwrap(),
        vec![20.0]
    );
}
