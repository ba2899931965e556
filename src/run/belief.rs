//! Exact belief tracking for policy execution.
//!
//! A [`Belief`] is the exact joint distribution over the current state variables,
//! held as one ADD in the model's manager (not a product of marginals: the solver
//! uses factored beliefs at its sample points, execution does not approximate).
//!
//! The update after doing action `a` and observing `o` is
//!
//! ```text
//! b'(s') ∝ sum_s b(s) * prod_i T_i(s_i' | s, s') * prod_j O_j(o_j | s', s)
//! ```
//!
//! computed by [`add::Manager::multiply_sum_out`] over the belief, the action's
//! CPTs and its observation functions restricted to the observed values
//! ([`add::Manager::restrict`]), eliminating the current variables; the result is
//! renamed from next to current variables ([`Model::unprime_map`]) and normalised.
//! Variables whose CPT is the identity are not eliminated, observation functions
//! are multiplied into a CPT that covers them, and constant ones are left out
//! (see [`UpdatePlan`], which a controller makes once per model). An observation
//! of probability zero is [`BeliefError::ImpossibleObservation`], never a silent
//! reset.
//!
//! Expectations under a belief (values of alpha vectors, marginals) are numbers
//! computed without building diagrams ([`add::Manager::sum_of_products`], one
//! call for all the diagrams of a set).
//!
//! ```no_run
//! use sperseus::{run::belief, Model};
//! let mut model = Model::load("spudd_models/tiger.sp".as_ref()).unwrap();
//! let b = belief::Belief::initial(&model);
//! let listen = model.action_index("listen").unwrap();
//! let b = belief::update(&mut model, &b, listen, &[0]).unwrap(); // hearLeft
//! let p = belief::marginal(&mut model, &b, 0).unwrap();
//! assert!((p[0] - 0.85).abs() < 1e-12);
//! ```

use add::{Add, AddError, Manager, Roots, Var};

use crate::model::Model;

/// An exact belief: a joint distribution over the model's current state
/// variables, as one diagram of the model's manager.
///
/// The handle belongs to the model's manager; pass the belief as a root to
/// [`Model::gc`] to keep it across garbage collections ([`Belief`] implements
/// [`Roots`]).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Belief {
    /// The distribution `b(s)` over current state variables (sums to 1).
    pub dd: Add,
}

impl Roots for Belief {
    fn for_each_root(&mut self, f: &mut dyn FnMut(&mut Add)) {
        f(&mut self.dd)
    }
}

/// Errors of belief operations.
#[derive(Debug, thiserror::Error)]
pub enum BeliefError {
    /// The observation has probability zero under the belief and the action.
    #[error("impossible observation {observation} after action `{action}`: it has probability zero under the current belief")]
    ImpossibleObservation {
        /// The action's name.
        action: String,
        /// The observation, as `var=value` pairs.
        observation: String,
    },
    /// An action index out of range.
    #[error("no action with index {0}")]
    BadAction(usize),
    /// An observation (or state) vector of the wrong length or with a value out
    /// of range.
    #[error("bad observation: {0}")]
    BadObservation(String),
    /// A state variable index out of range.
    #[error("no state variable with index {0}")]
    BadVariable(usize),
    /// The belief does not sum to a positive finite number.
    #[error("the belief is not a distribution (total mass {0})")]
    NotADistribution(f64),
    /// A diagram operation failed.
    #[error("decision diagram: {0}")]
    Add(#[from] AddError),
}

impl Belief {
    /// The model's initial belief.
    pub fn initial(model: &Model) -> Belief {
        Belief { dd: model.init }
    }

    /// Wraps a diagram over current state variables, normalising it to sum to 1.
    pub fn from_add(model: &mut Model, f: Add) -> Result<Belief, BeliefError> {
        let cur = model.current_vars();
        let dd = normalise(model, f, &cur)?;
        Ok(Belief { dd })
    }

    /// The point mass at a state (`state[i]` is the value index of state
    /// variable `i`).
    pub fn point(model: &mut Model, state: &[usize]) -> Result<Belief, BeliefError> {
        check_state(model, state)?;
        let mut dd = model.mgr.one();
        for (i, sv) in model.state_vars.iter().enumerate().rev() {
            let ind = model.mgr.indicator(sv.var, state[i])?;
            dd = model.mgr.times(ind, dd)?;
        }
        Ok(Belief { dd })
    }

    /// `b(s)` at a full state.
    pub fn probability(&self, model: &Model, state: &[usize]) -> Result<f64, BeliefError> {
        check_state(model, state)?;
        let mut assign = vec![0usize; model.mgr.var_count()];
        for (sv, &x) in model.state_vars.iter().zip(state) {
            assign[sv.var.index()] = x;
        }
        Ok(model.mgr.eval(self.dd, &assign)?)
    }

    /// The state if the belief is a point mass.
    pub fn as_point(&self, model: &mut Model) -> Result<Option<Vec<usize>>, BeliefError> {
        let mut state = Vec::with_capacity(model.state_vars.len());
        for i in 0..model.state_vars.len() {
            let m = marginal(model, self, i)?;
            match m.iter().position(|&p| p == 1.0) {
                Some(j) => state.push(j),
                None => return Ok(None),
            }
        }
        Ok(Some(state))
    }
}

fn check_state(model: &Model, state: &[usize]) -> Result<(), BeliefError> {
    if state.len() != model.state_vars.len() {
        return Err(BeliefError::BadObservation(format!(
            "{} state values given, the model has {} state variables",
            state.len(),
            model.state_vars.len()
        )));
    }
    for (sv, &x) in model.state_vars.iter().zip(state) {
        if x >= sv.values.len() {
            return Err(BeliefError::BadObservation(format!(
                "value {x} out of range for `{}` ({} values)",
                sv.name,
                sv.values.len()
            )));
        }
    }
    Ok(())
}

/// `f / sum_vars f`; a zero or non-finite total is an error carrying the total.
fn normalise(model: &mut Model, f: Add, vars: &[Var]) -> Result<Add, BeliefError> {
    let one = model.mgr.one();
    let z = sum_product(&model.mgr, f, one, vars)?;
    if !(z.is_finite() && z > 0.0) {
        return Err(BeliefError::NotADistribution(z));
    }
    if z == 1.0 {
        return Ok(f);
    }
    Ok(model.mgr.scale(f, 1.0 / z)?)
}

fn describe_observation(model: &Model, values: &[usize]) -> String {
    model
        .obs_vars
        .iter()
        .zip(values)
        .map(|(v, &x)| format!("{}={}", v.name, v.values[x]))
        .collect::<Vec<_>>()
        .join(" ")
}

/// Whether `f` is the identity CPT `P(x' | x) = [x' = x]` of a state variable
/// (`cur` its current and `next` its next copy): a node of `cur` whose child
/// `j` is the indicator of `next = j`. Diagrams are canonical, so this
/// structural test recognises exactly that function.
fn is_identity(mgr: &Manager, f: Add, cur: Var, next: Var) -> Result<bool, BeliefError> {
    if mgr.top_var(f)? != Some(cur) {
        return Ok(false);
    }
    for (j, k) in mgr.children(f)?.into_iter().enumerate() {
        if mgr.top_var(k)? != Some(next) {
            return Ok(false);
        }
        for (x, l) in mgr.children(k)?.into_iter().enumerate() {
            let want = if x == j { 1.0 } else { 0.0 };
            if mgr.constant_value(l)? != Some(want) {
                return Ok(false);
            }
        }
    }
    Ok(true)
}

/// How the update after one action is computed (see [`UpdatePlan`]).
#[derive(Clone, Debug)]
struct ActionPlan {
    /// `persist[i]`: the CPT of state variable `i` is the identity, and no other
    /// factor mentions both copies of `i`.
    persist: Vec<bool>,
    /// `(next, current)` of every persistent variable: how `s_i'` is written
    /// in the other factors.
    map: Vec<(Var, Var)>,
    /// The CPTs that are factors (those of the other variables), with whether
    /// each mentions the next copy of a persistent variable (it is renamed).
    cpts: Vec<(usize, bool)>,
    /// Per observation function: whether it mentions the next copy of a
    /// persistent variable, and the position in `cpts` of the first CPT that
    /// mentions all its state variables (it is multiplied into that CPT).
    obs: Vec<(bool, Option<usize>)>,
}

impl ActionPlan {
    fn new(model: &mut Model, action: usize) -> Result<ActionPlan, BeliefError> {
        let act = model
            .actions
            .get(action)
            .ok_or(BeliefError::BadAction(action))?;
        let (cpts, obs) = (act.cpts.clone(), act.obs.clone());
        let mut persist = Vec::with_capacity(cpts.len());
        for (sv, &c) in model.state_vars.iter().zip(&cpts) {
            persist.push(is_identity(&model.mgr, c, sv.var, sv.next)?);
        }
        let mut cpt_masks = Vec::with_capacity(cpts.len());
        for &c in &cpts {
            cpt_masks.push(model.mgr.support_mask(c)?);
        }
        let mut obs_masks = Vec::with_capacity(obs.len());
        for &o in &obs {
            let mut m = model.mgr.support_mask(o)?;
            for ov in &model.obs_vars {
                m[ov.var.index()] = false;
            }
            obs_masks.push(m);
        }
        // A variable whose two copies occur together in another factor is
        // eliminated in general (its CPT is a factor); revoking one variable
        // adds a factor that mentions only that variable.
        for (i, sv) in model.state_vars.iter().enumerate() {
            let both = |m: &Vec<bool>| m[sv.var.index()] && m[sv.next.index()];
            let others = cpt_masks
                .iter()
                .enumerate()
                .filter(|&(k, _)| k != i && !persist[k])
                .map(|(_, m)| m)
                .chain(&obs_masks);
            if persist[i] && others.clone().any(both) {
                persist[i] = false;
            }
        }
        let map: Vec<(Var, Var)> = model
            .state_vars
            .iter()
            .zip(&persist)
            .filter(|(_, &p)| p)
            .map(|(sv, _)| (sv.next, sv.var))
            .collect();
        // Supports after writing `s_i'` as `s_i`.
        let renamed = |m: &Vec<bool>| -> (bool, Vec<bool>) {
            let mut m = m.clone();
            let mut any = false;
            for &(x, y) in &map {
                if m[x.index()] {
                    any = true;
                    m[x.index()] = false;
                    m[y.index()] = true;
                }
            }
            (any, m)
        };
        let mut factor_cpts = Vec::new();
        let mut factor_masks = Vec::new();
        for (i, m) in cpt_masks.iter().enumerate() {
            if !persist[i] {
                let (any, m) = renamed(m);
                factor_cpts.push((i, any));
                factor_masks.push(m);
            }
        }
        let mut obs_plan = Vec::with_capacity(obs.len());
        for m in &obs_masks {
            let (any, m) = renamed(m);
            let covers = |c: &Vec<bool>| m.iter().zip(c).all(|(&x, &y)| !x || y);
            obs_plan.push((any, factor_masks.iter().position(covers)));
        }
        Ok(ActionPlan {
            persist,
            map,
            cpts: factor_cpts,
            obs: obs_plan,
        })
    }
}

/// What the belief update of each action of a model can skip or combine,
/// worked out once from the model's structure (it holds no diagram handles, so
/// it survives garbage collections; it is valid for the diagrams the model had
/// when it was made). [`update`] makes the plan of its action on every call;
/// a controller makes this once and calls [`UpdatePlan::update`].
///
/// - A state variable whose CPT is the identity (`s_i' = s_i`, a `SAME` CPT) is
///   not summed out against its CPT: the sum over `s_i` of `[s_i' = s_i] g(s_i)`
///   is `g(s_i')`, so its CPT is dropped, `s_i` is not eliminated, and `s_i'` is
///   written `s_i` in the other factors (renaming those small factors instead
///   of the belief). A variable whose two copies occur together in another
///   factor is eliminated in general.
/// - An observation function is multiplied, once restricted to the observed
///   values, into the first CPT that mentions all its state variables (both are
///   small), so the belief-sized product is formed in that CPT's elimination
///   step and not by one more pass over the result; one that is constant once
///   restricted only scales the joint and is left out of the diagrams.
///
/// The identity factors contribute exact ones and zeros, so the result equals
/// the full elimination up to the association of products.
#[derive(Clone, Debug)]
pub struct UpdatePlan {
    actions: Vec<ActionPlan>,
}

impl UpdatePlan {
    /// The plan of every action of `model`.
    pub fn new(model: &mut Model) -> Result<UpdatePlan, BeliefError> {
        let actions = (0..model.actions.len())
            .map(|a| ActionPlan::new(model, a))
            .collect::<Result<_, _>>()?;
        Ok(UpdatePlan { actions })
    }

    /// [`update`] by this plan (which must be the plan of `model`).
    pub fn update(
        &self,
        model: &mut Model,
        belief: &Belief,
        action: usize,
        observation: &[usize],
    ) -> Result<Belief, BeliefError> {
        let plan = self
            .actions
            .get(action)
            .ok_or(BeliefError::BadAction(action))?;
        update_by(model, plan, belief, action, observation)
    }
}

/// The unnormalised next belief of an update, over a mix of current and next
/// variables (see [`joint`]).
struct Joint {
    /// `sum_s b(s) prod_i T_i prod_j O_j(o_j)`, with `s_i'` written `s_i` for
    /// every persistent state variable `i`, and without `weight`.
    dd: Add,
    /// `persist[i]`: state variable `i` keeps its value under the action (its
    /// CPT is the identity), and `dd` has its current variable for it.
    persist: Vec<bool>,
    /// A constant factor left out of `dd` (the product of the observation
    /// functions that are constant once restricted): the joint is `weight * dd`.
    weight: f64,
}

impl Joint {
    /// The variables of `dd`'s domain, in level order: the current variable of
    /// each persistent state variable, the next variable of the others.
    fn vars(&self, model: &Model) -> Vec<Var> {
        model
            .state_vars
            .iter()
            .zip(&self.persist)
            .map(|(sv, &p)| if p { sv.var } else { sv.next })
            .collect()
    }

    /// The renaming that takes `dd` to current variables.
    fn to_current(&self, model: &Model) -> Vec<(Var, Var)> {
        model
            .state_vars
            .iter()
            .zip(&self.persist)
            .filter(|(_, &p)| !p)
            .map(|(sv, _)| (sv.next, sv.var))
            .collect()
    }
}

/// The update's joint `sum_s b(s) prod_i T_i(s_i' | s, s') prod_j O_j(o_j | s', s)`,
/// computed as `plan` says (see [`UpdatePlan`]).
fn joint(
    model: &mut Model,
    plan: &ActionPlan,
    belief: &Belief,
    action: usize,
    observation: &[usize],
) -> Result<Joint, BeliefError> {
    let act = model
        .actions
        .get(action)
        .ok_or(BeliefError::BadAction(action))?;
    let fixed = observed_values(model, observation)?;
    let (cpts, obs) = (act.cpts.clone(), act.obs.clone());
    let mut factors = Vec::with_capacity(1 + plan.cpts.len() + obs.len());
    factors.push(belief.dd);
    for &(i, rename) in &plan.cpts {
        factors.push(if rename {
            model.mgr.rename(cpts[i], &plan.map)?
        } else {
            cpts[i]
        });
    }
    let mut weight = 1.0;
    for (&o, &(rename, into)) in obs.iter().zip(&plan.obs) {
        let mut r = model.mgr.restrict(o, &fixed)?;
        if let Some(c) = model.mgr.constant_value(r)? {
            weight *= c;
            continue;
        }
        if rename {
            r = model.mgr.rename(r, &plan.map)?;
        }
        match into {
            Some(k) => factors[1 + k] = model.mgr.times(factors[1 + k], r)?,
            None => factors.push(r),
        }
    }
    if weight == 0.0 {
        return Ok(Joint {
            dd: model.mgr.zero(),
            persist: plan.persist.clone(),
            weight: 1.0,
        });
    }
    let order: Vec<Var> = model
        .state_vars
        .iter()
        .zip(&plan.persist)
        .filter(|(_, &p)| !p)
        .map(|(sv, _)| sv.var)
        .collect();
    let dd = model.mgr.multiply_sum_out(&factors, &order)?;
    Ok(Joint {
        dd,
        persist: plan.persist.clone(),
        weight,
    })
}

/// The unnormalised next belief over **next** state variables:
/// `sum_s b(s) prod_i T_i prod_j O_j(o_j)`.
pub fn joint_next(
    model: &mut Model,
    belief: &Belief,
    action: usize,
    observation: &[usize],
) -> Result<Add, BeliefError> {
    let plan = ActionPlan::new(model, action)?;
    let j = joint(model, &plan, belief, action, observation)?;
    let map: Vec<(Var, Var)> = model
        .state_vars
        .iter()
        .zip(&j.persist)
        .filter(|(_, &p)| p)
        .map(|(sv, _)| (sv.var, sv.next))
        .collect();
    let dd = if map.is_empty() {
        j.dd
    } else {
        model.mgr.rename(j.dd, &map)?
    };
    if j.weight == 1.0 {
        return Ok(dd);
    }
    Ok(model.mgr.scale(dd, j.weight)?)
}

/// The probability of `observation` after doing `action` in `belief`:
/// `P(o | b, a) = sum_{s,s'} b(s) T(s'|s) O(o|s',s)`.
pub fn observation_probability(
    model: &mut Model,
    belief: &Belief,
    action: usize,
    observation: &[usize],
) -> Result<f64, BeliefError> {
    let plan = ActionPlan::new(model, action)?;
    let j = joint(model, &plan, belief, action, observation)?;
    let vars = j.vars(model);
    let one = model.mgr.one();
    Ok(j.weight * sum_product(&model.mgr, j.dd, one, &vars)?)
}

/// The exact belief after doing `action` in `belief` and observing
/// `observation` (`observation[j]` is the value index of observation variable
/// `j`; empty for an MDP, which gives the prediction step alone).
///
/// Errors: [`BeliefError::ImpossibleObservation`] when the observation has
/// probability zero; [`BeliefError::BadAction`] / [`BeliefError::BadObservation`]
/// for indices out of range.
pub fn update(
    model: &mut Model,
    belief: &Belief,
    action: usize,
    observation: &[usize],
) -> Result<Belief, BeliefError> {
    let plan = ActionPlan::new(model, action)?;
    update_by(model, &plan, belief, action, observation)
}

/// The probability of `observation` after doing `action` in `belief` (as
/// [`observation_probability`]) with the belief it leads to (as [`update`]),
/// from one joint computation; `None` when the observation is impossible.
pub fn observe(
    model: &mut Model,
    belief: &Belief,
    action: usize,
    observation: &[usize],
) -> Result<Option<(f64, Belief)>, BeliefError> {
    let plan = ActionPlan::new(model, action)?;
    match update_weighed(model, &plan, belief, action, observation) {
        Ok((next, p)) => Ok(Some((p, next))),
        Err(BeliefError::ImpossibleObservation { .. }) => Ok(None),
        Err(e) => Err(e),
    }
}

fn update_by(
    model: &mut Model,
    plan: &ActionPlan,
    belief: &Belief,
    action: usize,
    observation: &[usize],
) -> Result<Belief, BeliefError> {
    Ok(update_weighed(model, plan, belief, action, observation)?.0)
}

/// [`update_by`] with the observation's probability.
fn update_weighed(
    model: &mut Model,
    plan: &ActionPlan,
    belief: &Belief,
    action: usize,
    observation: &[usize],
) -> Result<(Belief, f64), BeliefError> {
    let j = joint(model, plan, belief, action, observation)?;
    let vars = j.vars(model);
    let one = model.mgr.one();
    let z = sum_product(&model.mgr, j.dd, one, &vars)?;
    let p = j.weight * z;
    if p.is_nan() || p <= 0.0 {
        return Err(BeliefError::ImpossibleObservation {
            action: model.actions[action].name.clone(),
            observation: describe_observation(model, observation),
        });
    }
    if !p.is_finite() {
        return Err(BeliefError::NotADistribution(p));
    }
    let scaled = if z == 1.0 {
        j.dd
    } else {
        model.mgr.scale(j.dd, 1.0 / z)?
    };
    let map = j.to_current(model);
    let dd = if map.is_empty() {
        scaled
    } else {
        model.mgr.rename(scaled, &map)?
    };
    Ok((Belief { dd }, p))
}

/// Most unperceived events [`unperceived_mixture`] follows before it stops.
pub const MAX_UNPERCEIVED_EVENTS: usize = 10_000;

/// The belief at the next *perceived* event of an event-driven model, before its
/// observation: after `action` in `belief`, any number `k >= 0` of events whose
/// observation is unobservable online ([`crate::model::constraints`]) may pass
/// unseen, the action held. With `M_f(s'|s) = T_a(s'|s) sum_{o unobservable}
/// O_a(o|s,s')`, the result is `sum_k M_f^k b`, normalised: the exact posterior
/// over where the state is when the next event comes, given that the events in
/// between were not perceived. The sum stops when a term's mass falls below
/// `1e-12` of the total (or after [`MAX_UNPERCEIVED_EVENTS`] terms). Without
/// unobservable observations it is `belief` itself.
pub fn unperceived_mixture(
    model: &mut Model,
    belief: &Belief,
    action: usize,
) -> Result<Belief, BeliefError> {
    let Some(un) = model
        .constraints
        .as_ref()
        .filter(|c| c.has_unobservable())
        .map(|c| c.unobservable_dd)
    else {
        return Ok(*belief);
    };
    let act = model
        .actions
        .get(action)
        .ok_or(BeliefError::BadAction(action))?;
    let mut base = act.cpts.clone();
    base.extend_from_slice(&act.obs);
    base.push(un);
    // M_f(s, s') once (a function of the state and its next copy), then one
    // small product per term.
    let obs = model.observation_vars();
    let mf = model.mgr.multiply_sum_out(&base, &obs)?;
    let unprime = model.unprime_map();
    let cur = model.current_vars();
    let one = model.mgr.one();
    let mut acc = belief.dd;
    let mut term = belief.dd;
    let mut total = sum_product(&model.mgr, acc, one, &cur)?;
    for _ in 0..MAX_UNPERCEIVED_EVENTS {
        let next = model.mgr.multiply_sum_out(&[term, mf], &cur)?;
        term = model.mgr.rename(next, &unprime)?;
        let m = sum_product(&model.mgr, term, one, &cur)?;
        if m.is_nan() || m <= 1e-12 * total {
            break;
        }
        acc = model.mgr.plus(acc, term)?;
        total += m;
    }
    Belief::from_add(model, acc)
}

/// The probability `P(s' | b, a)` of a next state (`next[i]` is the value index
/// of state variable `i`): the MDP analogue of [`observation_probability`].
pub fn transition_probability(
    model: &mut Model,
    belief: &Belief,
    action: usize,
    next: &[usize],
) -> Result<f64, BeliefError> {
    check_state(model, next)?;
    let act = model
        .actions
        .get(action)
        .ok_or(BeliefError::BadAction(action))?;
    let fixed: Vec<(Var, usize)> = model
        .state_vars
        .iter()
        .zip(next)
        .map(|(sv, &x)| (sv.next, x))
        .collect();
    let cpts = act.cpts.clone();
    let mut factors = Vec::with_capacity(1 + cpts.len());
    factors.push(belief.dd);
    for c in cpts {
        factors.push(model.mgr.restrict(c, &fixed)?);
    }
    let cur = model.current_vars();
    let p = model.mgr.multiply_sum_out(&factors, &cur)?;
    Ok(model.mgr.constant_value(p)?.unwrap_or(f64::NAN))
}

/// The marginal distribution of state variable `state_var` (index into
/// `model.state_vars`) under `belief`: one probability per value.
pub fn marginal(
    model: &mut Model,
    belief: &Belief,
    state_var: usize,
) -> Result<Vec<f64>, BeliefError> {
    let sv = model
        .state_vars
        .get(state_var)
        .ok_or(BeliefError::BadVariable(state_var))?;
    let (v, arity) = (sv.var, sv.values.len());
    let mut inds = Vec::with_capacity(arity);
    for j in 0..arity {
        inds.push(model.mgr.indicator(v, j)?);
    }
    values_of(model, belief, &inds)
}

/// Every state variable's marginal, in declaration order (one call of
/// [`add::Manager::sum_of_products`] for all of them).
pub fn marginals(model: &mut Model, belief: &Belief) -> Result<Vec<Vec<f64>>, BeliefError> {
    let mut inds = Vec::new();
    for i in 0..model.state_vars.len() {
        let v = model.state_vars[i].var;
        for j in 0..model.state_vars[i].values.len() {
            inds.push(model.mgr.indicator(v, j)?);
        }
    }
    let all = values_of(model, belief, &inds)?;
    let mut rest = &all[..];
    let mut out = Vec::with_capacity(model.state_vars.len());
    for sv in &model.state_vars {
        let (m, r) = rest.split_at(sv.values.len());
        out.push(m.to_vec());
        rest = r;
    }
    Ok(out)
}

/// `E_b[alpha] = sum_s b(s) alpha(s)` for a diagram `alpha` over current state
/// variables (an alpha vector, a value function, a reward). Equal to
/// `mul_sum_out(b, alpha, current vars)`, but computed as a number by one
/// memoised traversal of the two diagrams, which creates no diagram nodes or
/// leaves (the fused operation would intern every partial sum as a leaf).
pub fn value_of(model: &mut Model, belief: &Belief, alpha: Add) -> Result<f64, BeliefError> {
    let cur = model.current_vars();
    sum_product(&model.mgr, belief.dd, alpha, &cur)
}

/// `E_b[alpha_k]` for every diagram of `alphas` (over current state variables):
/// the values of [`value_of`] for each, computed in one call
/// ([`add::Manager::sum_of_products`]) whose traversals share their memo, so the
/// work on the belief alone is done once for all of them.
pub fn values_of(model: &Model, belief: &Belief, alphas: &[Add]) -> Result<Vec<f64>, BeliefError> {
    let cur = model.current_vars();
    Ok(model.mgr.sum_of_products(belief.dd, alphas, &cur)?)
}

/// `sum_{vars} f * g` as a number, by one memoised traversal of the pair of
/// diagrams that creates no nodes or leaves (the fused `mul_sum_out` would
/// intern every partial sum as a leaf). `vars` must be in level order and cover
/// the support of `f` and `g`; a variable that neither tests on a path counts
/// its number of values.
fn sum_product(mgr: &Manager, f: Add, g: Add, vars: &[Var]) -> Result<f64, BeliefError> {
    Ok(mgr.sum_of_products(f, &[g], vars)?[0])
}

/// The observation variables fixed to `observation`'s values (one per
/// observation variable, each in range).
pub(crate) fn observed_values(
    model: &Model,
    observation: &[usize],
) -> Result<Vec<(Var, usize)>, BeliefError> {
    if observation.len() != model.obs_vars.len() {
        return Err(BeliefError::BadObservation(format!(
            "{} values given, the model has {} observation variables",
            observation.len(),
            model.obs_vars.len()
        )));
    }
    let mut fixed = Vec::with_capacity(observation.len());
    for (ov, &x) in model.obs_vars.iter().zip(observation) {
        if x >= ov.values.len() {
            return Err(BeliefError::BadObservation(format!(
                "value {x} out of range for `{}` ({} values)",
                ov.name,
                ov.values.len()
            )));
        }
        fixed.push((ov.var, x));
    }
    Ok(fixed)
}
