//! The exact value at `b0` of a finite-horizon policy as it is written and
//! run: exact beliefs, and at each decision the vector best at the belief (the
//! first of equals, as the controller takes it) and its action, over the whole
//! tree of observations. Where the tree is small this replaces an estimate by
//! the number itself: the value of the policy written, a lower bound on the
//! optimum. A QMDP vector's value is not its plan's (it has none), so where the
//! fill selection writes QMDP's vectors nothing cheaper is sound.

use crate::model::Model;
use crate::run::belief::{self, Belief, BeliefError};
use crate::vectors::Vector;

/// Beliefs (observation branches followed) the tree may take; past it there
/// is no exact value. Tiger at horizon 8 takes 254.
pub const MOST_BELIEFS: usize = 20_000;

/// Joint states a model may have for the tree: those on which
/// `simulate --belief auto` tracks exact beliefs throughout
/// ([`crate::run::factored::AUTO_EXACT_MAX_STATES`]), so that the tree's
/// beliefs are the controller's.
const MOST_STATES: f64 = crate::run::factored::AUTO_EXACT_MAX_STATES;

/// The exact value at the initial belief of `steps` (`steps[t]`: the set of
/// decision `t`) and the number of beliefs its tree took, discounting by
/// `gamma`; `None` when the tree passes [`MOST_BELIEFS`] beliefs, the model
/// has more than 512 states, information rewards or action constraints (the
/// controller's choices there are not the best vector's alone), or its
/// start is split by values known at step 0.
pub fn written_value(
    model: &mut Model,
    steps: &[Vec<Vector>],
    gamma: f64,
) -> Result<Option<(f64, usize)>, BeliefError> {
    if model.state_count() as f64 > MOST_STATES
        || !model.known_at_start.is_empty()
        || !model.ir_factors.is_empty()
        || model.constraints.is_some()
    {
        return Ok(None);
    }
    let b0 = Belief::initial(model);
    let mut tree = Tree {
        steps,
        gamma,
        observations: observations(model),
        beliefs: 0,
    };
    Ok(tree.value(model, 0, &b0)?.map(|v| (v, tree.beliefs)))
}

/// Every joint observation (value indices, last variable fastest).
fn observations(model: &Model) -> Vec<Vec<usize>> {
    let mut out = vec![Vec::new()];
    for o in &model.obs_vars {
        out = out
            .into_iter()
            .flat_map(|prefix| {
                (0..o.values.len()).map(move |v| {
                    let mut x = prefix.clone();
                    x.push(v);
                    x
                })
            })
            .collect();
    }
    out
}

/// The recursion's fixed parts and its count of beliefs.
struct Tree<'a> {
    steps: &'a [Vec<Vector>],
    gamma: f64,
    observations: Vec<Vec<usize>>,
    beliefs: usize,
}

impl Tree<'_> {
    /// The value from belief `b` at decision `t`; `None` past the budget.
    fn value(
        &mut self,
        model: &mut Model,
        t: usize,
        b: &Belief,
    ) -> Result<Option<f64>, BeliefError> {
        let Some(set) = self.steps.get(t) else {
            return Ok(None);
        };
        let alphas: Vec<add::Add> = set.iter().map(|v| v.alpha).collect();
        let values = belief::values_of(model, b, &alphas)?;
        let mut best = (0, f64::NEG_INFINITY);
        for (k, &x) in values.iter().enumerate() {
            if x > best.1 {
                best = (k, x);
            }
        }
        let Some(chosen) = set.get(best.0) else {
            // No vector to act on: no value to claim.
            return Ok(None);
        };
        let a = chosen.action;
        let mut total = belief::value_of(model, b, model.actions[a].reward)?;
        if t + 1 == self.steps.len() {
            return Ok(Some(total));
        }
        for k in 0..self.observations.len() {
            self.beliefs += 1;
            if self.beliefs > MOST_BELIEFS {
                return Ok(None);
            }
            let o = self.observations[k].clone();
            let Some((p, next)) = belief::observe(model, b, a, &o)? else {
                continue;
            };
            match self.value(model, t + 1, &next)? {
                Some(v) => total += self.gamma * p * v,
                None => return Ok(None),
            }
        }
        Ok(Some(total))
    }
}
