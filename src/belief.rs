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
//! An observation of probability zero is [`BeliefError::ImpossibleObservation`],
//! never a silent reset.
//!
//! ```no_run
//! use sperseus::{belief, Model};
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

/// The unnormalised next belief over **next** state variables:
/// `sum_s b(s) prod_i T_i prod_j O_j(o_j)`.
pub fn joint_next(
    model: &mut Model,
    belief: &Belief,
    action: usize,
    observation: &[usize],
) -> Result<Add, BeliefError> {
    let act = model
        .actions
        .get(action)
        .ok_or(BeliefError::BadAction(action))?;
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
    let mut factors = Vec::with_capacity(1 + act.cpts.len() + act.obs.len());
    factors.push(belief.dd);
    factors.extend_from_slice(&act.cpts);
    let obs = act.obs.clone();
    for o in obs {
        let r = model.mgr.restrict(o, &fixed)?;
        factors.push(r);
    }
    let cur = model.current_vars();
    Ok(model.mgr.multiply_sum_out(&factors, &cur)?)
}

/// The probability of `observation` after doing `action` in `belief`:
/// `P(o | b, a) = sum_{s,s'} b(s) T(s'|s) O(o|s',s)`.
pub fn observation_probability(
    model: &mut Model,
    belief: &Belief,
    action: usize,
    observation: &[usize],
) -> Result<f64, BeliefError> {
    let j = joint_next(model, belief, action, observation)?;
    let next = model.next_vars();
    let one = model.mgr.one();
    sum_product(&model.mgr, j, one, &next)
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
    let j = joint_next(model, belief, action, observation)?;
    let next = model.next_vars();
    let one = model.mgr.one();
    let z = sum_product(&model.mgr, j, one, &next)?;
    if z.is_nan() || z <= 0.0 {
        return Err(BeliefError::ImpossibleObservation {
            action: model.actions[action].name.clone(),
            observation: describe_observation(model, observation),
        });
    }
    if !z.is_finite() {
        return Err(BeliefError::NotADistribution(z));
    }
    let scaled = if z == 1.0 {
        j
    } else {
        model.mgr.scale(j, 1.0 / z)?
    };
    let map = model.unprime_map();
    let dd = model.mgr.rename(scaled, &map)?;
    Ok(Belief { dd })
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
    let cur = model.current_vars();
    let mut out = Vec::with_capacity(arity);
    for j in 0..arity {
        let ind = model.mgr.indicator(v, j)?;
        out.push(sum_product(&model.mgr, belief.dd, ind, &cur)?);
    }
    Ok(out)
}

/// Every state variable's marginal, in declaration order.
pub fn marginals(model: &mut Model, belief: &Belief) -> Result<Vec<Vec<f64>>, BeliefError> {
    (0..model.state_vars.len())
        .map(|i| marginal(model, belief, i))
        .collect()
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

/// `sum_{vars} f * g` as a number, by one memoised traversal of the pair of
/// diagrams that creates no nodes or leaves (the fused `mul_sum_out` would
/// intern every partial sum as a leaf). `vars` must be in level order and cover
/// the support of `f` and `g`; a variable that neither tests on a path counts
/// its number of values.
fn sum_product(mgr: &Manager, f: Add, g: Add, vars: &[Var]) -> Result<f64, BeliefError> {
    Ok(mgr.sum_of_product(f, g, vars)?)
}
