//! Online lookahead: a depth-`D` expectimax search from the current exact
//! belief, with an offline policy's alpha vectors as leaf values.
//!
//! For a belief `b` at decision step `t`,
//!
//! ```text
//! Q_d(b, a) = E_b[R_a] + IR(b) + gamma * sum_o P(o | b, a) V_{d-1}(b'_{a,o})
//! V_d(b)    = max_{a allowed} Q_d(b, a)                    (d >= 1)
//! V_0(b)    = max_k E_b[alpha_k]   over the vector set of the step reached
//! ```
//!
//! and the action is the argmax of `Q_D(b, ·)` at the root. `b'_{a,o}` is the
//! exact update ([`UpdatePlan::update`]).
//!
//! - **Finite horizons**: a node `k` steps below the root is decision `t + k`;
//!   its leaf uses that step's vector set, and past the horizon the value is
//!   zero, so the depth is capped by the steps to go (with `D` at least the
//!   steps to go the search is exact over the rest of the episode).
//! - **Observations**: the joint observations of positive probability
//!   (`P(o | b, a)`, one diagram over the observation variables) are
//!   enumerated when there are at most `max(`[`ENUMERATE_MAX`]`, N)` of them;
//!   otherwise `N` (`samples`, default [`DEFAULT_SAMPLES`]) are drawn from
//!   `P(o | b, a)` (sparse sampling, Kearns et al. 2002), each distinct one
//!   weighted by its count / `N`. Every draw comes from a generator seeded from
//!   the search's seed and the node's path (child indices), so a search is
//!   reproducible. The actions of one node draw with the same seed (common
//!   random numbers: where their observation distributions agree they see the
//!   same observations, so their `Q` differ less by chance).
//! - **Time budget**: iterative deepening, depth 1, 2, … up to `D`; the result
//!   is that of the deepest depth completed within the budget (checked at every
//!   node and inside long diagram operations through the manager's deadline).
//!   When not even depth 1 completes, the offline policy's action is kept
//!   (reported depth 0). Expansions (`P(o | b, a)` and the next beliefs) are
//!   memoised across the depths of one decision. With a budget that cuts the
//!   search, the depth reached depends on the machine's speed; without one
//!   (or with one that is never reached) the search is deterministic.
//! - **Ties**: the offline policy's action when its `Q` is within `1e-9`
//!   (relative) of the best, else the first best allowed action.
//! - **Information rewards (POMDP-IR)**: the IR choice changes only the reward
//!   and is made at each node's belief as the controller makes it (per factor
//!   the value of largest expected reward, ties to the null value), so `IR(b)`
//!   is the sum of those expected rewards; leaves value each vector with the IR
//!   choices of their belief, as [`crate::run::Controller`] does.
//! - **Action constraints**: the root searches the allowed actions it is given;
//!   below, the actions `C(a, o)` allows after the edge's action and
//!   observation. Models with observations that are unobservable online are
//!   refused by the controller (the perceived-event process is not searched).

use std::collections::HashMap;
use std::rc::Rc;
use std::sync::atomic::Ordering;
use std::time::{Duration, Instant};

use add::{Add, AddError, Var};
use rand::rngs::StdRng;
use rand::{Rng, SeedableRng};

use crate::model::Model;
use crate::run::belief::{self, Belief, BeliefError, UpdatePlan};
use crate::solve::perseus::ir::prefer_null;

/// At most this many joint observations of positive probability are
/// enumerated below a node (or `samples`, if larger); more are sampled.
pub const ENUMERATE_MAX: u128 = 32;

/// The observations drawn per (belief, action) under sparse sampling, unless
/// [`LookaheadOptions::samples`] says otherwise.
pub const DEFAULT_SAMPLES: usize = 8;

/// A `Q` this close to the best (relative to `max(1, |best|)`) is a tie.
const TIE: f64 = 1e-9;

/// How a controller searches ahead (see the module docs).
#[derive(Clone, Debug, PartialEq)]
pub struct LookaheadOptions {
    /// The depth `D` of the search (at least 1).
    pub depth: usize,
    /// The time budget of one decision (`None`: none; the full depth is
    /// searched).
    pub step_time: Option<Duration>,
    /// Observations drawn per (belief, action) when they are too many to
    /// enumerate (at least 1).
    pub samples: usize,
    /// The seed of the sparse sampling; decision `t` of a controller's `e`-th
    /// episode searches with a seed derived from it, `e` and `t`.
    pub seed: u64,
}

impl LookaheadOptions {
    /// Depth `depth`, no time budget, [`DEFAULT_SAMPLES`] samples, seed 1.
    pub fn new(depth: usize) -> LookaheadOptions {
        LookaheadOptions {
            depth,
            step_time: None,
            samples: DEFAULT_SAMPLES,
            seed: 1,
        }
    }

    /// Checks the values: a depth and a sample count of at least 1, a time
    /// budget that is positive.
    pub fn validate(&self) -> Result<(), String> {
        if self.depth == 0 {
            return Err("the lookahead depth must be at least 1".into());
        }
        if self.samples == 0 {
            return Err("the lookahead must draw at least 1 observation sample".into());
        }
        if self.step_time.is_some_and(|d| d.is_zero()) {
            return Err("the step time must be positive".into());
        }
        Ok(())
    }
}

/// The alpha vectors of one decision step, as leaf values.
#[derive(Clone, Debug, Default)]
pub struct LeafSet {
    /// The vectors (diagrams over current state variables).
    pub alphas: Vec<Add>,
    /// Each vector's action.
    pub actions: Vec<usize>,
    /// Each vector's IR choices (one per IR factor; `usize::MAX`: unknown,
    /// taken as the belief's).
    pub ir: Vec<Vec<usize>>,
}

/// What one search is about.
pub struct Problem<'a> {
    /// The belief at the root (the current belief).
    pub belief: Belief,
    /// The belief update plan of the model.
    pub plan: &'a UpdatePlan,
    /// The discount.
    pub discount: f64,
    /// Decisions left, this one included (`None`: infinite horizon).
    pub steps_to_go: Option<usize>,
    /// `leaves[k]`: the vector set of the decision `k` steps after this one
    /// (the last one for larger `k`; not empty).
    pub leaves: &'a [LeafSet],
    /// The actions allowed at the root (not empty).
    pub allowed: &'a [usize],
    /// The offline policy's action and value at the root (the fallback, and
    /// the preferred action among ties).
    pub offline: (usize, f64),
    /// The seed of this decision's draws.
    pub seed: u64,
}

/// What a search found.
#[derive(Clone, Debug, PartialEq)]
pub struct LookaheadReport {
    /// The action chosen.
    pub action: usize,
    /// Its `Q` at the depth reached (the offline value at depth 0).
    pub value: f64,
    /// The deepest depth completed (0: none, the offline action was kept).
    pub depth: usize,
    /// The depth searched for: `D` capped by the steps to go.
    pub target: usize,
    /// `(action, Q)` of every root action at the depth reached.
    pub q: Vec<(usize, f64)>,
    /// (belief, action) pairs expanded.
    pub expansions: u64,
    /// The wall time of the search.
    pub elapsed: Duration,
}

/// Why a search stopped early.
enum Stop {
    /// The time budget ran out.
    Time,
    /// An error.
    Err(BeliefError),
}

impl From<BeliefError> for Stop {
    fn from(e: BeliefError) -> Stop {
        Stop::Err(e)
    }
}

impl From<AddError> for Stop {
    fn from(e: AddError) -> Stop {
        Stop::Err(BeliefError::Add(e))
    }
}

/// The root's choice at one depth.
struct Choice {
    action: usize,
    value: f64,
    q: Vec<(usize, f64)>,
}

/// One child of a (belief, action) pair.
struct Child {
    weight: f64,
    belief: Belief,
    obs: Vec<usize>,
}

/// A (belief, action) pair expanded.
struct Expansion {
    children: Vec<Child>,
}

/// The IR part of a belief: the expected reward of each value of each
/// factor, the choice per factor and the sum of the chosen expectations.
struct IrAt {
    total: f64,
    choice: Vec<usize>,
    expected: Vec<Vec<f64>>,
}

/// A splitmix64 step: a well-mixed function of `x`.
fn mix(x: u64) -> u64 {
    let mut z = x.wrapping_add(0x9E37_79B9_7F4A_7C15);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// The seed of decision `step` of episode `episode` under `seed`.
pub fn decision_seed(seed: u64, episode: u64, step: u64) -> u64 {
    mix(mix(mix(seed) ^ episode) ^ step)
}

struct Search<'a, 'p> {
    p: &'a Problem<'p>,
    samples: usize,
    deadline: Option<Instant>,
    /// `(observation index, variable)` in level order.
    obs: Vec<(usize, Var)>,
    n_actions: usize,
    expansions: HashMap<(Add, usize), Rc<Expansion>>,
    rewards: HashMap<(Add, usize), f64>,
    ir: HashMap<Add, Rc<IrAt>>,
    leaf: HashMap<(Add, usize, Vec<usize>), f64>,
    expanded: u64,
}

/// Runs the search of `p` (see the module docs). The manager's interrupt is
/// tightened to the budget's deadline during the search and put back after.
pub fn search(
    model: &mut Model,
    p: &Problem<'_>,
    opts: &LookaheadOptions,
) -> Result<LookaheadReport, BeliefError> {
    let start = Instant::now();
    let target = opts.depth.min(p.steps_to_go.unwrap_or(usize::MAX));
    let deadline = opts.step_time.map(|d| start + d);
    let (old_deadline, old_stop) = model.mgr.interrupt();
    let tight = match (old_deadline, deadline) {
        (Some(a), Some(b)) => Some(a.min(b)),
        (a, b) => a.or(b),
    };
    model.mgr.set_interrupt(tight, old_stop.clone());
    let mut obs: Vec<(usize, Var)> = model
        .obs_vars
        .iter()
        .enumerate()
        .map(|(j, ov)| (j, ov.var))
        .collect();
    obs.sort_by_key(|&(_, v)| v.index());
    let mut s = Search {
        p,
        samples: opts.samples.max(1),
        deadline,
        obs,
        n_actions: model.actions.len(),
        expansions: HashMap::new(),
        rewards: HashMap::new(),
        ir: HashMap::new(),
        leaf: HashMap::new(),
        expanded: 0,
    };
    let mut best: Option<(Choice, usize)> = None;
    let mut failure = None;
    let b = p.belief;
    for d in 1..=target {
        match s.root(model, b, d) {
            Ok(c) => best = Some((c, d)),
            Err(Stop::Time) => break,
            Err(Stop::Err(e)) => {
                failure = Some(e);
                break;
            }
        }
    }
    model.mgr.set_interrupt(old_deadline, old_stop.clone());
    if let Some(e) = failure {
        let external = old_stop.is_some_and(|f| f.load(Ordering::SeqCst))
            || old_deadline.is_some_and(|d| Instant::now() >= d);
        let budget = matches!(e, BeliefError::Add(AddError::Interrupted)) && !external;
        if !budget {
            return Err(e);
        }
    }
    let (c, depth) = best.unwrap_or((
        Choice {
            action: p.offline.0,
            value: p.offline.1,
            q: Vec::new(),
        },
        0,
    ));
    Ok(LookaheadReport {
        action: c.action,
        value: c.value,
        depth,
        target,
        q: c.q,
        expansions: s.expanded,
        elapsed: start.elapsed(),
    })
}

impl Search<'_, '_> {
    fn check_time(&self) -> Result<(), Stop> {
        match self.deadline {
            Some(d) if Instant::now() >= d => Err(Stop::Time),
            _ => Ok(()),
        }
    }

    /// Maps an interrupt of a diagram operation to the budget when the
    /// deadline has passed.
    fn op<T>(&self, r: Result<T, BeliefError>) -> Result<T, Stop> {
        match r {
            Ok(x) => Ok(x),
            Err(BeliefError::Add(AddError::Interrupted))
                if self.deadline.is_some_and(|d| Instant::now() >= d) =>
            {
                Err(Stop::Time)
            }
            Err(e) => Err(Stop::Err(e)),
        }
    }

    /// The root at depth `d`: the chosen action, its `Q`, every `Q`.
    fn root(&mut self, model: &mut Model, b: Belief, d: usize) -> Result<Choice, Stop> {
        let mut q = Vec::with_capacity(self.p.allowed.len());
        for &a in self.p.allowed {
            let x = self.q(model, b, a, 0, d, self.p.seed)?;
            q.push((a, x));
        }
        let mut best: Option<(usize, f64)> = None;
        for &(a, x) in &q {
            if best.is_none_or(|(_, y)| x > y) {
                best = Some((a, x));
            }
        }
        let (mut a, mut v) = best.unwrap_or((self.p.offline.0, self.p.offline.1));
        if let Some(&(off, x)) = q.iter().find(|(b, _)| *b == self.p.offline.0) {
            if x >= v - TIE * v.abs().max(1.0) {
                a = off;
                v = x;
            }
        }
        Ok(Choice {
            action: a,
            value: v,
            q,
        })
    }

    /// `V` of a node `k` steps below the root with `remaining` levels to go.
    fn value(
        &mut self,
        model: &mut Model,
        b: Belief,
        k: usize,
        remaining: usize,
        allowed: &[usize],
        seed: u64,
    ) -> Result<f64, Stop> {
        if self.p.steps_to_go.is_some_and(|h| k >= h) {
            return Ok(0.0);
        }
        self.check_time()?;
        if remaining == 0 {
            return self.leaf_value(model, b, k, allowed);
        }
        let mut best = f64::NEG_INFINITY;
        for &a in allowed {
            let x = self.q(model, b, a, k, remaining, seed)?;
            if x > best {
                best = x;
            }
        }
        Ok(best)
    }

    /// `Q` of action `a` at a node `k` steps below the root.
    fn q(
        &mut self,
        model: &mut Model,
        b: Belief,
        a: usize,
        k: usize,
        remaining: usize,
        seed: u64,
    ) -> Result<f64, Stop> {
        let r = self.reward(model, b, a)? + self.ir_at(model, b)?.total;
        if self.p.steps_to_go.is_some_and(|h| k + 1 >= h) {
            return Ok(r);
        }
        let e = self.expand(model, b, a, seed)?;
        let mut future = 0.0;
        for (i, c) in e.children.iter().enumerate() {
            let allowed = self.allowed_after(model, a, &c.obs);
            let cs = mix(seed ^ mix(0x1_0000_0000 + i as u64));
            future += c.weight * self.value(model, c.belief, k + 1, remaining - 1, &allowed, cs)?;
        }
        Ok(r + self.p.discount * future)
    }

    fn allowed_after(&self, model: &Model, a: usize, o: &[usize]) -> Vec<usize> {
        match &model.constraints {
            Some(c) => {
                let set = c.allowed_after(a, o, self.n_actions);
                let v: Vec<usize> = (0..self.n_actions).filter(|&b| set[b]).collect();
                if v.is_empty() {
                    (0..self.n_actions).collect()
                } else {
                    v
                }
            }
            None => (0..self.n_actions).collect(),
        }
    }

    fn reward(&mut self, model: &mut Model, b: Belief, a: usize) -> Result<f64, Stop> {
        if let Some(&r) = self.rewards.get(&(b.dd, a)) {
            return Ok(r);
        }
        let reward = model.actions[a].reward;
        let r = self.op(belief::value_of(model, &b, reward))?;
        self.rewards.insert((b.dd, a), r);
        Ok(r)
    }

    fn ir_at(&mut self, model: &mut Model, b: Belief) -> Result<Rc<IrAt>, Stop> {
        if let Some(x) = self.ir.get(&b.dd) {
            return Ok(x.clone());
        }
        let mut total = 0.0;
        let mut choice = Vec::with_capacity(model.ir_factors.len());
        let mut expected = Vec::with_capacity(model.ir_factors.len());
        for f in 0..model.ir_factors.len() {
            let e = self.op(belief::values_of(model, &b, &model.ir_factors[f].rewards))?;
            let c = prefer_null(&mut model.mgr, &model.ir_factors[f], &e)?;
            total += e[c];
            choice.push(c);
            expected.push(e);
        }
        let x = Rc::new(IrAt {
            total,
            choice,
            expected,
        });
        self.ir.insert(b.dd, x.clone());
        Ok(x)
    }

    /// `max_k` of the IR-adjusted `E_b[alpha_k]` over the vectors of the set
    /// of step `k` whose action is allowed (every vector if none is).
    fn leaf_value(
        &mut self,
        model: &mut Model,
        b: Belief,
        k: usize,
        allowed: &[usize],
    ) -> Result<f64, Stop> {
        let key = (b.dd, k, allowed.to_vec());
        if let Some(&v) = self.leaf.get(&key) {
            return Ok(v);
        }
        let leaves = self.p.leaves;
        let set = &leaves[k.min(leaves.len() - 1)];
        let mut values = self.op(belief::values_of(model, &b, &set.alphas))?;
        if !model.ir_factors.is_empty() {
            let ir = self.ir_at(model, b)?;
            for (f, &best) in ir.choice.iter().enumerate() {
                let e = &ir.expected[f];
                for (x, own) in values.iter_mut().zip(&set.ir) {
                    let own = own[f];
                    if own != usize::MAX && own != best {
                        *x += e[best] - e[own];
                    }
                }
            }
        }
        let mut best = f64::NEG_INFINITY;
        let mut any = f64::NEG_INFINITY;
        for (x, a) in values.iter().zip(&set.actions) {
            any = any.max(*x);
            if allowed.contains(a) {
                best = best.max(*x);
            }
        }
        let v = if best > f64::NEG_INFINITY { best } else { any };
        let v = if v.is_finite() { v } else { 0.0 };
        self.leaf.insert(key, v);
        Ok(v)
    }

    /// The children of `(b, a)`: the observations of positive probability
    /// (enumerated or sampled) with their weights and next beliefs.
    fn expand(
        &mut self,
        model: &mut Model,
        b: Belief,
        a: usize,
        seed: u64,
    ) -> Result<Rc<Expansion>, Stop> {
        if let Some(e) = self.expansions.get(&(b.dd, a)) {
            return Ok(e.clone());
        }
        self.expanded += 1;
        let dist = self.op(observation_distribution(model, &b, a))?;
        let limit = ENUMERATE_MAX.max(self.samples as u128);
        let vars: Vec<Var> = self.obs.iter().map(|&(_, v)| v).collect();
        let mut memo = HashMap::new();
        let count = count_positive(model, dist, &vars, 0, limit + 1, &mut memo)?;
        let mut drawn: Vec<(Vec<usize>, f64)> = Vec::new();
        if count <= limit {
            let mut path = Vec::with_capacity(vars.len());
            enumerate(model, dist, &vars, &mut path, &mut drawn)?;
        } else {
            let mut rng = StdRng::seed_from_u64(seed);
            let mut counts: HashMap<Vec<usize>, usize> = HashMap::new();
            for _ in 0..self.samples {
                self.check_time()?;
                let o = sample(model, dist, &vars, &mut rng)?;
                let n = counts.entry(o.clone()).or_insert(0);
                if *n == 0 {
                    drawn.push((o, 0.0));
                }
                *n += 1;
            }
            for (o, w) in &mut drawn {
                *w = counts[o] as f64;
            }
        }
        let total: f64 = drawn.iter().map(|(_, w)| *w).sum();
        let mut children = Vec::with_capacity(drawn.len());
        for (sorted, w) in drawn {
            self.check_time()?;
            // Back from level order to the model's order of observation variables.
            let mut o = vec![0usize; self.obs.len()];
            for (&(j, _), &x) in self.obs.iter().zip(&sorted) {
                o[j] = x;
            }
            match self.p.plan.update(model, &b, a, &o) {
                Ok(nb) => children.push(Child {
                    weight: w,
                    belief: nb,
                    obs: o,
                }),
                Err(BeliefError::ImpossibleObservation { .. }) => {}
                Err(e) => return Err(self.op::<()>(Err(e)).unwrap_err()),
            }
        }
        let kept: f64 = children.iter().map(|c| c.weight).sum();
        if kept > 0.0 && total > 0.0 {
            for c in &mut children {
                c.weight /= kept;
            }
        }
        let e = Rc::new(Expansion { children });
        self.expansions.insert((b.dd, a), e.clone());
        Ok(e)
    }
}

/// `P(o | b, a)` as a diagram over the observation variables:
/// `sum_{s, s'} b(s) prod_i T_i(s_i' | s, s') prod_j O_j(o_j | s', s)`.
pub fn observation_distribution(
    model: &mut Model,
    b: &Belief,
    a: usize,
) -> Result<Add, BeliefError> {
    let act = model.actions.get(a).ok_or(BeliefError::BadAction(a))?;
    let mut factors = Vec::with_capacity(1 + act.cpts.len() + act.obs.len());
    factors.push(b.dd);
    factors.extend_from_slice(&act.cpts);
    factors.extend_from_slice(&act.obs);
    let mut order = model.current_vars();
    order.extend(model.next_vars());
    Ok(model.mgr.multiply_sum_out(&factors, &order)?)
}

/// The children of `f`'s top node for variable `v` (`f` repeated when it does
/// not test `v`).
fn kids(model: &Model, f: Add, v: Var) -> Result<Vec<Add>, AddError> {
    if model.mgr.top_var(f)? == Some(v) {
        model.mgr.children(f)
    } else {
        Ok(vec![f; model.mgr.arity(v)])
    }
}

/// The number of assignments of `vars[j..]` where `f` is positive, stopping
/// at `cap`.
fn count_positive(
    model: &Model,
    f: Add,
    vars: &[Var],
    j: usize,
    cap: u128,
    memo: &mut HashMap<(Add, usize), u128>,
) -> Result<u128, AddError> {
    if j == vars.len() {
        let p = model.mgr.constant_value(f)?.unwrap_or(0.0);
        return Ok(u128::from(p > 0.0));
    }
    if let Some(&n) = memo.get(&(f, j)) {
        return Ok(n);
    }
    let mut n: u128 = 0;
    for k in kids(model, f, vars[j])? {
        n = n.saturating_add(count_positive(model, k, vars, j + 1, cap, memo)?);
        if n >= cap {
            break;
        }
    }
    let n = n.min(cap);
    memo.insert((f, j), n);
    Ok(n)
}

/// Every assignment of `vars` (level order) where `f` is positive, with `f`'s
/// value there.
fn enumerate(
    model: &Model,
    f: Add,
    vars: &[Var],
    path: &mut Vec<usize>,
    out: &mut Vec<(Vec<usize>, f64)>,
) -> Result<(), AddError> {
    let j = path.len();
    if j == vars.len() {
        let p = model.mgr.constant_value(f)?.unwrap_or(0.0);
        if p > 0.0 && p.is_finite() {
            out.push((path.clone(), p));
        }
        return Ok(());
    }
    for (x, k) in kids(model, f, vars[j])?.into_iter().enumerate() {
        if model.mgr.constant_value(k)? == Some(0.0) {
            continue;
        }
        path.push(x);
        enumerate(model, k, vars, path, out)?;
        path.pop();
    }
    Ok(())
}

/// One assignment of `vars` (level order) drawn with probability
/// proportional to `f`, one variable at a time (one `f64` per variable).
fn sample(model: &Model, f: Add, vars: &[Var], rng: &mut StdRng) -> Result<Vec<usize>, Stop> {
    let one = model.mgr.one();
    let mut g = f;
    let mut out = Vec::with_capacity(vars.len());
    for j in 0..vars.len() {
        let ks = kids(model, g, vars[j])?;
        let mut w = Vec::with_capacity(ks.len());
        for &k in &ks {
            let x = model.mgr.sum_of_products(k, &[one], &vars[j + 1..])?[0];
            w.push(if x > 0.0 && x.is_finite() { x } else { 0.0 });
        }
        let total: f64 = w.iter().sum();
        if total <= 0.0 || !total.is_finite() {
            return Err(Stop::Err(BeliefError::NotADistribution(total)));
        }
        let u = rng.gen::<f64>() * total;
        let mut acc = 0.0;
        let mut pick = w.iter().rposition(|&x| x > 0.0).unwrap_or(0);
        for (x, &p) in w.iter().enumerate() {
            if p > 0.0 {
                acc += p;
                if u < acc {
                    pick = x;
                    break;
                }
            }
        }
        out.push(pick);
        g = ks[pick];
    }
    Ok(out)
}
