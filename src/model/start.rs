//! Starts with values known to the agent ([`Model::known_at_start`]): the
//! initial belief split by the values of those variables.

use add::{Add, AddError, AddResult};

use super::Model;

/// Most joint values of the known variables that the start is split into;
/// past this, [`Model::start_beliefs`] gives none and values are taken at the
/// initial belief itself (a lower bound of the split value).
pub const MAX_KNOWN_STARTS: usize = 1024;

impl Model {
    /// `init` times the indicator of each joint value of the known-at-start
    /// variables that has positive probability (unnormalised: each sums to the
    /// probability of its value), in row-major order of the values (the first
    /// variable most significant). Empty when no variable is known at start or
    /// when there are more than [`MAX_KNOWN_STARTS`] joint values.
    ///
    /// A policy's value of such a start is `sum_x max_alpha E[f_x alpha]`:
    /// the agent picks its vector knowing `x`. Since the maximum of a sum is at
    /// most the sum of the maxima, the value at `init` alone never exceeds it.
    pub fn start_beliefs(&mut self) -> AddResult<Vec<Add>> {
        let radix: Vec<usize> = self
            .known_at_start
            .iter()
            .map(|&i| self.state_vars[i].values.len())
            .collect();
        let count = radix
            .iter()
            .try_fold(1usize, |acc, &n| acc.checked_mul(n))
            .unwrap_or(usize::MAX);
        if radix.is_empty() || count > MAX_KNOWN_STARTS {
            return Ok(Vec::new());
        }
        let mut out = Vec::new();
        let mut digits = vec![0usize; radix.len()];
        for _ in 0..count {
            let (f, mass) = self.init_given(&digits)?;
            if mass > 0.0 {
                out.push(f);
            }
            for k in (0..digits.len()).rev() {
                digits[k] += 1;
                if digits[k] < radix[k] {
                    break;
                }
                digits[k] = 0;
            }
        }
        Ok(out)
    }

    /// The initial belief given the known-at-start values of the state
    /// `state` (value indices of every state variable), normalised; `None`
    /// when no variable is known at start (or the state has probability 0).
    /// An error when `state` does not give a value of every state variable.
    pub fn start_given(&mut self, state: &[usize]) -> AddResult<Option<Add>> {
        if self.known_at_start.is_empty() {
            return Ok(None);
        }
        let valid = state.len() == self.state_vars.len()
            && state
                .iter()
                .zip(&self.state_vars)
                .all(|(&x, v)| x < v.values.len());
        if !valid {
            return Err(AddError::Invalid(format!(
                "a state gives {} values in range, expected one for each of the {} state variables",
                state.len(),
                self.state_vars.len()
            )));
        }
        let values: Vec<usize> = self.known_at_start.iter().map(|&i| state[i]).collect();
        match self.init_given(&values)? {
            (f, m) if m > 0.0 => Ok(Some(self.mgr.scale(f, 1.0 / m)?)),
            _ => Ok(None),
        }
    }

    /// `init` times the indicator of `values` (one per known-at-start
    /// variable, in order), unnormalised, and its mass.
    fn init_given(&mut self, values: &[usize]) -> AddResult<(Add, f64)> {
        let mut f = self.init;
        for (&i, &x) in self.known_at_start.iter().zip(values) {
            let n = self.state_vars[i].values.len();
            let kids: Vec<Add> = (0..n)
                .map(|j| self.mgr.constant(if j == x { 1.0 } else { 0.0 }))
                .collect::<AddResult<_>>()?;
            let ind = self.mgr.decision(self.state_vars[i].var, &kids)?;
            f = self.mgr.times(f, ind)?;
        }
        let cur = self.current_vars();
        let mass = self.mgr.sum_out(f, &cur)?;
        Ok((f, self.mgr.constant_value(mass)?.unwrap_or(0.0)))
    }
}
