//! Observation strategies by predicted beliefs, for models with many observation
//! variables.
//!
//! The exact strategy search of [`super::perseus`] back-projects every vector
//! through every action into a function `g(s, o)` of current state *and*
//! observation variables. With many observation variables that diagram is huge
//! (IPPC sysadmin: 10 state and 10 observation variables, a million leaves). This
//! search never builds a diagram over observations. At a belief point `b` and an
//! action `a` it predicts the next-state marginals, and grows a tree over the
//! observation variables best-first by probability: a node is a partial
//! observation `pi` with its probability and the (factored) posterior given `pi`;
//! splitting it on the next observation variable conditions that posterior on each
//! of its values. Each leaf takes the vector that is best at its posterior, so the
//! strategy is a decision tree with at most `budget` splits, and the number of
//! joint observations never enters.
//!
//! The choice is approximate (the posterior is a product of marginals, and
//! unlikely branches are not split); the vector built from the strategy is exact:
//!
//! ```text
//! alpha(s) = R_a(s) + gamma * sum_{s'} T_a(s'|s) * sum_leaves L_pi(s') * alpha_{k(pi)}(s')
//! ```
//!
//! with `L_pi(s') = prod_{(j, v) in pi} O_j(o_j = v | s')` (the observation
//! functions of unassigned variables sum to one). Perseus keeps a new vector only
//! if it improves its point, so the value function still never decreases.

use std::cmp::Ordering;
use std::collections::BinaryHeap;

use add::{Add, AddResult, FlatSet, NearScratch, Var};

use crate::model::Model;
use crate::solve::factored::FactoredBelief;

/// Most joint assignments of the next-state variables an observation function
/// depends on (conditioning a posterior enumerates them).
const MAX_SUPPORT_ASSIGNMENTS: u128 = 4096;

/// Whether the predictive search applies to `model`: every CPT mentions current
/// variables and its own next variable only (no synchronic arcs), and every
/// observation function mentions its observation variable and at most
/// [`MAX_SUPPORT_ASSIGNMENTS`] joint values of next-state variables only.
pub(crate) fn applicable(model: &mut Model) -> AddResult<bool> {
    let n = model.state_vars.len();
    let cur: Vec<usize> = model.state_vars.iter().map(|s| s.var.index()).collect();
    let next: Vec<usize> = model.state_vars.iter().map(|s| s.next.index()).collect();
    if model.has_synchronic_arcs()? {
        return Ok(false);
    }
    for a in 0..model.actions.len() {
        for j in 0..model.obs_vars.len() {
            let sup = model.mgr.support_mask(model.actions[a].obs[j])?;
            let own = model.obs_vars[j].var.index();
            let foreign = sup
                .iter()
                .enumerate()
                .any(|(x, &on)| on && x != own && !next.contains(&x));
            if foreign || cur.iter().any(|&c| sup[c]) {
                return Ok(false);
            }
            // Conditioning enumerates the joint values of the function's support.
            let joint: u128 = (0..n)
                .filter(|&i| sup[next[i]])
                .map(|i| model.state_vars[i].values.len() as u128)
                .product();
            if joint > MAX_SUPPORT_ASSIGNMENTS {
                return Ok(false);
            }
        }
    }
    Ok(true)
}

/// A node of the observation tree.
struct Node {
    /// Posterior next-state marginals given the node's partial observation.
    marginals: Vec<Vec<f64>>,
    /// Probability of the partial observation.
    mass: f64,
    /// Next observation variable to split on.
    next_obs: usize,
    /// The best vector at the posterior and its value (computed once the tree
    /// is grown, for the nodes that need it: leaves, and nodes with a child of
    /// probability zero).
    best: (usize, f64),
    /// `(observation variable, child per value)`; `None` for a child of
    /// probability zero. Empty for a leaf.
    split: Option<(usize, Vec<Option<usize>>)>,
}

/// The strategy tree of one action at one belief.
pub(crate) struct Tree {
    nodes: Vec<Node>,
}

/// What the vector and strategy built from a [`Tree`] depend on: per node,
/// its best vector and its split (the observation variable and the children).
pub(crate) type Skeleton = Vec<(usize, Option<(usize, Vec<Option<usize>>)>)>;

/// Max-heap entry: the node with the largest mass first (ties: lower index).
struct ByMass(f64, usize);

impl PartialEq for ByMass {
    fn eq(&self, o: &Self) -> bool {
        self.cmp(o) == Ordering::Equal
    }
}
impl Eq for ByMass {}
impl PartialOrd for ByMass {
    fn partial_cmp(&self, o: &Self) -> Option<Ordering> {
        Some(self.cmp(o))
    }
}
impl Ord for ByMass {
    fn cmp(&self, o: &Self) -> Ordering {
        self.0.total_cmp(&o.0).then(o.1.cmp(&self.1))
    }
}

/// [`FlatSet::best`] under a sequence of next-state marginals that differ
/// from the first of them at a few variables: the first is the base of
/// [`FlatSet::best_near`], the later ones recompute only what their
/// differences reach (the same values, bit for bit).
#[derive(Default)]
pub(crate) struct NearValues {
    base: Option<Vec<Vec<f64>>>,
    scratch: NearScratch,
    changed: Vec<usize>,
}

impl NearValues {
    /// The best diagram of `flat` and its value under the next-state
    /// marginals `m` (`flat` must be the same at every call).
    pub(crate) fn best(
        &mut self,
        model: &Model,
        flat: &FlatSet,
        m: &[Vec<f64>],
    ) -> AddResult<Option<(usize, f64)>> {
        let w = FactoredBelief::weights_of(model, m);
        if flat.slots() < NEAR_MIN_SLOTS {
            return flat.best(&w);
        }
        let Some(m0) = &self.base else {
            self.base = Some(m.to_vec());
            return flat.best_base(&w, &mut self.scratch);
        };
        self.changed.clear();
        for (i, s) in model.state_vars.iter().enumerate() {
            if m[i] != m0[i] {
                self.changed.push(s.var.index());
            }
        }
        flat.best_near(&w, &self.changed, &mut self.scratch)
    }
}

/// Sets with fewer slots are evaluated by full passes at every node of a
/// tree: for them the bookkeeping of [`FlatSet::best_near`] costs more than
/// it saves (IPPC game_of_life_1, about 900 slots: the strategy search took
/// 1.22 s instead of 1.02 s, median of 5).
const NEAR_MIN_SLOTS: usize = 4096;

/// Next-state marginals predicted from factored beliefs: per action, every
/// `P(x_i' = v | s)` (the CPT restricted to one value of its next variable)
/// flattened into one [`FlatSet`], so a prediction is one sweep.
#[derive(Clone)]
pub(crate) struct Predictor {
    /// Per action: roots `(i, v)` in order of variable, then value.
    flats: Vec<FlatSet>,
    arity: Vec<usize>,
}

impl Predictor {
    /// The predictor of `model`'s actions.
    pub(crate) fn new(model: &mut Model) -> AddResult<Self> {
        let arity: Vec<usize> = model.state_vars.iter().map(|s| s.values.len()).collect();
        let mut flats = Vec::with_capacity(model.actions.len());
        for a in 0..model.actions.len() {
            let mut rows = Vec::new();
            for (i, &n) in arity.iter().enumerate() {
                let nx = model.state_vars[i].next;
                let cpt = model.actions[a].cpts[i];
                for v in 0..n {
                    rows.push(model.mgr.restrict(cpt, &[(nx, v)])?);
                }
            }
            flats.push(model.mgr.flatten(&rows)?);
        }
        Ok(Predictor { flats, arity })
    }

    /// Predicted next-state marginals after `action` from the factored belief
    /// `b` (exact for the product prior when CPTs have no synchronic arcs).
    pub(crate) fn predict(&self, action: usize, b: &FactoredBelief) -> AddResult<Vec<Vec<f64>>> {
        let all = self.flats[action].expectations(b.weights())?;
        let mut out = Vec::with_capacity(self.arity.len());
        let mut at = 0;
        for &n in &self.arity {
            let mut row: Vec<f64> = all[at..at + n].iter().map(|x| x.max(0.0)).collect();
            at += n;
            let t: f64 = row.iter().sum();
            if t > 0.0 {
                row.iter_mut().for_each(|x| *x /= t);
            }
            out.push(row);
        }
        Ok(out)
    }
}

/// The children of a node split on observation variable `j`: per value, the
/// probability of the value given the node and the conditioned marginals.
/// `None` when the observation function does not depend on the state (no
/// information: the split is skipped).
#[allow(clippy::type_complexity)]
fn condition(
    model: &mut Model,
    action: usize,
    j: usize,
    m: &[Vec<f64>],
) -> AddResult<Option<Vec<(f64, Vec<Vec<f64>>)>>> {
    let o = model.actions[action].obs[j];
    let sup = model.mgr.support_mask(o)?;
    let support: Vec<usize> = (0..model.state_vars.len())
        .filter(|&i| sup[model.state_vars[i].next.index()])
        .collect();
    if support.is_empty() {
        return Ok(None);
    }
    let ov = model.obs_vars[j].var.index();
    let nv = model.obs_vars[j].values.len();
    let mut assign = vec![0usize; model.mgr.var_count()];
    let mut out = Vec::with_capacity(nv);
    for v in 0..nv {
        assign[ov] = v;
        let mut post: Vec<Vec<f64>> = support.iter().map(|&i| vec![0.0; m[i].len()]).collect();
        let mut total = 0.0;
        // Enumerate the support's joint assignments (odometer).
        let mut x = vec![0usize; support.len()];
        loop {
            let mut p = 1.0;
            for (t, &i) in support.iter().enumerate() {
                p *= m[i][x[t]];
                assign[model.state_vars[i].next.index()] = x[t];
            }
            if p > 0.0 {
                p *= model.mgr.eval(o, &assign)?;
                total += p;
                for (t, row) in post.iter_mut().enumerate() {
                    row[x[t]] += p;
                }
            }
            let mut t = 0;
            while t < support.len() {
                x[t] += 1;
                if x[t] < m[support[t]].len() {
                    break;
                }
                x[t] = 0;
                t += 1;
            }
            if t == support.len() {
                break;
            }
        }
        let mut marg = m.to_vec();
        if total > 0.0 {
            for (t, &i) in support.iter().enumerate() {
                marg[i] = post[t].iter().map(|p| p / total).collect();
            }
        }
        out.push((total, marg));
    }
    Ok(Some(out))
}

impl Tree {
    /// Grows the strategy tree of `action` against the vectors `flat`, from the
    /// next-state marginals `marginals` ([`predict`]ed at a belief): best-first by
    /// probability, at most `budget` splits, not splitting nodes whose probability
    /// times `span` (the range of vector values) is at most `cutoff`.
    pub(crate) fn grow(
        model: &mut Model,
        action: usize,
        marginals: Vec<Vec<f64>>,
        flat: &FlatSet,
        span: f64,
        cutoff: f64,
        budget: usize,
    ) -> AddResult<Tree> {
        let unknown = (0usize, f64::NAN);
        let mut nodes = vec![Node {
            marginals,
            mass: 1.0,
            next_obs: 0,
            best: unknown,
            split: None,
        }];
        let n_obs = model.obs_vars.len();
        let mut heap = BinaryHeap::new();
        heap.push(ByMass(1.0, 0));
        let mut splits = 0;
        while let Some(ByMass(mass, n)) = heap.pop() {
            if splits >= budget || mass * span <= cutoff {
                break;
            }
            // Skip observation variables that carry no information here.
            let mut children = None;
            while nodes[n].next_obs < n_obs {
                let j = nodes[n].next_obs;
                nodes[n].next_obs += 1;
                if let Some(c) = condition(model, action, j, &nodes[n].marginals)? {
                    children = Some((j, c));
                    break;
                }
            }
            let Some((j, kids)) = children else {
                continue;
            };
            splits += 1;
            let mut ids = Vec::with_capacity(kids.len());
            for (p, marg) in kids {
                if p <= 0.0 {
                    ids.push(None);
                    continue;
                }
                let id = nodes.len();
                let child_mass = mass * p;
                nodes.push(Node {
                    marginals: marg,
                    mass: child_mass,
                    next_obs: j + 1,
                    best: unknown,
                    split: None,
                });
                heap.push(ByMass(child_mass, id));
                ids.push(Some(id));
            }
            nodes[n].split = Some((j, ids));
        }
        // The nodes' posteriors differ from one another only at the variables
        // their observations depend on.
        let mut near = NearValues::default();
        for node in &mut nodes {
            let needed = match &node.split {
                None => true,
                Some((_, kids)) => kids.iter().any(Option::is_none),
            };
            if needed {
                node.best = near
                    .best(model, flat, &node.marginals)?
                    .unwrap_or((0, f64::NEG_INFINITY));
            }
        }
        Ok(Tree { nodes })
    }

    /// `sum_o P(o | b, a) max_k E_{b^{a,o}}[alpha_k]` as the tree estimates it.
    pub(crate) fn future_value(&self) -> f64 {
        self.nodes
            .iter()
            .filter(|n| n.split.is_none())
            .map(|n| n.mass * n.best.1)
            .sum()
    }

    /// The tree's [`Skeleton`]: two trees of the same skeleton build the same
    /// strategy and, for the same action and set, the same vector (the same
    /// operations in the same order).
    pub(crate) fn skeleton(&self) -> Skeleton {
        self.nodes
            .iter()
            .map(|n| (n.best.0, n.split.clone()))
            .collect()
    }

    /// The strategy as a diagram over observation variables (leaves: vector
    /// indices). A child of probability zero takes its parent's vector.
    pub(crate) fn strategy(&self, model: &mut Model) -> AddResult<Add> {
        let obs: Vec<Var> = model.obs_vars.iter().map(|o| o.var).collect();
        self.strategy_at(model, &obs, 0)
    }

    fn strategy_at(&self, model: &mut Model, obs: &[Var], n: usize) -> AddResult<Add> {
        let node = &self.nodes[n];
        match &node.split {
            None => model.mgr.constant(node.best.0 as f64),
            Some((j, kids)) => {
                let mut children = Vec::with_capacity(kids.len());
                for k in kids {
                    children.push(match k {
                        Some(c) => self.strategy_at(model, obs, *c)?,
                        None => model.mgr.constant(node.best.0 as f64)?,
                    });
                }
                model.mgr.decision(obs[*j], &children)
            }
        }
    }

    /// `sum_o O_a(o | s') alpha_{sigma(o)}(s')` over next-state variables, for the
    /// tree's strategy: per vector, the sum of the leaves' observation
    /// likelihoods, times the vector (primed).
    pub(crate) fn observed_value(
        &self,
        model: &mut Model,
        action: usize,
        alphas: &[Add],
    ) -> AddResult<Add> {
        let mut per_vector: Vec<Option<Add>> = vec![None; alphas.len()];
        let one = model.mgr.one();
        let mut stack = vec![(0usize, one)];
        while let Some((n, like)) = stack.pop() {
            let node = &self.nodes[n];
            match &node.split {
                None => {
                    let k = node.best.0;
                    per_vector[k] = Some(match per_vector[k] {
                        None => like,
                        Some(acc) => model.mgr.plus(acc, like)?,
                    });
                }
                Some((j, kids)) => {
                    let (j, kids, parent_k) = (*j, kids.clone(), node.best.0);
                    let o = model.actions[action].obs[j];
                    let ov = model.obs_vars[j].var;
                    for (v, k) in kids.iter().enumerate() {
                        let lv = model.mgr.restrict(o, &[(ov, v)])?;
                        let l = model.mgr.times(like, lv)?;
                        match k {
                            Some(c) => stack.push((*c, l)),
                            None => {
                                per_vector[parent_k] = Some(match per_vector[parent_k] {
                                    None => l,
                                    Some(acc) => model.mgr.plus(acc, l)?,
                                });
                            }
                        }
                    }
                }
            }
        }
        let prime = model.prime_map();
        let mut h = model.mgr.zero();
        for (k, l) in per_vector.into_iter().enumerate() {
            if let Some(l) = l {
                let ap = model.mgr.rename(alphas[k], &prime)?;
                let t = model.mgr.times(ap, l)?;
                h = model.mgr.plus(h, t)?;
            }
        }
        Ok(h)
    }
}
