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
struct Phase<'t> {
    t: &'t FlatTables,
    gamma: f64,
    /// Dense vectors and their actions.
    alphas: Vec<Vec<f64>>,
    actions: Vec<usize>,
    /// `g[k][a][o * S + s] = sum_s' T(s'|s,a) O(o|s,s',a) alpha_k(s')`.
    g: Vec<Vec<Vec<f64>>>,
    work: u64,
}

impl Phase<'_> {
    fn project(&mut self, k: usize) {
        let t = self.t;
        let (ns, no) = (t.states, t.observations);
        let mut per_action = Vec::with_capacity(t.actions.len());
        for act in &t.actions {
            let mut g = vec![0.0f64; ns * no];
            for s in 0..ns {
                for (j, &(s2, p)) in act.next[s].iter().enumerate() {
                    let v = p * self.alphas[k][s2 as usize];
                    let row = &act.obs[s][j * no..(j + 1) * no];
                    for (o, &x) in row.iter().enumerate() {
                        g[o * ns + s] += v * x;
                    }
                }
                self.work += (act.next[s].len() * no) as u64;
            }
            per_action.push(g);
        }
        self.g.push(per_action);
    }

    fn push(&mut self, alpha: Vec<f64>, action: usize) {
        self.alphas.push(alpha);
        self.actions.push(action);
        self.project(self.alphas.len() - 1);
    }

    /// The best vector at `b` and its value.
    fn best(&mut self, b: &[(usize, f64)]) -> (usize, f64) {
        let mut best = (0, f64::NEG_INFINITY);
        for (k, al) in self.alphas.iter().enumerate() {
            let x: f64 = b.iter().map(|&(s, p)| p * al[s]).sum();
            if x > best.1 {
                best = (k, x);
            }
        }
        self.work += (b.len() * self.alphas.len()) as u64;
        best
    }

    /// The point backup at `b`: its value, action and per-observation choices.
    fn backup(&mut self, b: &[(usize, f64)]) -> (f64, usize, Vec<usize>) {
        let t = self.t;
        let (ns, no) = (t.states, t.observations);
        let mut best = (f64::NEG_INFINITY, 0, Vec::new());
        for (a, act) in t.actions.iter().enumerate() {
            let mut q: f64 = b.iter().map(|&(s, p)| p * act.reward[s]).sum();
            let mut choice = Vec::with_capacity(no);
            for o in 0..no {
                let mut top = (0usize, f64::NEG_INFINITY);
                for (k, gk) in self.g.iter().enumerate() {
                    let row = &gk[a][o * ns..(o + 1) * ns];
                    let x: f64 = b.iter().map(|&(s, p)| p * row[s]).sum();
                    if x > top.1 {
                        top = (k, x);
                    }
                }
                q += self.gamma * top.1;
                choice.push(top.0);
            }
            self.work += (b.len() * no * self.g.len()) as u64;
            if q > best.0 {
                best = (q, a, choice);
            }
        }
        best
    }

    /// The vector of action `a` with choices `choice`.
    fn vector(&mut self, a: usize, choice: &[usize]) -> Vec<f64> {
        let t = self.t;
        let (ns, no) = (t.states, t.observations);
        let reward = &t.actions[a].reward;
        let mut out = Vec::with_capacity(ns);
        for (s, &r) in reward.iter().enumerate().take(ns) {
            let mut x = 0.0;
            for (o, &k) in choice.iter().enumerate() {
                x += self.g[k][a][o * ns + s];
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
                let row = &act.obs[s][j * no..(j + 1) * no];
                for (o, &x) in row.iter().enumerate() {
                    nb[o][s2 as usize] += p * q * x;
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
/// vectors that are best at some joint belief.
pub(super) fn joint_phase(
    model: &mut Model,
    tables: &FlatTables,
    gamma: f64,
    set: Vec<Vector>,
    tol: f64,
) -> AddResult<Vec<Vector>> {
    if set.is_empty() {
        return Ok(set);
    }
    let cur = model.current_vars();
    let mut ph = Phase {
        t: tables,
        gamma,
        alphas: Vec::new(),
        actions: Vec::new(),
        g: Vec::new(),
        work: 0,
    };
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
    let margin = tol * 1e-6;
    let mut fresh = vec![false; old];
    for _ in 0..MAX_SWEEPS {
        if ph.work > WORK {
            break;
        }
        let mut improved = false;
        for b in beliefs.iter().rev() {
            if ph.work > WORK {
                break;
            }
            let (_, now) = ph.best(b);
            let (q, a, choice) = ph.backup(b);
            if q > now + margin {
                let v = ph.vector(a, &choice);
                ph.push(v, a);
                fresh.push(true);
                improved = true;
            }
        }
        let mut keep = vec![false; ph.alphas.len()];
        for b in &beliefs {
            keep[ph.best(b).0] = true;
        }
        let mut k = 0;
        ph.alphas.retain(|_| (keep[k], k += 1).0);
        k = 0;
        ph.actions.retain(|_| (keep[k], k += 1).0);
        k = 0;
        ph.g.retain(|_| (keep[k], k += 1).0);
        k = 0;
        fresh.retain(|_| (keep[k], k += 1).0);
        if !improved {
            break;
        }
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
