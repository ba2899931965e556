//! Shared helpers for the randomised and edge-case suites: a dense model of the
//! whole variable space of a manager (row-major, variable 0 most significant) and
//! dense reference implementations of every operation.

#![allow(dead_code)]

use add::{AbstractOp, Add, AddError, BinOp, Manager, UnaryOp, Var};
use rand::rngs::StdRng;
use rand::seq::SliceRandom;
use rand::Rng;

/// The full assignment space of a manager's variables.
#[derive(Clone, Debug)]
pub struct Space {
    pub arities: Vec<usize>,
    pub strides: Vec<usize>,
    pub size: usize,
    pub vars: Vec<Var>,
}

impl Space {
    /// Declares between `lo` and `hi` variables of 2 or 3 values (drawn from `rng`)
    /// in `m`.
    pub fn random(m: &mut Manager, rng: &mut StdRng, lo: usize, hi: usize) -> Space {
        let arities: Vec<usize> = (0..rng.gen_range(lo..=hi))
            .map(|_| rng.gen_range(2..=3))
            .collect();
        Space::declare(m, &arities)
    }

    /// Declares variables `v0, v1, ...` with the given arities in `m`.
    pub fn declare(m: &mut Manager, arities: &[usize]) -> Space {
        let vars: Vec<Var> = arities
            .iter()
            .enumerate()
            .map(|(i, &a)| m.new_var(&format!("v{i}"), a).unwrap())
            .collect();
        Space::new(arities, vars)
    }

    pub fn new(arities: &[usize], vars: Vec<Var>) -> Space {
        let n = arities.len();
        let mut strides = vec![1; n];
        for i in (0..n.saturating_sub(1)).rev() {
            strides[i] = strides[i + 1] * arities[i + 1];
        }
        let size = arities.iter().product();
        Space {
            arities: arities.to_vec(),
            strides,
            size,
            vars,
        }
    }

    pub fn n(&self) -> usize {
        self.arities.len()
    }

    pub fn assignment(&self, idx: usize) -> Vec<usize> {
        (0..self.n())
            .map(|v| (idx / self.strides[v]) % self.arities[v])
            .collect()
    }

    pub fn index(&self, a: &[usize]) -> usize {
        a.iter().zip(&self.strides).map(|(x, s)| x * s).sum()
    }

    /// `idx` with variable `v` set to `x`.
    pub fn with(&self, idx: usize, v: usize, x: usize) -> usize {
        let cur = (idx / self.strides[v]) % self.arities[v];
        idx - cur * self.strides[v] + x * self.strides[v]
    }

    pub fn constant(&self, c: f64) -> Vec<f64> {
        vec![c; self.size]
    }

    /// A random function of the variables `sup` (in that order) with values from
    /// `pool`, as (table over `sup`, dense table over the whole space).
    pub fn random_on(&self, rng: &mut StdRng, sup: &[usize], pool: &[f64]) -> (Vec<f64>, Vec<f64>) {
        let small_size: usize = sup.iter().map(|&v| self.arities[v]).product();
        let small: Vec<f64> = (0..small_size)
            .map(|_| pool[rng.gen_range(0..pool.len())])
            .collect();
        let dense = (0..self.size)
            .map(|idx| {
                let mut k = 0;
                for &v in sup {
                    k = k * self.arities[v] + (idx / self.strides[v]) % self.arities[v];
                }
                small[k]
            })
            .collect();
        (small, dense)
    }

    /// A random subset of the variables (size in `lo..=hi`), in random order.
    pub fn random_vars(&self, rng: &mut StdRng, lo: usize, hi: usize) -> Vec<usize> {
        let k = rng.gen_range(lo..=hi.min(self.n()));
        let mut all: Vec<usize> = (0..self.n()).collect();
        all.shuffle(rng);
        all.truncate(k);
        all
    }

    /// A random ADD built from a dense table over a random support (the table's
    /// variable order is random too, exercising `from_dense` with unsorted vars).
    pub fn random_add(
        &self,
        m: &mut Manager,
        rng: &mut StdRng,
        max_support: usize,
        pool: &[f64],
    ) -> (Add, Vec<f64>) {
        let sup = self.random_vars(rng, 0, max_support);
        let (small, dense) = self.random_on(rng, &sup, pool);
        let vars: Vec<Var> = sup.iter().map(|&v| self.vars[v]).collect();
        let f = m.from_dense(&vars, &small).unwrap();
        (f, dense)
    }

    // ----- dense reference operations --------------------------------------------

    pub fn binop(&self, op: BinOp, f: &[f64], g: &[f64]) -> Vec<f64> {
        f.iter().zip(g).map(|(&a, &b)| bin(op, a, b)).collect()
    }

    pub fn unary(&self, op: UnaryOp, f: &[f64]) -> Vec<f64> {
        f.iter().map(|&x| un(op, x)).collect()
    }

    pub fn ite(&self, f: &[f64], g: &[f64], h: &[f64]) -> Vec<f64> {
        (0..self.size)
            .map(|i| if f[i] != 0.0 { g[i] } else { h[i] })
            .collect()
    }

    pub fn decision(&self, v: usize, kids: &[Vec<f64>]) -> Vec<f64> {
        (0..self.size)
            .map(|i| kids[(i / self.strides[v]) % self.arities[v]][i])
            .collect()
    }

    pub fn restrict(&self, f: &[f64], fixed: &[(usize, usize)]) -> Vec<f64> {
        (0..self.size)
            .map(|mut i| {
                for &(v, x) in fixed {
                    i = self.with(i, v, x);
                }
                f[i]
            })
            .collect()
    }

    pub fn abstract_vars(&self, op: AbstractOp, f: &[f64], vars: &[usize]) -> Vec<f64> {
        let mut vs = vars.to_vec();
        vs.sort_unstable();
        vs.dedup();
        let mut cur = f.to_vec();
        for &v in &vs {
            cur = (0..self.size)
                .map(|i| {
                    let mut acc = cur[self.with(i, v, 0)];
                    for j in 1..self.arities[v] {
                        let x = cur[self.with(i, v, j)];
                        acc = match op {
                            AbstractOp::Sum => acc + x,
                            AbstractOp::Max => acc.max(x),
                            AbstractOp::Min => acc.min(x),
                            AbstractOp::Product => acc * x,
                        };
                    }
                    norm(acc)
                })
                .collect();
        }
        cur
    }

    /// `g(a) = f(b)` with `b[z] = a[map[z]]` (variable `z` of `f` replaced by `map[z]`).
    pub fn rename(&self, f: &[f64], pairs: &[(usize, usize)]) -> Vec<f64> {
        let mut map: Vec<usize> = (0..self.n()).collect();
        for &(x, y) in pairs {
            map[x] = y;
        }
        (0..self.size)
            .map(|i| {
                let a = self.assignment(i);
                let b: Vec<usize> = (0..self.n()).map(|z| a[map[z]]).collect();
                f[self.index(&b)]
            })
            .collect()
    }

    pub fn expectation(&self, f: &[f64], marg: &[Vec<f64>]) -> f64 {
        (0..self.size)
            .map(|i| {
                let mut w = 1.0;
                for v in 0..self.n() {
                    w *= marg[v][(i / self.strides[v]) % self.arities[v]];
                }
                w * f[i]
            })
            .sum()
    }

    pub fn support(&self, f: &[f64]) -> Vec<usize> {
        (0..self.n())
            .filter(|&v| {
                (0..self.size).any(|i| {
                    let base = f[self.with(i, v, 0)];
                    (1..self.arities[v]).any(|j| f[self.with(i, v, j)] != base)
                })
            })
            .collect()
    }

    pub fn vars_of(&self, idx: &[usize]) -> Vec<Var> {
        idx.iter().map(|&v| self.vars[v]).collect()
    }
}

/// The engine stores `-0.0` as `0.0` (one leaf); the dense model does the same.
pub fn norm(x: f64) -> f64 {
    if x == 0.0 {
        0.0
    } else {
        x
    }
}

pub fn bin(op: BinOp, a: f64, b: f64) -> f64 {
    norm(bin_raw(op, a, b))
}

fn bin_raw(op: BinOp, a: f64, b: f64) -> f64 {
    match op {
        BinOp::Plus => a + b,
        BinOp::Minus => a - b,
        // The engine's documented convention: 0 * x = 0, infinities included.
        BinOp::Times if a == 0.0 || b == 0.0 => 0.0,
        BinOp::Times => a * b,
        BinOp::Divide => a / b,
        BinOp::Max => {
            if a >= b {
                a
            } else {
                b
            }
        }
        BinOp::Min => {
            if a <= b {
                a
            } else {
                b
            }
        }
    }
}

pub fn un(op: UnaryOp, x: f64) -> f64 {
    norm(un_raw(op, x))
}

fn un_raw(op: UnaryOp, x: f64) -> f64 {
    let ind = |b: bool| if b { 1.0 } else { 0.0 };
    match op {
        UnaryOp::AddConst(c) => x + c,
        UnaryOp::MulConst(c) if x == 0.0 || c == 0.0 => 0.0,
        UnaryOp::MulConst(c) => x * c,
        UnaryOp::MaxConst(c) => x.max(c),
        UnaryOp::MinConst(c) => x.min(c),
        UnaryOp::Neg => -x,
        UnaryOp::Abs => x.abs(),
        UnaryOp::GreaterEq(c) => ind(x >= c),
        UnaryOp::Greater(c) => ind(x > c),
        UnaryOp::LessEq(c) => ind(x <= c),
        UnaryOp::Less(c) => ind(x < c),
        UnaryOp::Equal(c) => ind(x == c),
        UnaryOp::NonZero => ind(x != 0.0),
    }
}

pub fn close(a: f64, b: f64) -> bool {
    if a == b {
        return true;
    }
    if !a.is_finite() || !b.is_finite() {
        return false;
    }
    (a - b).abs() <= 1e-9 * a.abs().max(b.abs()).max(1.0)
}

/// Asserts that `f` evaluates to `want` everywhere, both through `to_dense` and
/// through `eval` at a sample of assignments.
pub fn check(m: &Manager, s: &Space, f: Add, want: &[f64], what: &str) {
    let got = m
        .to_dense(f, &s.vars)
        .unwrap_or_else(|e| panic!("{what}: to_dense: {e}"));
    assert_eq!(got.len(), want.len(), "{what}: size");
    for (i, (&g, &w)) in got.iter().zip(want).enumerate() {
        assert!(
            close(g, w),
            "{what}: at {:?}: got {g}, want {w}",
            s.assignment(i)
        );
    }
    // `eval` directly at a few assignments (to_dense fills its table by a
    // traversal of its own), with entries for every variable.
    let step = (s.size / 17).max(1);
    for i in (0..s.size).step_by(step) {
        let v = m.eval(f, &s.assignment(i)).unwrap();
        assert!(close(v, want[i]), "{what}: eval at {:?}", s.assignment(i));
    }
}

/// Whether the dense result of an operation contains a NaN (the engine must then
/// refuse with `AddError::NaN`).
pub fn has_nan(d: &[f64]) -> bool {
    d.iter().any(|x| x.is_nan())
}

/// Checks a fallible engine result against a dense reference that may contain NaN.
pub fn check_result(
    m: &Manager,
    s: &Space,
    r: Result<Add, AddError>,
    want: &[f64],
    what: &str,
) -> Option<Add> {
    if has_nan(want) {
        assert_eq!(r, Err(AddError::NaN), "{what}: expected NaN error");
        None
    } else {
        let f = r.unwrap_or_else(|e| panic!("{what}: {e}"));
        check(m, s, f, want, what);
        Some(f)
    }
}

/// Random arities for `n` variables, 2..=4 each, with the product at most `cap`.
pub fn random_arities(rng: &mut StdRng, n: usize, cap: usize) -> Vec<usize> {
    let mut ar = vec![2usize; n];
    let mut order: Vec<usize> = (0..n).collect();
    order.shuffle(rng);
    for &i in &order {
        let want = rng.gen_range(2..=4);
        let prod: usize = ar.iter().product();
        if prod / 2 * want <= cap {
            ar[i] = want;
        }
    }
    ar
}

/// Every assignment of `vars` (full manager assignments, other entries 0), the
/// first variable most significant.
pub fn assignments(m: &Manager, vars: &[Var]) -> Vec<Vec<usize>> {
    let mut out = vec![vec![0usize; m.var_count()]];
    for &v in vars {
        let mut next = Vec::with_capacity(out.len() * m.arity(v));
        for a in &out {
            for j in 0..m.arity(v) {
                let mut b = a.clone();
                b[v.index()] = j;
                next.push(b);
            }
        }
        out = next;
    }
    out
}
