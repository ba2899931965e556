//! The factored model: variables, per-action CPT, observation and reward ADDs, the
//! initial belief, discount, tolerance and horizon, all in one [`Manager`].
//!
//! Variable order in the manager: for each state variable in declaration order, its
//! current copy then its next-step (primed) copy; then the observation variables
//! (which only exist in their primed form).

mod build;
mod compile;
pub mod constraints;
pub mod export;
mod fingerprint;
pub mod flat;
pub mod pomdpx;
mod start;
pub use start::MAX_KNOWN_STARTS;

use std::path::Path;

use add::{Add, AddResult, GcStats, Manager, Roots, Var};
use serde::Serialize;

use crate::format::{self, Diagnostic};

pub use compile::compile;

/// A state variable and its two copies in the manager.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct StateVar {
    /// Name as declared.
    pub name: String,
    /// Value names.
    pub values: Vec<String>,
    /// The current-step variable.
    #[serde(skip)]
    pub var: Var,
    /// The next-step (primed) variable.
    #[serde(skip)]
    pub next: Var,
}

/// An observation variable (primed: observed after the transition).
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct ObsVar {
    /// Name as declared.
    pub name: String,
    /// Value names.
    pub values: Vec<String>,
    /// Its variable in the manager.
    #[serde(skip)]
    pub var: Var,
}

/// One action's functions.
#[derive(Clone, Debug, PartialEq)]
pub struct Action {
    /// Name as declared.
    pub name: String,
    /// `cpts[i] = P(s_i' | parents)`, one per state variable.
    pub cpts: Vec<Add>,
    /// `obs[j] = P(o_j' | s', s)`, one per observation variable.
    pub obs: Vec<Add>,
    /// Expected immediate reward `R_a(s)` over current state variables
    /// (`reward - cost`, with primed variables summed out under the CPTs).
    pub reward: Add,
}

/// A POMDP-IR information-action factor: chosen each step beside the domain action,
/// it changes only the reward.
#[derive(Clone, Debug, PartialEq)]
pub struct IrFactor {
    /// Name as declared.
    pub name: String,
    /// Value names.
    pub values: Vec<String>,
    /// `rewards[v] = -cost_v(s)`, one per value.
    pub rewards: Vec<Add>,
}

/// A compiled factored MDP or POMDP.
pub struct Model {
    /// The file it was read from.
    pub file: String,
    /// The manager that owns every diagram of the model.
    pub mgr: Manager,
    /// State variables in declaration order.
    pub state_vars: Vec<StateVar>,
    /// Observation variables in declaration order (empty for an MDP).
    pub obs_vars: Vec<ObsVar>,
    /// Actions in declaration order.
    pub actions: Vec<Action>,
    /// Information-reward factors (POMDP-IR).
    pub ir_factors: Vec<IrFactor>,
    /// The initial belief: a joint distribution over current state variables.
    pub init: Add,
    /// Extra initial beliefs given as `adjunct init...` (name, distribution).
    pub extra_inits: Vec<(String, Add)>,
    /// State variables (indices into `state_vars`) whose value the agent knows
    /// before its first decision, as SARSOP reads a POMDPX `fullyObs` variable
    /// that the initial belief leaves uncertain: the start is then `init` given
    /// their values, each episode's known to the agent, and a policy's value is
    /// the mean over them ([`Model::start_beliefs`]). Empty for other models.
    pub known_at_start: Vec<usize>,
    /// Other adjuncts (name, diagram).
    pub adjuncts: Vec<(String, Add)>,
    /// Discount factor in (0, 1].
    pub discount: f64,
    /// Convergence tolerance (the file's or the default of format.md).
    pub tolerance: f64,
    /// Whether the file gave the tolerance.
    pub tolerance_given: bool,
    /// Finite horizon, if the file gives one.
    pub horizon: Option<u32>,
    /// Non-fatal diagnostics of loading.
    pub warnings: Vec<Diagnostic>,
    /// A stable hash of the compiled model (names, discount, horizon, diagrams).
    pub fingerprint: String,
    /// Action constraints `C(a, o)` and unobservable observations (event-driven
    /// models), if the file has a `constraints` block.
    pub constraints: Option<constraints::Constraints>,
}

impl Model {
    /// Reads, parses and compiles a model file.
    pub fn load(path: &Path) -> Result<Model, Diagnostic> {
        let name = path.display().to_string();
        match std::fs::read(path) {
            Ok(bytes) => Self::from_bytes(&name, &bytes),
            Err(e) => Err(Diagnostic::new(
                format::Severity::Error,
                format::ErrorKind::Io,
                &name,
                b"",
                format::Span::default(),
                format!("cannot read file: {e}"),
                "expected a readable model file",
            )),
        }
    }

    /// Parses and compiles a model held in memory (`file` names it in diagnostics).
    /// Parsing and compilation run on a thread with a large stack, so deeply
    /// nested diagrams (up to the parser's depth limit) cannot overflow it.
    ///
    /// The format is [`format::Dialect::detect`]ed from the file name and the content: the SPUDD
    /// and Symbolic Perseus dialects, Cassandra's `.pomdp` ([`flat`]) or POMDPX.
    pub fn from_bytes(file: &str, text: &[u8]) -> Result<Model, Diagnostic> {
        match format::Dialect::detect(file, text) {
            format::Dialect::Spudd => {}
            format::Dialect::Pomdp => return flat::load(file, text),
            format::Dialect::Pomdpx => return pomdpx::load(file, text),
        }
        let run = || format::parse_here(file, text).and_then(|ast| compile(&ast));
        std::thread::scope(|s| {
            match std::thread::Builder::new()
                .stack_size(STACK_BYTES)
                .spawn_scoped(s, run)
            {
                Ok(h) => match h.join() {
                    Ok(r) => r,
                    Err(panic) => std::panic::resume_unwind(panic),
                },
                Err(_) => format::parse_here(file, text).and_then(|ast| compile(&ast)),
            }
        })
    }

    /// True when some action's CPT of a state variable mentions another
    /// variable's next-step value (a synchronic arc).
    pub fn has_synchronic_arcs(&mut self) -> AddResult<bool> {
        let next: Vec<usize> = self.state_vars.iter().map(|s| s.next.index()).collect();
        for a in 0..self.actions.len() {
            for i in 0..next.len() {
                let sup = self.mgr.support_mask(self.actions[a].cpts[i])?;
                if next.iter().enumerate().any(|(k, &x)| k != i && sup[x]) {
                    return Ok(true);
                }
            }
        }
        Ok(false)
    }

    /// True when the model has observation variables.
    pub fn is_pomdp(&self) -> bool {
        !self.obs_vars.is_empty()
    }

    /// Number of states (the product of the state domain sizes), saturating.
    pub fn state_count(&self) -> u128 {
        product(self.state_vars.iter().map(|v| v.values.len()))
    }

    /// Number of joint observations, saturating.
    pub fn joint_observation_count(&self) -> u128 {
        product(self.obs_vars.iter().map(|v| v.values.len()))
    }

    /// The current-step variables.
    pub fn current_vars(&self) -> Vec<Var> {
        self.state_vars.iter().map(|v| v.var).collect()
    }

    /// The next-step variables.
    pub fn next_vars(&self) -> Vec<Var> {
        self.state_vars.iter().map(|v| v.next).collect()
    }

    /// The observation variables.
    pub fn observation_vars(&self) -> Vec<Var> {
        self.obs_vars.iter().map(|v| v.var).collect()
    }

    /// Pairs (current, next) for priming a diagram.
    pub fn prime_map(&self) -> Vec<(Var, Var)> {
        self.state_vars.iter().map(|v| (v.var, v.next)).collect()
    }

    /// Pairs (next, current) for unpriming a diagram.
    pub fn unprime_map(&self) -> Vec<(Var, Var)> {
        self.state_vars.iter().map(|v| (v.next, v.var)).collect()
    }

    /// The action constraints as statements of a `constraints` block (empty
    /// without constraints).
    pub fn constraint_statements(&self) -> Vec<String> {
        let Some(c) = &self.constraints else {
            return Vec::new();
        };
        let obs: Vec<(&str, &[String])> = self
            .obs_vars
            .iter()
            .map(|v| (v.name.as_str(), v.values.as_slice()))
            .collect();
        let actions: Vec<&str> = self.actions.iter().map(|a| a.name.as_str()).collect();
        c.statements(&obs, &actions)
    }

    /// Index of the action called `name`.
    pub fn action_index(&self, name: &str) -> Option<usize> {
        self.actions.iter().position(|a| a.name == name)
    }

    /// Collects garbage in the model's manager, keeping the model's diagrams and
    /// the caller's `extra` roots (which are renumbered in place).
    pub fn gc(&mut self, extra: &mut dyn Roots) -> AddResult<GcStats> {
        let (mgr, mut own) = self.split_roots();
        mgr.gc(&mut (&mut own, extra))
    }

    /// The manager, and the model's own diagrams as roots.
    fn split_roots(&mut self) -> (&mut Manager, ModelRoots<'_>) {
        let Model {
            mgr,
            actions,
            ir_factors,
            init,
            extra_inits,
            adjuncts,
            constraints,
            ..
        } = self;
        (
            mgr,
            ModelRoots {
                actions,
                ir_factors,
                init,
                extra_inits,
                adjuncts,
                constraints,
            },
        )
    }

    /// A copy of the model in a manager of its own (the same variables in the
    /// same order, so `Var`s carry over; diagrams are copied through an
    /// [`add::AddTable`]), for a worker thread. The node limit is copied too.
    pub fn replica(&mut self) -> AddResult<Model> {
        let mut handles = Vec::new();
        let (mgr, mut own) = self.split_roots();
        own.for_each_root(&mut |f| handles.push(*f));
        let table = mgr.export(&handles)?;
        let mut copy_mgr = Manager::new();
        for i in 0..mgr.var_count() {
            let v = Var(i as u32);
            let values: Vec<&str> = mgr.var_values(v).iter().map(String::as_str).collect();
            copy_mgr.new_var_with_values(mgr.var_name(v), &values)?;
        }
        copy_mgr.set_node_limit(mgr.node_limit());
        let copied = copy_mgr.import(&table)?;
        let mut copy = Model {
            file: self.file.clone(),
            mgr: copy_mgr,
            state_vars: self.state_vars.clone(),
            obs_vars: self.obs_vars.clone(),
            actions: self.actions.clone(),
            ir_factors: self.ir_factors.clone(),
            init: self.init,
            extra_inits: self.extra_inits.clone(),
            known_at_start: self.known_at_start.clone(),
            adjuncts: self.adjuncts.clone(),
            discount: self.discount,
            tolerance: self.tolerance,
            tolerance_given: self.tolerance_given,
            horizon: self.horizon,
            warnings: self.warnings.clone(),
            fingerprint: self.fingerprint.clone(),
            constraints: self.constraints.clone(),
        };
        let mut it = copied.into_iter();
        let (_, mut own) = copy.split_roots();
        own.for_each_root(&mut |f| *f = it.next().expect("one handle per root"));
        Ok(copy)
    }
}

struct ModelRoots<'a> {
    actions: &'a mut Vec<Action>,
    ir_factors: &'a mut Vec<IrFactor>,
    init: &'a mut Add,
    extra_inits: &'a mut Vec<(String, Add)>,
    adjuncts: &'a mut Vec<(String, Add)>,
    constraints: &'a mut Option<constraints::Constraints>,
}

impl Roots for ModelRoots<'_> {
    fn for_each_root(&mut self, f: &mut dyn FnMut(&mut Add)) {
        for a in self.actions.iter_mut() {
            a.cpts.for_each_root(f);
            a.obs.for_each_root(f);
            f(&mut a.reward);
        }
        for ir in self.ir_factors.iter_mut() {
            ir.rewards.for_each_root(f);
        }
        f(self.init);
        for (_, x) in self.extra_inits.iter_mut() {
            f(x);
        }
        for (_, x) in self.adjuncts.iter_mut() {
            f(x);
        }
        self.constraints.for_each_root(f);
    }
}

/// Stack of the loading thread.
const STACK_BYTES: usize = 256 << 20;

/// `sum_{x'} prod factors * prod_i P(x_i' | ...)` over the next-step variables:
/// only the CPTs of next-step variables that `factors` mention, and transitively
/// their synchronic parents, take part (the others sum to 1), eliminated by the
/// fused multiply-and-sum-out in a greedy order (`greedy_order`: smallest
/// bucket first, ties to the highest variable in the diagram order). Returns the
/// product of `factors` unchanged when they mention no next-step variable.
pub fn sum_over_next(
    mgr: &mut add::Manager,
    factors: &[Add],
    cpts: &[Add],
    next: &[Var],
) -> AddResult<Add> {
    Ok(sum_over_next_merging(mgr, factors, cpts, next, 0.0, None)?.0)
}

/// [`sum_over_next`] that merges the leaves of intermediate results derived from
/// `factors[0]` within `eps` ([`add::Manager::multiply_sum_out_merging`]), with
/// the sum of the largest changes made: the result's error when the CPTs have
/// no synchronic arcs and `factors` is one function. With a `care` set over
/// current-state variables, intermediate results are simplified on it
/// ([`add::Manager::multiply_sum_out_on`]): the result is exact there only.
pub fn sum_over_next_merging(
    mgr: &mut add::Manager,
    factors: &[Add],
    cpts: &[Add],
    next: &[Var],
    eps: f64,
    care: Option<Add>,
) -> AddResult<(Add, f64)> {
    let mut sups = Vec::with_capacity(factors.len());
    for &f in factors {
        sups.push(mgr.support_mask(f)?);
    }
    let Some((needed, order)) = next_elimination(mgr, sups, cpts, next)? else {
        return Ok((factors[0], 0.0));
    };
    let mut all = factors.to_vec();
    all.extend(needed.iter().map(|&i| cpts[i]));
    mgr.multiply_sum_out_on(&all, &order, eps, care)
}

/// For `sum_{next} prod factors * prod_i cpts[i]` with factors of the given
/// supports: the CPTs that matter (those of the next-state variables the factors
/// mention, and of those the chosen CPTs mention, transitively; the others sum
/// to one) and the elimination order (`greedy_order`). `None` when there is
/// one factor and it mentions no next-state variable (the sum is the factor).
pub fn next_elimination(
    mgr: &mut add::Manager,
    supports: Vec<Vec<bool>>,
    cpts: &[Add],
    next: &[Var],
) -> AddResult<Option<(Vec<usize>, Vec<Var>)>> {
    let n = next.len();
    let mut needed = vec![false; n];
    let mut work = Vec::new();
    for sup in &supports {
        work.extend((0..n).filter(|&i| sup[next[i].index()]));
    }
    if work.is_empty() && supports.len() == 1 {
        return Ok(None);
    }
    while let Some(i) = work.pop() {
        if needed[i] {
            continue;
        }
        needed[i] = true;
        let sup = mgr.support_mask(cpts[i])?;
        work.extend((0..n).filter(|&k| !needed[k] && sup[next[k].index()]));
    }
    let mut pool = supports;
    let mut chosen = Vec::new();
    let mut order = Vec::new();
    for i in (0..n).rev().filter(|&i| needed[i]) {
        pool.push(mgr.support_mask(cpts[i])?);
        chosen.push(i);
        order.push(next[i]);
    }
    Ok(Some((chosen, greedy_order(pool, &order))))
}

/// An elimination order for `vars` over the product of factors with supports
/// `pool`: greedily the
/// variable whose bucket (the union of the supports of the factors that mention
/// it) is smallest, ties to the highest in the diagram order (measured against
/// the lowest: better on game_of_life, skill_teaching_3, sysadmin_2 and
/// elevators_1; worse on sysadmin_1 and navigation_3).
fn greedy_order(mut pool: Vec<Vec<bool>>, vars: &[Var]) -> Vec<Var> {
    let mut left: Vec<Var> = vars.to_vec();
    let mut out = Vec::with_capacity(vars.len());
    while !left.is_empty() {
        let sizes: Vec<usize> = left
            .iter()
            .map(|v| {
                let mut union = vec![false; pool.first().map_or(0, Vec::len)];
                for sup in pool.iter().filter(|s| s[v.index()]) {
                    for (u, &b) in union.iter_mut().zip(sup) {
                        *u |= b;
                    }
                }
                union.iter().filter(|&&b| b).count()
            })
            .collect();
        let min = *sizes.iter().min().expect("non-empty");
        let p = (0..left.len())
            .filter(|&p| sizes[p] == min)
            .min_by_key(|&p| left[p].index())
            .expect("non-empty");
        let v = left.remove(p);
        let mut union = vec![false; pool.first().map_or(0, Vec::len)];
        pool.retain(|sup| {
            if sup[v.index()] {
                for (u, &b) in union.iter_mut().zip(sup) {
                    *u |= b;
                }
                false
            } else {
                true
            }
        });
        if !union.is_empty() {
            union[v.index()] = false;
            pool.push(union);
        }
        out.push(v);
    }
    out
}

/// A topological order of items whose `deps[i]` must come before `i`, or, when
/// the dependencies form a cycle, an item on one with a dependency it waits for.
pub fn dependency_order(deps: &[Vec<usize>]) -> Result<Vec<usize>, (usize, usize)> {
    let n = deps.len();
    let mut order = Vec::with_capacity(n);
    let mut done = vec![false; n];
    while order.len() < n {
        let before = order.len();
        for i in 0..n {
            if !done[i] && deps[i].iter().all(|&k| done[k]) {
                done[i] = true;
                order.push(i);
            }
        }
        if order.len() == before {
            let j = (0..n).find(|&j| !done[j]).expect("an unfinished item");
            let k = deps[j].iter().copied().find(|&k| !done[k]).unwrap_or(j);
            return Err((j, k));
        }
    }
    Ok(order)
}

fn product(sizes: impl Iterator<Item = usize>) -> u128 {
    sizes.fold(1u128, |acc, n| acc.saturating_mul(n as u128))
}
