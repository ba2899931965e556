//! The states reachable from the initial state, step by step (forward image
//! computation on 0/1 diagrams), for value iteration restricted to them.
//!
//! Layer `t` holds every state reachable within `t` steps from a state the
//! initial distribution gives a positive probability, under any actions. A
//! value with `k` steps to go is needed only at decision `H - k`, so only on
//! layer `H - k`: an exact backup of a value that is right on layer `t + 1` is
//! right on layer `t` (the successors of layer `t` lie in layer `t + 1`), and
//! anything may stand elsewhere. The value diagrams are then simplified on
//! their layer ([`add::Manager::simplify_on`]), which is where the gain is:
//! values of states that cannot occur (two positions of one robot at once)
//! need not be represented.

use add::{Add, AddResult, UnaryOp, Var};

use crate::model::Model;

/// Reachable states by number of steps from the start.
#[derive(Clone, Debug)]
pub struct Reachable {
    /// `layers[t]`: the 0/1 indicator, over current-state variables, of the
    /// states reachable within `t` steps.
    pub layers: Vec<Add>,
    /// Whether the last layer is closed under every action (every later layer
    /// equals it).
    pub closed: bool,
    /// The number of states in the last layer (exact up to 2^53).
    pub states: f64,
    /// Whether each layer holds every state.
    whole: Vec<bool>,
}

impl Reachable {
    /// The states reachable within `t` steps.
    pub fn layer(&self, t: usize) -> Add {
        self.layers[t.min(self.layers.len() - 1)]
    }

    /// Layer `t` as a care set: `None` when it holds every state.
    pub fn care(&self, t: usize) -> Option<Add> {
        let t = t.min(self.layers.len() - 1);
        (!self.whole[t]).then_some(self.layers[t])
    }

    /// Computes layers `0..=steps` (all until closed when `steps` is `None`),
    /// stopping early once a layer is closed. With a `budget`, fails with
    /// [`add::AddError::BuildLimit`] after that many node constructions
    /// ([`add::Manager::built`]), so that where the layers are costly (IPPC
    /// traffic_3) a caller can go on without them, the same way on every run.
    pub fn compute(
        model: &mut Model,
        steps: Option<usize>,
        budget: Option<u64>,
    ) -> AddResult<Reachable> {
        let built = model.mgr.built();
        model
            .mgr
            .set_build_limit(budget.map(|b| built.saturating_add(b)));
        let r = Self::layers(model, steps);
        model.mgr.set_build_limit(None);
        r
    }

    fn layers(model: &mut Model, steps: Option<usize>) -> AddResult<Reachable> {
        let start = model.mgr.unary(UnaryOp::NonZero, model.init)?;
        let (mut relations, moves) = transition_relations(model)?;
        let cur = model.current_vars();
        let mut layers = vec![start];
        let mut frontier = start;
        let mut closed = false;
        while steps.is_none_or(|s| layers.len() <= s) {
            let mut new = model.mgr.zero();
            for (a, mv) in moves.iter().enumerate() {
                let img = image(&mut model.mgr, frontier, &relations[a], mv)?;
                new = model.mgr.max(new, img)?;
                if model.mgr.stats().nodes > GC_NODES {
                    let mut roots = (&mut layers, &mut frontier, &mut new, &mut relations);
                    model.gc(&mut roots)?;
                }
            }
            // (Read after the images: a collection renumbers the layers.)
            let last = *layers.last().expect("non-empty");
            let next = model.mgr.max(last, new)?;
            if next == last {
                closed = true;
                break;
            }
            let outside = model.mgr.unary(UnaryOp::Less(0.5), last)?;
            frontier = model.mgr.times(next, outside)?;
            layers.push(next);
        }
        let last = *layers.last().expect("non-empty");
        let n = model.mgr.sum_out(last, &cur)?;
        let states = model.mgr.constant_value(n)?.unwrap_or(f64::NAN);
        let one = model.mgr.one();
        let whole = layers.iter().map(|&l| l == one).collect();
        Ok(Reachable {
            layers,
            closed,
            states,
            whole,
        })
    }

    /// Every layer, for garbage collection.
    pub fn roots(&mut self) -> &mut Vec<Add> {
        &mut self.layers
    }
}

/// The node constructions a solve lets the layers take (recon_3's took 113
/// million, about 54 s on this project's 2-core machine; traffic_1's 31
/// million).
pub const REACH_BUDGET: u64 = 300_000_000;

/// Garbage is collected between images once the manager holds this many
/// nodes.
const GC_NODES: usize = 4_000_000;

/// What one action's relations move (the relations themselves are kept
/// apart, as roots for garbage collection).
struct Move {
    /// Supports of the relations.
    sups: Vec<Vec<bool>>,
    /// The current-state variables of the variables that may change.
    vars: Vec<Var>,
    /// Their next-state variables, renamed back to current ones.
    back: Vec<(Var, Var)>,
}

/// Per action (actions with the same CPTs share one), the 0/1 relations
/// `[P_a(x_i' | ...) > 0]` of the state variables it may change, and what
/// they move. A variable whose relation is `x_i' = x_i` (a frame axiom) and
/// whose next-state variable no other relation mentions is left out: its
/// current variable stands for its next one in the image.
fn transition_relations(model: &mut Model) -> AddResult<(Vec<Vec<Add>>, Vec<Move>)> {
    let n = model.state_vars.len();
    let mut same = Vec::with_capacity(n);
    for sv in &model.state_vars {
        let m = &mut model.mgr;
        let mut eq = m.zero();
        for x in 0..sv.values.len() {
            let a = m.indicator(sv.var, x)?;
            let b = m.indicator(sv.next, x)?;
            let both = m.times(a, b)?;
            eq = m.plus(eq, both)?;
        }
        same.push(eq);
    }
    let mut seen: Vec<Vec<Add>> = Vec::new();
    let (mut rels, mut moves) = (Vec::new(), Vec::new());
    for a in 0..model.actions.len() {
        let cpts = model.actions[a].cpts.clone();
        if seen.contains(&cpts) {
            continue;
        }
        let mut all = Vec::with_capacity(n);
        for &c in &cpts {
            let r = model.mgr.unary(UnaryOp::NonZero, c)?;
            all.push((r, model.mgr.support_mask(r)?));
        }
        let frame: Vec<bool> = (0..n)
            .map(|i| {
                let next = model.state_vars[i].next.index();
                all[i].0 == same[i] && (0..n).all(|k| k == i || !all[k].1[next])
            })
            .collect();
        let mut mv = Move {
            sups: Vec::new(),
            vars: Vec::new(),
            back: Vec::new(),
        };
        let mut rel = Vec::new();
        for (i, (r, sup)) in all.into_iter().enumerate() {
            if frame[i] {
                continue;
            }
            let sv = &model.state_vars[i];
            rel.push(r);
            mv.sups.push(sup);
            mv.vars.push(sv.var);
            mv.back.push((sv.next, sv.var));
        }
        seen.push(cpts);
        rels.push(rel);
        moves.push(mv);
    }
    Ok((rels, moves))
}

/// The image of `set` under one action: `exists x. set(x) * prod_i
/// rel_i(x, x')` over the variables the action may change (the others keep
/// their values), renamed back to current-state variables. The current
/// variables are quantified one at a time, each once the factors that
/// mention it are multiplied (smallest such bucket first).
fn image(mgr: &mut add::Manager, set: Add, rel: &[Add], mv: &Move) -> AddResult<Add> {
    let mut pool: Vec<(Add, Vec<bool>)> =
        rel.iter().copied().zip(mv.sups.iter().cloned()).collect();
    pool.push((set, mgr.support_mask(set)?));
    let mut left: Vec<Var> = mv.vars.clone();
    while !left.is_empty() {
        let width = |v: Var, pool: &[(Add, Vec<bool>)]| {
            let mut union = vec![false; pool[0].1.len()];
            for (_, s) in pool.iter().filter(|(_, s)| s[v.index()]) {
                for (u, &b) in union.iter_mut().zip(s) {
                    *u |= b;
                }
            }
            union.iter().filter(|&&b| b).count()
        };
        let (p, _) = left
            .iter()
            .enumerate()
            .map(|(p, &v)| (p, width(v, &pool)))
            .min_by_key(|&(p, w)| (w, left[p].index()))
            .expect("non-empty");
        let v = left.remove(p);
        let mut bucket = Vec::new();
        // A superset of the result's support: the bucket's, less `v`.
        let mut support = vec![false; pool[0].1.len()];
        let mut rest = Vec::with_capacity(pool.len());
        for (f, s) in pool {
            if s[v.index()] {
                bucket.push(f);
                for (u, &b) in support.iter_mut().zip(&s) {
                    *u |= b;
                }
            } else {
                rest.push((f, s));
            }
        }
        support[v.index()] = false;
        pool = rest;
        let Some(last) = bucket.pop() else {
            continue;
        };
        let mut product = mgr.one();
        for f in bucket {
            product = mgr.times(product, f)?;
        }
        let q = mgr.and_exists(product, last, &[v])?;
        if q == mgr.zero() {
            return Ok(q);
        }
        pool.push((q, support));
    }
    let mut product = mgr.one();
    for (f, _) in pool {
        product = mgr.times(product, f)?;
    }
    mgr.rename(product, &mv.back)
}
