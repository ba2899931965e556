//! A final point-based phase on exact joint beliefs, for small models: the
//! factored belief points of Perseus are products of marginals, which miss the
//! correlations that observations create; here the beliefs are the exact
//! posteriors reachable from `b0` (most probable, discounted, first) and the
//! vectors dense tables over the joint states.
//!
//! Each sweep backs up every belief (Gauss-Seidel: a new vector is used by the
//! next belief's backup) and keeps a new vector where it beats the best one by
//! more than a small margin. Every vector is `R_a + gamma sum_o T O alpha_k(o)`
//! of vectors that are themselves values of conditional plans, so it is the
//! exact value (up to rounding) of a plan: a lower bound. The work is counted in
//! table entries ([`WORK`]), so the result does not depend on the machine.
//!
//! Only models with flat tables (see `upper`), at most [`MAX_STATES`] states,
//! no information rewards and no action constraints have this phase.

use std::cmp::Ordering;
use std::collections::BinaryHeap;

use add::AddResult;

use super::flat_tables::FlatTables;
use crate::model::Model;
use crate::vectors::Vector;

/// Most joint states for the phase.
pub(super) const MAX_STATES: usize = 256;

/// Most joint beliefs it backs up.
pub(super) const MAX_BELIEFS: usize = 400;

/// Table entries (multiply-adds) the phase may spend: about a second.
pub(super) const WORK: u64 = 600_000_000;

/// Most sweeps over the beliefs.
const MAX_SWEEPS: usize = 2000;

/// A belief's weight below which it is not expanded (`gamma^t P(path)`).
const MIN_WEIGHT: f64 = 1e-7;

/// Whether the phase applies.
pub(super) fn applicable(model: &Model, tables: &FlatTables) -> bool {
    model.constraints.is_none()
        && tables.ir.is_empty()
        && tables.states <= MAX_STATES
        && tables.observations <= 64
}

/// A belief to expand, by weight (then by order of discovery, for determinism).
struct Pending {
    weight: f64,
    order: usize,
    belief: Vec<f64>,
}

impl PartialEq for Pending {
    fn eq(&self, o: &Self) -> bool {
        self.cmp(o) == Ordering::Equal
    }
}
impl Eq for Pending {}
impl PartialOrd for Pending {
    fn partial_cmp(&self, o: &Self) -> Option<Ordering> {
        Some(self.cmp(o))
    }
}
impl Ord for Pending {
    fn cmp(&self, o: &Self) -> Ordering {
        self.weight
            .total_cmp(&o.weight)
            .then_with(|| o.order.cmp(&self.order))
    }
}

/// The dense state of the phase.
///
/// The projections and the vectors are stored with the vectors contiguous
/// (`[s * cap + k]`), so the value of every vector at a belief is one pass over
/// the belief's support, each vector's sum added up in the belief's order (the
/// same sums, bit for bit, as one dot product per vector).
struct Phase<'t> {
    t: &'t FlatTables,
    gamma: f64,
    /// Dense vectors and their actions.
    alphas: Vec<Vec<f64>>,
    actions: Vec<usize>,
    /// Room per row of `at` and `g` (at least the number of vectors).
    cap: usize,
    /// `at[s * cap + k] = alpha_k(s)`.
    at: Vec<f64>,
    /// `g[a * O + o][s * cap + k] = sum_s' T(s'|s,a) O(o|s,s',a) alpha_k(s')`.
    g: Vec<Vec<f64>>,
    /// Scratch: one sum per vector.
    acc: Vec<f64>,
    /// Per action, the projection terms by row `(s, o)`.
    rows: Vec<ProjectionRows>,
    work: u64,
}

/// One action's `T * O` by rows `(s, o)` (`s * O + o`): the terms
/// `(s', T(s'|s,a), O(o|s,s',a))` of each row by ascending `s'`, so that a
/// projection is one pass over contiguous terms, each row summed in the order
/// of the successors (as the nested tables are read).
struct ProjectionRows {
    /// `start[r] .. start[r + 1]`: row `r`'s range of `terms`.
    start: Vec<u32>,
    terms: Vec<(u32, f64, f64)>,
}

impl ProjectionRows {
    fn new(t: &FlatTables, a: usize) -> ProjectionRows {
        let (ns, no) = (t.states, t.observations);
        let act = &t.actions[a];
        let mut rows: Vec<Vec<(u32, f64, f64)>> = vec![Vec::new(); ns * no];
        for s in 0..ns {
            for (j, &(s2, p)) in act.next[s].iter().enumerate() {
                for &(o, x) in act.observations(s, j) {
                    rows[s * no + o as usize].push((s2, p, x));
                }
            }
        }
        let mut start = Vec::with_capacity(rows.len() + 1);
        start.push(0u32);
        let mut terms = Vec::new();
        for r in rows {
            terms.extend(r);
            start.push(terms.len() as u32);
        }
        ProjectionRows { start, terms }
    }
}

/// The value of an empty `f64` sum (the start of every sum below, as in
/// `Iterator::sum`).
fn zero() -> f64 {
    std::iter::empty::<f64>().sum()
}

/// `out[i] = sum_(s, p) in b p * rows[s * cap + lo + i]` for `i < out.len()`,
/// each sum in the order of `b`.
fn values_into(b: &[(usize, f64)], rows: &[f64], cap: usize, lo: usize, out: &mut [f64]) {
    let n = out.len();
    out.iter_mut().for_each(|x| *x = zero());
    for &(s, p) in b {
        let row = &rows[s * cap + lo..s * cap + lo + n];
        for (x, &r) in out.iter_mut().zip(row) {
            *x += p * r;
        }
    }
}

/// Continues `best` (the first largest value among earlier indices) over
/// `xs`, whose first index is `lo`.
fn first_max_from(mut best: (usize, f64), lo: usize, xs: &[f64]) -> (usize, f64) {
    for (i, &x) in xs.iter().enumerate() {
        if x > best.1 {
            best = (lo + i, x);
        }
    }
    best
}

/// A belief's best vector and best projection per (action, observation)
/// among the first vectors of the phase, computed for a batch of beliefs at a
/// time (on `--threads` threads).
struct Head {
    best: (usize, f64),
    /// `top[a * O + o]`.
    top: Vec<(usize, f64)>,
}

/// Beliefs per batch of [`Head`]s: a batch reads each (action, observation)
/// block of projections once while it is in the cache.
const BATCH: usize = 32;

/// The [`Head`]s of `bs` among the first `n` vectors (`at`, `g`: see [`Phase`]).
fn heads_of(at: &[f64], g: &[Vec<f64>], cap: usize, n: usize, bs: &[&[(usize, f64)]]) -> Vec<Head> {
    let mut acc = vec![0.0; n];
    let mut out: Vec<Head> = bs
        .iter()
        .map(|b| {
            values_into(b, at, cap, 0, &mut acc);
            Head {
                best: first_max(&acc),
                top: Vec::with_capacity(g.len()),
            }
        })
        .collect();
    for rows in g {
        for (b, h) in bs.iter().zip(&mut out) {
            values_into(b, rows, cap, 0, &mut acc);
            h.top.push(first_max(&acc));
        }
    }
    out
}

/// The first index of the largest value (`(0, -inf)` when empty).
fn first_max(xs: &[f64]) -> (usize, f64) {
    let mut best = (0, f64::NEG_INFINITY);
    for (k, &x) in xs.iter().enumerate() {
        if x > best.1 {
            best = (k, x);
        }
    }
    best
}

impl Phase<'_> {
    fn new(t: &FlatTables, gamma: f64) -> Phase<'_> {
        Phase {
            t,
            gamma,
            alphas: Vec::new(),
            actions: Vec::new(),
            cap: 0,
            at: Vec::new(),
            g: vec![Vec::new(); t.actions.len() * t.observations],
            acc: Vec::new(),
            rows: (0..t.actions.len())
                .map(|a| ProjectionRows::new(t, a))
                .collect(),
            work: 0,
        }
    }

    /// Makes room for one more vector in every row.
    fn grow(&mut self) {
        let n = self.alphas.len();
        if n < self.cap {
            return;
        }
        let ns = self.t.states;
        let cap = (2 * self.cap).max(16);
        let widen = |old: &[f64], old_cap: usize| -> Vec<f64> {
            let mut out = vec![0.0; ns * cap];
            if old_cap > 0 {
                for s in 0..ns {
                    out[s * cap..s * cap + n].copy_from_slice(&old[s * old_cap..s * old_cap + n]);
                }
            }
            out
        };
        self.at = widen(&self.at, self.cap);
        for row in &mut self.g {
            *row = widen(row, self.cap);
        }
        self.cap = cap;
    }

    /// Stores the projections of vector `k` (the last one).
    fn project(&mut self, k: usize) {
        let t = self.t;
        let (ns, no, cap) = (t.states, t.observations, self.cap);
        let alpha = &self.alphas[k];
        for (a, (act, rows)) in t.actions.iter().zip(&self.rows).enumerate() {
            for s in 0..ns {
                for o in 0..no {
                    let r = s * no + o;
                    let terms = &rows.terms[rows.start[r] as usize..rows.start[r + 1] as usize];
                    // 0.0 plus the terms in successor order, as a running sum.
                    let mut x = 0.0;
                    for &(s2, p, q) in terms {
                        x += p * alpha[s2 as usize] * q;
                    }
                    self.g[a * no + o][s * cap + k] = x;
                }
                self.work += (act.next[s].len() * no) as u64;
            }
        }
    }

    fn push(&mut self, alpha: Vec<f64>, action: usize) {
        self.grow();
        let k = self.alphas.len();
        for (s, &x) in alpha.iter().enumerate() {
            self.at[s * self.cap + k] = x;
        }
        self.alphas.push(alpha);
        self.actions.push(action);
        self.project(k);
    }

    /// Keeps the vectors `k` with `keep[k]`, in order.
    fn retain(&mut self, keep: &[bool]) {
        let kept: Vec<usize> = (0..keep.len()).filter(|&k| keep[k]).collect();
        let (ns, cap) = (self.t.states, self.cap);
        let compact = |rows: &mut Vec<f64>| {
            for s in 0..ns {
                for (i, &k) in kept.iter().enumerate() {
                    rows[s * cap + i] = rows[s * cap + k];
                }
            }
        };
        compact(&mut self.at);
        for row in &mut self.g {
            compact(row);
        }
        let mut k = 0;
        self.alphas.retain(|_| (keep[k], k += 1).0);
        k = 0;
        self.actions.retain(|_| (keep[k], k += 1).0);
    }

    /// The best vector at `b` and its value.
    fn best(&mut self, b: &[(usize, f64)]) -> (usize, f64) {
        let n = self.alphas.len();
        self.acc.resize(n, 0.0);
        values_into(b, &self.at, self.cap, 0, &mut self.acc);
        self.work += (b.len() * n) as u64;
        first_max(&self.acc)
    }

    /// The point backup at `b`: its value, action and per-observation choices.
    fn backup(&mut self, b: &[(usize, f64)]) -> (f64, usize, Vec<usize>) {
        let t = self.t;
        let no = t.observations;
        let n = self.alphas.len();
        self.acc.resize(n, 0.0);
        let mut best = (f64::NEG_INFINITY, 0, Vec::new());
        for (a, act) in t.actions.iter().enumerate() {
            let mut q: f64 = b.iter().map(|&(s, p)| p * act.reward[s]).sum();
            let mut choice = Vec::with_capacity(no);
            for o in 0..no {
                values_into(b, &self.g[a * no + o], self.cap, 0, &mut self.acc);
                let top = first_max(&self.acc);
                q += self.gamma * top.1;
                choice.push(top.0);
            }
            self.work += (b.len() * no * n) as u64;
            if q > best.0 {
                best = (q, a, choice);
            }
        }
        best
    }

    /// The [`Head`]s of `bs` among the current vectors, on `threads` threads
    /// (the same whatever their number).
    fn heads(&self, bs: &[&[(usize, f64)]], threads: usize) -> Vec<Head> {
        let n = self.alphas.len();
        let (at, g, cap) = (&self.at[..], &self.g[..], self.cap);
        if threads <= 1 || bs.len() < 2 {
            return heads_of(at, g, cap, n, bs);
        }
        let per = bs.len().div_ceil(threads);
        std::thread::scope(|scope| {
            let mut chunks = bs.chunks(per);
            let first = chunks.next().unwrap_or(&[]);
            let handles: Vec<_> = chunks
                .map(|c| scope.spawn(move || heads_of(at, g, cap, n, c)))
                .collect();
            let mut out = heads_of(at, g, cap, n, first);
            for h in handles {
                out.extend(h.join().expect("joint phase worker"));
            }
            out
        })
    }

    /// [`best`](Self::best) from `head`, computed when there were `n0` vectors.
    fn best_with(&mut self, b: &[(usize, f64)], head: &Head, n0: usize) -> (usize, f64) {
        let n = self.alphas.len();
        self.acc.resize(n - n0, 0.0);
        values_into(b, &self.at, self.cap, n0, &mut self.acc);
        self.work += (b.len() * n) as u64;
        first_max_from(head.best, n0, &self.acc)
    }

    /// [`backup`](Self::backup) from `head`, computed when there were `n0` vectors.
    fn backup_with(
        &mut self,
        b: &[(usize, f64)],
        head: &Head,
        n0: usize,
    ) -> (f64, usize, Vec<usize>) {
        let t = self.t;
        let no = t.observations;
        let n = self.alphas.len();
        self.acc.resize(n - n0, 0.0);
        let mut best = (f64::NEG_INFINITY, 0, Vec::new());
        for (a, act) in t.actions.iter().enumerate() {
            let mut q: f64 = b.iter().map(|&(s, p)| p * act.reward[s]).sum();
            let mut choice = Vec::with_capacity(no);
            for o in 0..no {
                values_into(b, &self.g[a * no + o], self.cap, n0, &mut self.acc);
                let top = first_max_from(head.top[a * no + o], n0, &self.acc);
                q += self.gamma * top.1;
                choice.push(top.0);
            }
            self.work += (b.len() * no * n) as u64;
            if q > best.0 {
                best = (q, a, choice);
            }
        }
        best
    }

    /// The vector of action `a` with choices `choice`.
    fn vector(&mut self, a: usize, choice: &[usize]) -> Vec<f64> {
        let t = self.t;
        let (ns, no, cap) = (t.states, t.observations, self.cap);
        let reward = &t.actions[a].reward;
        let mut out = Vec::with_capacity(ns);
        for (s, &r) in reward.iter().enumerate().take(ns) {
            let mut x = 0.0;
            for (o, &k) in choice.iter().enumerate() {
                x += self.g[a * no + o][s * cap + k];
            }
            out.push(r + self.gamma * x);
        }
        self.work += (ns * no) as u64;
        out
    }

    /// Exact posteriors of `b` after `a`, unnormalised, per observation.
    fn successors(&mut self, b: &[(usize, f64)], a: usize) -> Vec<Vec<f64>> {
        let t = self.t;
        let (ns, no) = (t.states, t.observations);
        let act = &t.actions[a];
        let mut nb = vec![vec![0.0f64; ns]; no];
        for &(s, p) in b {
            for (j, &(s2, q)) in act.next[s].iter().enumerate() {
                for &(o, x) in act.observations(s, j) {
                    nb[o as usize][s2 as usize] += p * q * x;
                }
            }
            self.work += (act.next[s].len() * no) as u64;
        }
        nb
    }
}

fn sparse(d: &[f64]) -> Vec<(usize, f64)> {
    d.iter()
        .enumerate()
        .filter(|(_, &p)| p > 0.0)
        .map(|(s, &p)| (s, p))
        .collect()
}

/// Runs the phase on `set` (the final Perseus set) and returns it with the new
/// vectors that are best at some joint belief. The sweeps' dot products run on
/// `threads` threads; the result does not depend on their number.
pub(super) fn joint_phase(
    model: &mut Model,
    tables: &FlatTables,
    gamma: f64,
    set: Vec<Vector>,
    (tol, threads): (f64, usize),
) -> AddResult<Vec<Vector>> {
    if set.is_empty() {
        return Ok(set);
    }
    let cur = model.current_vars();
    let mut ph = Phase::new(tables, gamma);
    for v in &set {
        let d = model.mgr.to_dense(v.alpha, &cur)?;
        ph.push(d, v.action);
    }
    let old = set.len();
    // The beliefs: most weighty first, from b0, along the action of the best
    // vector and the action of the best backup, every observation.
    let b0 = model.mgr.to_dense(model.init, &cur)?;
    let mut heap = BinaryHeap::new();
    heap.push(Pending {
        weight: 1.0,
        order: 0,
        belief: b0,
    });
    let mut order = 1;
    let mut beliefs: Vec<Vec<(usize, f64)>> = Vec::new();
    while let Some(p) = heap.pop() {
        if beliefs.len() >= MAX_BELIEFS || ph.work > WORK / 4 {
            break;
        }
        let b = sparse(&p.belief);
        if beliefs.iter().any(|x| same(x, &b)) {
            continue;
        }
        let (k, _) = ph.best(&b);
        let (_, a2, _) = ph.backup(&b);
        let mut acts = vec![ph.actions[k]];
        if a2 != acts[0] {
            acts.push(a2);
        }
        for a in acts {
            for nb in ph.successors(&b, a) {
                let po: f64 = nb.iter().sum();
                let w = p.weight * gamma * po;
                if po <= 0.0 || w < MIN_WEIGHT {
                    continue;
                }
                let belief: Vec<f64> = nb.iter().map(|x| x / po).collect();
                heap.push(Pending {
                    weight: w,
                    order,
                    belief,
                });
                order += 1;
            }
        }
        beliefs.push(b);
    }
    // Sweeps, the farthest beliefs first (so that a sweep carries values back
    // to b0), until no belief improves by more than the margin; after each,
    // only the vectors best at some belief stay.
    let profile = std::env::var_os("SPERSEUS_PROFILE").is_some();
    if profile {
        eprintln!(
            "joint phase: {} beliefs, {} vectors, expansion work {}",
            beliefs.len(),
            ph.alphas.len(),
            ph.work
        );
    }
    let mut sweeps = 0;
    let margin = tol * 1e-6;
    let mut fresh = vec![false; old];
    for _ in 0..MAX_SWEEPS {
        if ph.work > WORK {
            break;
        }
        sweeps += 1;
        let mut improved = false;
        // The beliefs in batches: each batch's heads against the vectors at
        // its start, then in turn the newer vectors (Gauss-Seidel, as one
        // belief at a time against every vector).
        let order: Vec<&[(usize, f64)]> = beliefs.iter().rev().map(Vec::as_slice).collect();
        'sweep: for batch in order.chunks(BATCH) {
            if ph.work > WORK {
                break;
            }
            let n0 = ph.alphas.len();
            let heads = ph.heads(batch, threads);
            for (b, head) in batch.iter().zip(&heads) {
                if ph.work > WORK {
                    break 'sweep;
                }
                let (_, now) = ph.best_with(b, head, n0);
                let (q, a, choice) = ph.backup_with(b, head, n0);
                if q > now + margin {
                    let v = ph.vector(a, &choice);
                    ph.push(v, a);
                    fresh.push(true);
                    improved = true;
                }
            }
        }
        let mut keep = vec![false; ph.alphas.len()];
        for b in &beliefs {
            keep[ph.best(b).0] = true;
        }
        ph.retain(&keep);
        let mut k = 0;
        fresh.retain(|_| (keep[k], k += 1).0);
        if !improved {
            break;
        }
    }
    if profile {
        eprintln!(
            "joint phase: {sweeps} sweeps, {} vectors, work {}",
            ph.alphas.len(),
            ph.work
        );
    }
    let mut out = set;
    let ir = out[0].ir.clone();
    for ((dense, &action), _) in ph
        .alphas
        .iter()
        .zip(&ph.actions)
        .zip(&fresh)
        .filter(|(_, &new)| new)
    {
        let alpha = model.mgr.from_dense(&cur, dense)?;
        out.push(Vector {
            alpha,
            action,
            ir: ir.clone(),
            strategy: None,
        });
    }
    Ok(out)
}

/// Whether two sparse beliefs are the same up to `1e-9`.
fn same(a: &[(usize, f64)], b: &[(usize, f64)]) -> bool {
    a.len() == b.len()
        && a.iter()
            .zip(b)
            .all(|(x, y)| x.0 == y.0 && (x.1 - y.1).abs() <= 1e-9)
}
