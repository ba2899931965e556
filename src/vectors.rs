//! Alpha vectors: the value function of a POMDP policy as the solver builds it
//! and the policy file stores it (neither needs the other's types).

use add::{Add, AddResult, Roots};

use crate::model::Model;

/// An alpha vector with its action, IR choices and observation strategy.
#[derive(Clone, Debug, PartialEq)]
pub struct Vector {
    /// The vector: a function of current state variables.
    pub alpha: Add,
    /// The action it prescribes.
    pub action: usize,
    /// The value chosen for each IR factor.
    pub ir: Vec<usize>,
    /// Observation strategy over observation variables: leaves index the next
    /// step's set (the previous iteration's, for a stationary policy).
    pub strategy: Option<Add>,
}

impl Roots for Vector {
    fn for_each_root(&mut self, f: &mut dyn FnMut(&mut Add)) {
        f(&mut self.alpha);
        self.strategy.for_each_root(f);
    }
}

/// The pointwise maximum of `fs` (the upper envelope of a vector set), built
/// as a balanced tree of pairs: the partial maxima stay small longer than in
/// a chain (on IPPC recon_3's sets it is several times faster). `None` for
/// no diagram.
pub fn envelope(mgr: &mut add::Manager, fs: &[Add]) -> AddResult<Option<Add>> {
    let mut level = fs.to_vec();
    while level.len() > 1 {
        let mut up = Vec::with_capacity(level.len().div_ceil(2));
        for pair in level.chunks(2) {
            up.push(match *pair {
                [x, y] => mgr.max(x, y)?,
                [x] => x,
                _ => unreachable!("chunks of two"),
            });
        }
        level = up;
    }
    Ok(level.first().copied())
}

/// Exact `V(b0)` of a vector set; with values known at start
/// ([`Model::known_at_start`]), the sum over the start beliefs of the best
/// vector at each ([`Model::start_beliefs`]).
pub fn initial_value(model: &mut Model, vectors: &[Vector]) -> AddResult<f64> {
    let starts = model.start_beliefs()?;
    if starts.is_empty() {
        return best_at(model, model.init, vectors);
    }
    // Values known at start: the agent picks its vector for each.
    let mut total = 0.0;
    for f in starts {
        total += best_at(model, f, vectors)?;
    }
    Ok(total)
}

/// `max_alpha sum_s b(s) alpha(s)` (for an unnormalised `b` too).
fn best_at(model: &mut Model, b: add::Add, vectors: &[Vector]) -> AddResult<f64> {
    let cur = model.current_vars();
    let mut best = f64::NEG_INFINITY;
    for v in vectors {
        let x = model.mgr.mul_sum_out(b, v.alpha, &cur)?;
        best = best.max(model.mgr.constant_value(x)?.unwrap_or(f64::NEG_INFINITY));
    }
    Ok(best)
}
