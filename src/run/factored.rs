//! Factored belief tracking for policy execution on large models: the belief is
//! a product of per-variable marginals ([`FactoredBelief`]), so an update costs
//! diagram operations on the small CPTs and observation functions, never a
//! diagram over the joint state.
//!
//! # The update
//!
//! After action `a` and observation `o`, from the product belief
//! `b(s) = prod_i b_i(s_i)`:
//!
//! 1. **Prediction.** The prior marginal of each next variable is
//!    `p_k(s_k') = sum_s prod_i b_i(s_i) T_k(s_k' | s, s')`, one
//!    [`add::Manager::weighted_sum_out`] of the CPT with the marginals as
//!    weights (in a topological order of the synchronic arcs: a next-step parent
//!    `s_m'` is weighted by its prior marginal `p_m`). Without synchronic arcs
//!    these are the exact marginals of the one-step prediction of `b`.
//! 2. **Conditioning.** The observation functions, restricted to `o`, are
//!    grouped in *clusters*: two functions are in one cluster when they share a
//!    state variable (current or next). A cluster `c` conditions the next
//!    variables `N_c` its functions mention, and the children of the current
//!    variables they mention (whose CPTs carry that evidence to the next step).
//!    Its diagram is `f_c = prod_{k in N_c} T_k prod_{j in c} O_j(o_j)` (a
//!    product of small diagrams). Observation functions that are constant once
//!    restricted only scale `P(o)`.
//!    - *Pass 1*: the likelihood `L_c(s_i)` that the cluster's evidence gives
//!      each current variable `s_i` of `f_c`: `f_c` summed over everything
//!      else, weighted by the marginals (one weighted sum per variable). The
//!      current marginals conditioned on all the evidence are
//!      `b~_i ∝ b_i prod_c L_c`.
//!    - The next variables no cluster conditions are predicted again from
//!      `b~` (so evidence reaches unobserved variables through their parents).
//!    - *Pass 2*: the posterior over `N_c` is `q_c(s'_{N_c}) ∝ sum f_c`
//!      weighted by `b~_i / L_c` (the other clusters' evidence, not its own
//!      twice) on the current variables and by `p_m` on next-step parents
//!      outside `N_c`; the next marginals of `N_c` are those of `q_c`.
//!
//!    This is one pass of loopy belief propagation on the two-slice network,
//!    with the clusters as exact factors. A cluster over more than
//!    [`MAX_EXACT_CLUSTER_VARS`] state variables (a joint too large to build)
//!    is conditioned one observation function at a time instead, each on the
//!    product of the marginals so far (assumed density filtering).
//!
//! # The approximation and its error
//!
//! The ideal factored filter is Boyen–Koller (BK): project the exact one-step
//! posterior of the product belief onto its marginals. The error of BK stays
//! bounded over time: each projection adds at most an expected KL error `eps`
//! (the mutual information the projection drops), and a stochastic
//! transition with mixing rate `gamma` contracts the accumulated KL error by
//! `(1 - gamma)`, so the expected KL distance to the exact belief stays below
//! `eps / gamma` at every step (Boyen & Koller, UAI 1998).
//!
//! This update equals the BK projection when there are no observations
//! (prediction without synchronic arcs), when the model has one state
//! variable, and when the clusters share no current parents (the belief
//! stays a product: the tests check these to 1e-12). Otherwise it
//! approximates BK itself: pass 2 treats the evidence of different clusters
//! on a shared current variable as independent, and a large cluster is
//! conditioned function by function. Measured against exact tracking
//! (`tests/factored_belief.rs`, `examples/belief_step.rs error`): on a chain
//! of three coupled machines the marginal error is at most 0.15 (mean
//! 0.005), the same as BK's to 1e-5.
//!
//! # Impossible observations
//!
//! The support of a product of marginals contains the support of the joint it
//! came from, and each step above only sums nonnegative terms, so an
//! observation possible under the exact belief has positive probability here.
//! A zero (or non-finite) cluster mass is therefore
//! [`BeliefError::ImpossibleObservation`] (the observation is impossible for
//! the exact belief too, up to underflow), never a NaN belief.

use add::{Add, Manager, Var};

use crate::model::Model;
use crate::run::belief::BeliefError;
use crate::solve::factored::FactoredBelief;

/// How a controller tracks the belief of a POMDP policy.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Hash)]
pub enum BeliefMode {
    /// The exact joint belief, one diagram ([`crate::run::belief`]).
    Exact,
    /// A product of per-variable marginals ([`crate::run::factored`]): an
    /// approximation whose update never builds a joint diagram.
    Factored,
    /// Exact when it is cheap, factored otherwise ([`BeliefMode::resolve`]):
    /// exact on small models, and on large ones exact until the belief's
    /// diagram grows past [`AUTO_MAX_BELIEF_NODES`] nodes in an episode.
    #[default]
    Auto,
}

/// `auto` tracks the exact belief of models with at most this many joint
/// states (and of every model a factored belief cannot run: see
/// [`BeliefMode::resolve`]), so small models never change behaviour (the
/// number of states alone does not tell the cost of an exact step: see
/// [`AUTO_MAX_UPDATE_BUILT`]).
pub const AUTO_EXACT_MAX_STATES: f64 = 512.0;

/// On larger models `auto` starts every episode exact and switches to the
/// factored belief (the marginals of the exact one, then factored updates)
/// once the exact belief's diagram has more than this many nodes. Measured on
/// the IPPC 2011 POMDPs (README, "Belief tracking"): where the exact belief
/// stays a small diagram (crossing traffic, elevators, navigation) exact
/// updates are faster than factored ones; where it grows towards the joint
/// (sysadmin: 2^20 states) an exact step costs seconds.
pub const AUTO_MAX_BELIEF_NODES: usize = 2_000;

/// `auto` on a model of more than [`AUTO_EXACT_MAX_STATES`] states also
/// switches to the factored belief when an exact update would construct more
/// than this many diagram nodes ([`add::Manager::built`], a deterministic
/// measure of work, about a millisecond's worth: at 50,000 sysadmin_1 stayed
/// exact at 5-6 ms a step): the update is stopped at
/// the limit ([`add::Manager::set_build_limit`]) and the step is done
/// factored from the marginals of the belief before it. IPPC sysadmin_2 has
/// only 1,024 states, but its exact update (an elimination whose
/// intermediate diagrams span current and next variables) costs about a
/// second.
pub const AUTO_MAX_UPDATE_BUILT: u64 = 10_000;

impl BeliefMode {
    /// The mode's name as the command line spells it.
    pub fn name(self) -> &'static str {
        match self {
            BeliefMode::Exact => "exact",
            BeliefMode::Factored => "factored",
            BeliefMode::Auto => "auto",
        }
    }

    /// The mode a model runs with: `Exact` and `Factored` as asked (a factored
    /// belief on a model whose unobservable events need the joint is an error,
    /// [`factored_refusal`]); `Auto` is `Exact` for models of at most
    /// [`AUTO_EXACT_MAX_STATES`] joint states and for models with unobservable
    /// observations, and stays `Auto` otherwise: exact until the belief has
    /// more than [`AUTO_MAX_BELIEF_NODES`] nodes or an update would build more
    /// than [`AUTO_MAX_UPDATE_BUILT`] nodes, then factored until the episode
    /// ends.
    pub fn resolve(self, model: &Model) -> Result<BeliefMode, String> {
        match self {
            BeliefMode::Exact => Ok(BeliefMode::Exact),
            BeliefMode::Factored => match factored_refusal(model) {
                Some(why) => Err(why),
                None => Ok(BeliefMode::Factored),
            },
            BeliefMode::Auto => {
                let states: f64 = model
                    .state_vars
                    .iter()
                    .map(|v| v.values.len() as f64)
                    .product();
                if states <= AUTO_EXACT_MAX_STATES || factored_refusal(model).is_some() {
                    Ok(BeliefMode::Exact)
                } else {
                    Ok(BeliefMode::Auto)
                }
            }
        }
    }
}

impl std::str::FromStr for BeliefMode {
    type Err = String;
    fn from_str(s: &str) -> Result<BeliefMode, String> {
        match s {
            "exact" => Ok(BeliefMode::Exact),
            "factored" => Ok(BeliefMode::Factored),
            "auto" => Ok(BeliefMode::Auto),
            other => Err(format!(
                "unknown belief mode `{other}` (expected exact, factored or auto)"
            )),
        }
    }
}

impl std::fmt::Display for BeliefMode {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

/// Why a factored belief cannot track `model`'s belief, if it cannot: an
/// event-driven model with observations that are unobservable online needs
/// the mixture over the unseen events ([`crate::run::belief::unperceived_mixture`]),
/// a function of the joint state and its next copy.
pub fn factored_refusal(model: &Model) -> Option<String> {
    model
        .constraints
        .as_ref()
        .filter(|c| c.has_unobservable())
        .map(|_| {
            "a factored belief cannot follow this model: its observations that are \
             unobservable online need the exact joint belief (use --belief exact or auto)"
                .to_string()
        })
}

/// The structure of one action's factored update.
#[derive(Clone, Debug)]
struct ActionPlan {
    /// State variable indices in a topological order of the synchronic arcs.
    order: Vec<usize>,
    /// Per state variable: the manager variables its CPT sums out in the
    /// prediction (its support without its own next variable).
    cpt_sum: Vec<Vec<Var>>,
    /// The observation clusters.
    clusters: Vec<Cluster>,
}

/// Observation functions that share state variables, and the next variables
/// they mention.
#[derive(Clone, Debug)]
struct Cluster {
    /// Observation function indices.
    obs: Vec<usize>,
    /// State variable indices whose next copy the functions mention, in level
    /// order of their next variables.
    next: Vec<usize>,
    /// Whether the cluster is small enough ([`MAX_EXACT_CLUSTER_VARS`]) to be
    /// conditioned exactly; a larger one is conditioned one observation
    /// function at a time on the product of the marginals.
    exact: bool,
}

/// A cluster that mentions at most this many state variables (current
/// parents of its next variables' CPTs and of its observation functions,
/// and its next variables) is conditioned exactly; the product of its
/// diagrams is a joint over them. A larger cluster (the neighbour counts of
/// IPPC `game_of_life` couple every cell) is conditioned by one observation
/// function at a time, each on the product of the marginals so far (assumed
/// density filtering), which never builds more than one function's diagram.
pub const MAX_EXACT_CLUSTER_VARS: usize = 12;

/// An exact cluster after pass 1: its index, its diagram, and the likelihood
/// it gives each current variable it mentions.
type Built = (usize, Add, Vec<(usize, Vec<f64>)>);

/// What the factored update of each action needs from the model's structure,
/// worked out once (indices only: it survives garbage collections).
#[derive(Clone, Debug)]
pub struct FactoredPlan {
    actions: Vec<ActionPlan>,
}

impl FactoredPlan {
    /// The plan of every action of `model`.
    pub fn new(model: &mut Model) -> Result<FactoredPlan, BeliefError> {
        let n = model.state_vars.len();
        let mut actions = Vec::with_capacity(model.actions.len());
        for a in 0..model.actions.len() {
            let cpts = model.actions[a].cpts.clone();
            let obs = model.actions[a].obs.clone();
            let mut deps = Vec::with_capacity(n);
            let mut cpt_sum = Vec::with_capacity(n);
            for (i, &c) in cpts.iter().enumerate() {
                let sup = model.mgr.support(c)?;
                let own = model.state_vars[i].next;
                deps.push(
                    (0..n)
                        .filter(|&k| k != i && sup.contains(&model.state_vars[k].next))
                        .collect::<Vec<_>>(),
                );
                cpt_sum.push(sup.into_iter().filter(|&v| v != own).collect());
            }
            let order = crate::model::dependency_order(&deps).unwrap_or_else(|_| (0..n).collect());
            let mut cpt_masks = Vec::with_capacity(n);
            for &c in &cpts {
                cpt_masks.push(model.mgr.support_mask(c)?);
            }
            // Per observation function: the next variables it conditions (those
            // it mentions, and the children of the current variables it
            // mentions, whose evidence reaches the next step through their
            // CPTs), and every state variable it touches.
            let mut touched: Vec<Vec<usize>> = Vec::with_capacity(obs.len());
            let mut nexts: Vec<Vec<usize>> = Vec::with_capacity(obs.len());
            for &o in &obs {
                let m = model.mgr.support_mask(o)?;
                let cur: Vec<usize> = (0..n)
                    .filter(|&i| m[model.state_vars[i].var.index()])
                    .collect();
                let nx: Vec<usize> = (0..n)
                    .filter(|&k| {
                        m[model.state_vars[k].next.index()]
                            || cur
                                .iter()
                                .any(|&i| cpt_masks[k][model.state_vars[i].var.index()])
                    })
                    .collect();
                let mut t = cur;
                t.extend(&nx);
                touched.push(t);
                nexts.push(nx);
            }
            // Union-find over observation functions sharing a state variable.
            let mut parent: Vec<usize> = (0..obs.len()).collect();
            fn find(p: &mut [usize], x: usize) -> usize {
                let mut r = x;
                while p[r] != r {
                    r = p[r];
                }
                let mut y = x;
                while p[y] != r {
                    let z = p[y];
                    p[y] = r;
                    y = z;
                }
                r
            }
            let mut owner: Vec<Option<usize>> = vec![None; n];
            for (j, t) in touched.iter().enumerate() {
                for &i in t {
                    match owner[i] {
                        Some(k) => {
                            let (x, y) = (find(&mut parent, k), find(&mut parent, j));
                            parent[x] = y;
                        }
                        None => owner[i] = Some(j),
                    }
                }
            }
            let mut by_root: Vec<Option<usize>> = vec![None; obs.len()];
            let mut clusters: Vec<Cluster> = Vec::new();
            for (j, nx) in nexts.iter().enumerate() {
                let r = find(&mut parent, j);
                let c = match by_root[r] {
                    Some(c) => c,
                    None => {
                        clusters.push(Cluster {
                            obs: Vec::new(),
                            next: Vec::new(),
                            exact: true,
                        });
                        by_root[r] = Some(clusters.len() - 1);
                        clusters.len() - 1
                    }
                };
                clusters[c].obs.push(j);
                clusters[c].next.extend(nx);
            }
            for c in &mut clusters {
                c.next.sort_by_key(|&i| model.state_vars[i].next.index());
                c.next.dedup();
                let mut mask = vec![false; model.mgr.var_count()];
                for &j in &c.obs {
                    let m = model.mgr.support_mask(obs[j])?;
                    mask.iter_mut().zip(m).for_each(|(x, y)| *x |= y);
                }
                for &k in &c.next {
                    mask.iter_mut()
                        .zip(&cpt_masks[k])
                        .for_each(|(x, &y)| *x |= y);
                }
                let vars = model
                    .state_vars
                    .iter()
                    .map(|sv| {
                        usize::from(mask[sv.var.index()]) + usize::from(mask[sv.next.index()])
                    })
                    .sum::<usize>();
                c.exact = vars <= MAX_EXACT_CLUSTER_VARS;
            }
            actions.push(ActionPlan {
                order,
                cpt_sum,
                clusters,
            });
        }
        Ok(FactoredPlan { actions })
    }

    /// The factored update of `belief` after `action` and `observation` (one
    /// value index per observation variable; empty for a model without
    /// observations), as the module docs describe. Returns the new belief and
    /// the observation's probability under this approximation.
    ///
    /// Errors: [`BeliefError::ImpossibleObservation`] when the observation has
    /// probability zero; [`BeliefError::BadAction`] /
    /// [`BeliefError::BadObservation`] for indices out of range.
    pub fn update(
        &self,
        model: &mut Model,
        belief: &FactoredBelief,
        action: usize,
        observation: &[usize],
    ) -> Result<(FactoredBelief, f64), BeliefError> {
        let plan = self
            .actions
            .get(action)
            .ok_or(BeliefError::BadAction(action))?;
        let fixed = crate::run::belief::observed_values(model, observation)?;
        let n = model.state_vars.len();
        let mut weights = belief.weights().to_vec();
        let cpts = model.actions[action].cpts.clone();
        let mut next: Vec<Vec<f64>> = vec![Vec::new(); n];
        // 1. Prediction.
        for &i in &plan.order {
            let sv = &model.state_vars[i];
            let (v, arity) = (sv.next, sv.values.len());
            let r = model
                .mgr
                .weighted_sum_out(cpts[i], &plan.cpt_sum[i], &weights)?;
            let mut p = model.mgr.to_dense(r, &[v])?;
            normalise_row(&mut p, arity);
            weights[v.index()] = p.clone();
            next[i] = p;
        }
        // 2. Conditioning. Pass 1: each exact cluster's product, and the
        // likelihood its evidence gives each current variable it mentions.
        let obs = model.actions[action].obs.clone();
        let mut prob = 1.0;
        let one = model.mgr.one();
        let mut post: Vec<Vec<f64>> = belief.marginals.clone();
        let mut built: Vec<Built> = Vec::new();
        let mut conditioned = vec![false; n];
        for (ci, c) in plan.clusters.iter().enumerate() {
            if !c.exact {
                continue;
            }
            let mut f = one;
            let mut informative = false;
            for &j in &c.obs {
                let r = model.mgr.restrict(obs[j], &fixed)?;
                match model.mgr.constant_value(r)? {
                    Some(x) => prob *= x,
                    None => {
                        informative = true;
                        f = model.mgr.times(f, r)?;
                    }
                }
            }
            if prob == 0.0 || prob.is_nan() {
                return Err(impossible(model, action, observation));
            }
            if !informative {
                continue;
            }
            for &k in &c.next {
                f = model.mgr.times(f, cpts[k])?;
                conditioned[k] = true;
            }
            let sup = model.mgr.support(f)?;
            // The cluster's next variables are summed unweighted (their CPTs
            // are factors of `f`).
            let saved: Vec<Vec<f64>> = c
                .next
                .iter()
                .map(|&k| {
                    let v = model.state_vars[k].next;
                    let arity = model.state_vars[k].values.len();
                    std::mem::replace(&mut weights[v.index()], vec![1.0; arity])
                })
                .collect();
            let mut lik = Vec::new();
            let mut z = f64::NAN;
            for (i, row) in post.iter_mut().enumerate() {
                let v = model.state_vars[i].var;
                if !sup.contains(&v) {
                    continue;
                }
                let others: Vec<Var> = sup.iter().copied().filter(|&w| w != v).collect();
                let l = model.mgr.weighted_sum_out(f, &others, &weights)?;
                let mut l = model.mgr.to_dense(l, &[v])?;
                let t: f64 = l.iter().zip(&belief.marginals[i]).map(|(x, p)| x * p).sum();
                if z.is_nan() {
                    z = t;
                }
                if !(t.is_finite() && t > 0.0) {
                    return Err(impossible(model, action, observation));
                }
                let m = l.iter().cloned().fold(0.0, f64::max);
                l.iter_mut().for_each(|x| *x /= m);
                row.iter_mut().zip(&l).for_each(|(p, x)| *p *= x);
                lik.push((i, l));
            }
            for (&k, w) in c.next.iter().zip(saved) {
                weights[model.state_vars[k].next.index()] = w;
            }
            if !z.is_nan() {
                prob *= z;
            }
            built.push((ci, f, lik));
        }
        for row in &mut post {
            let t: f64 = row.iter().sum();
            if !(t.is_finite() && t > 0.0) {
                return Err(impossible(model, action, observation));
            }
            row.iter_mut().for_each(|x| *x /= t);
        }
        // The other next variables are predicted again from the current
        // marginals conditioned on every exact cluster's evidence.
        let mut w2 = weights.clone();
        for (sv, row) in model.state_vars.iter().zip(&post) {
            w2[sv.var.index()] = row.clone();
        }
        if !built.is_empty() {
            for &i in &plan.order {
                if conditioned[i] {
                    continue;
                }
                let sv = &model.state_vars[i];
                let (v, arity) = (sv.next, sv.values.len());
                let r = model.mgr.weighted_sum_out(cpts[i], &plan.cpt_sum[i], &w2)?;
                let mut p = model.mgr.to_dense(r, &[v])?;
                normalise_row(&mut p, arity);
                w2[v.index()] = p.clone();
                next[i] = p;
            }
        }
        // Pass 2: each exact cluster conditions its next variables, its
        // current variables weighted by the other clusters' evidence.
        for (ci, f, lik) in &built {
            let c = &plan.clusters[*ci];
            let mut wc = weights.clone();
            for (i, l) in lik {
                let sv = &model.state_vars[*i];
                wc[sv.var.index()] = post[*i]
                    .iter()
                    .zip(l)
                    .map(|(p, x)| if *x > 0.0 { p / x } else { 0.0 })
                    .collect();
            }
            let keep: Vec<Var> = c.next.iter().map(|&k| model.state_vars[k].next).collect();
            let sum: Vec<Var> = model
                .mgr
                .support(*f)?
                .into_iter()
                .filter(|v| !keep.contains(v))
                .collect();
            let q = model.mgr.weighted_sum_out(*f, &sum, &wc)?;
            let (z, marg) = cluster_marginals(model, q, &c.next)?;
            if !(z.is_finite() && z > 0.0) {
                return Err(impossible(model, action, observation));
            }
            if lik.is_empty() {
                prob *= z;
            }
            for (&k, m) in c.next.iter().zip(marg) {
                next[k] = m;
            }
        }
        // Clusters too large to be exact: one observation function at a time.
        for c in plan.clusters.iter().filter(|c| !c.exact) {
            for &j in &c.obs {
                let r = model.mgr.restrict(obs[j], &fixed)?;
                prob *= condition_one(model, r, &mut w2, &mut next)?;
                if !(prob.is_finite() && prob > 0.0) {
                    return Err(impossible(model, action, observation));
                }
            }
        }
        if !(prob.is_finite() && prob > 0.0) {
            return Err(impossible(model, action, observation));
        }
        Ok((FactoredBelief::new(model, next), prob))
    }
}

/// Conditions the factored next-state prior (`weights` of the current and next
/// variables, `next` the next marginals) on one restricted observation function
/// `r`: the marginals of its next variables become those of
/// `prod_k p_k(s_k') * sum_s prod_i b_i(s_i) r(s, s')`. Returns the mass, the
/// probability of the observation under that product.
fn condition_one(
    model: &mut Model,
    r: Add,
    weights: &mut [Vec<f64>],
    next: &mut [Vec<f64>],
) -> Result<f64, BeliefError> {
    if let Some(c) = model.mgr.constant_value(r)? {
        return Ok(c);
    }
    let sup = model.mgr.support(r)?;
    let ks: Vec<usize> = (0..model.state_vars.len())
        .filter(|&k| sup.contains(&model.state_vars[k].next))
        .collect();
    let cur: Vec<Var> = model
        .state_vars
        .iter()
        .map(|sv| sv.var)
        .filter(|v| sup.contains(v))
        .collect();
    let q = model.mgr.weighted_sum_out(r, &cur, &*weights)?;
    if ks.is_empty() {
        return Ok(model.mgr.constant_value(q)?.unwrap_or(f64::NAN));
    }
    let nv: Vec<Var> = ks.iter().map(|&k| model.state_vars[k].next).collect();
    let mut z = f64::NAN;
    let mut rows = Vec::with_capacity(ks.len());
    for (i, &v) in nv.iter().enumerate() {
        let others: Vec<Var> = nv.iter().copied().filter(|&w| w != v).collect();
        let m = model.mgr.weighted_sum_out(q, &others, &*weights)?;
        let lik = model.mgr.to_dense(m, &[v])?;
        let mut row: Vec<f64> = lik
            .iter()
            .zip(&weights[v.index()])
            .map(|(l, p)| l * p)
            .collect();
        let t: f64 = row.iter().sum();
        if i == 0 {
            z = t;
        }
        if !(t.is_finite() && t > 0.0) {
            return Ok(0.0);
        }
        row.iter_mut().for_each(|x| *x /= t);
        rows.push(row);
    }
    for ((&k, &v), row) in ks.iter().zip(&nv).zip(rows) {
        weights[v.index()] = row.clone();
        next[k] = row;
    }
    Ok(z)
}

/// The mass `z` of `q` (a diagram over the next variables of `vars`) and the
/// normalised marginal of each of those variables.
fn cluster_marginals(
    model: &mut Model,
    q: Add,
    vars: &[usize],
) -> Result<(f64, Vec<Vec<f64>>), BeliefError> {
    let level: Vec<Var> = vars.iter().map(|&k| model.state_vars[k].next).collect();
    let arity: Vec<usize> = vars
        .iter()
        .map(|&k| model.state_vars[k].values.len())
        .collect();
    let mgr: &mut Manager = &mut model.mgr;
    let mut inds = vec![mgr.one()];
    for (&n, &v) in arity.iter().zip(&level) {
        for j in 0..n {
            inds.push(mgr.indicator(v, j)?);
        }
    }
    let all = mgr.sum_of_products(q, &inds, &level)?;
    let z = all[0];
    let mut rest = &all[1..];
    let mut out = Vec::with_capacity(vars.len());
    for &n in &arity {
        let (m, r) = rest.split_at(n);
        rest = r;
        let mut row: Vec<f64> = m.iter().map(|&x| (x / z).max(0.0)).collect();
        normalise_row(&mut row, m.len());
        out.push(row);
    }
    Ok((z, out))
}

/// Scales a row of nonnegative numbers to sum to 1 (a row without positive
/// finite mass becomes uniform: it cannot occur for a CPT, which sums to 1).
fn normalise_row(p: &mut Vec<f64>, arity: usize) {
    p.resize(arity, 0.0);
    let t: f64 = p.iter().map(|x| x.max(0.0)).sum();
    if t.is_finite() && t > 0.0 {
        p.iter_mut().for_each(|x| *x = x.max(0.0) / t);
    } else {
        p.iter_mut().for_each(|x| *x = 1.0 / arity as f64);
    }
}

fn impossible(model: &Model, action: usize, observation: &[usize]) -> BeliefError {
    BeliefError::ImpossibleObservation {
        action: model.actions[action].name.clone(),
        observation: model
            .obs_vars
            .iter()
            .zip(observation)
            .map(|(v, &x)| format!("{}={}", v.name, v.values[x]))
            .collect::<Vec<_>>()
            .join(" "),
    }
}

/// `E_b[alpha_k]` for every diagram of `alphas` (over current state variables)
/// under a factored belief, in one memoised pass
/// ([`add::Manager::expectations`]): no joint diagram is built.
pub fn values_of(
    model: &mut Model,
    belief: &FactoredBelief,
    alphas: &[Add],
) -> Result<Vec<f64>, BeliefError> {
    Ok(model.mgr.expectations(alphas, belief.weights())?)
}
