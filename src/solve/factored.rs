//! Factored beliefs (one marginal per state variable), as Symbolic Perseus uses
//! them while solving: expectation, the projected belief update, sampling of true
//! states and observations from the model.

use add::{Add, AddResult, Var};
use rand::Rng;

use crate::model::Model;

/// A product of per-variable marginals over the current state variables.
#[derive(Clone, Debug, PartialEq)]
pub struct FactoredBelief {
    /// `marginals[i][j]`: probability that state variable `i` has value `j`.
    pub marginals: Vec<Vec<f64>>,
    /// The same, indexed by manager variable (empty for other variables), as the
    /// engine's weighted operations take them.
    weights: Vec<Vec<f64>>,
}

impl FactoredBelief {
    /// A belief from marginals (one per state variable, in declaration order).
    pub fn new(model: &Model, marginals: Vec<Vec<f64>>) -> Self {
        let weights = Self::weights_of(model, &marginals);
        FactoredBelief { marginals, weights }
    }

    /// Marginals of the state variables (in declaration order) as weights
    /// indexed by manager variable, like [`weights`](Self::weights).
    pub fn weights_of(model: &Model, marginals: &[Vec<f64>]) -> Vec<Vec<f64>> {
        let mut weights = vec![Vec::new(); model.mgr.var_count()];
        for (i, s) in model.state_vars.iter().enumerate() {
            weights[s.var.index()] = marginals[i].clone();
        }
        weights
    }

    /// The marginals of a joint distribution over current state variables.
    pub fn from_joint(model: &mut Model, joint: Add) -> AddResult<Self> {
        let cur = model.current_vars();
        let mut marginals = Vec::with_capacity(cur.len());
        for (i, &v) in cur.iter().enumerate() {
            let others: Vec<Var> = cur.iter().copied().filter(|&w| w != v).collect();
            let m = model.mgr.sum_out(joint, &others)?;
            let n = model.state_vars[i].values.len();
            let mut row = Vec::with_capacity(n);
            let mut assign = vec![0usize; model.mgr.var_count()];
            for j in 0..n {
                assign[v.index()] = j;
                row.push(model.mgr.eval(m, &assign)?);
            }
            let t: f64 = row.iter().sum();
            if t > 0.0 {
                row.iter_mut().for_each(|x| *x /= t);
            }
            marginals.push(row);
        }
        Ok(Self::new(model, marginals))
    }

    /// The point mass on a state (value index per state variable).
    pub fn point(model: &Model, state: &[usize]) -> Self {
        let marginals = model
            .state_vars
            .iter()
            .zip(state)
            .map(|(v, &x)| {
                (0..v.values.len())
                    .map(|j| if j == x { 1.0 } else { 0.0 })
                    .collect()
            })
            .collect();
        Self::new(model, marginals)
    }

    /// Weights indexed by manager variable.
    pub fn weights(&self) -> &[Vec<f64>] {
        &self.weights
    }

    /// The joint probability of every state, row-major over the state variables
    /// in declaration order (the first most significant), as the nonzero
    /// entries `(index, probability)`.
    pub fn joint_support(&self) -> Vec<(usize, f64)> {
        let mut out = vec![(0usize, 1.0f64)];
        for m in &self.marginals {
            let mut next = Vec::with_capacity(out.len() * m.len());
            for &(i, p) in &out {
                for (j, &q) in m.iter().enumerate() {
                    if q != 0.0 {
                        next.push((i * m.len() + j, p * q));
                    }
                }
            }
            out = next;
        }
        out
    }

    /// `E_b[f]` for a function of current state variables.
    pub fn expect(&self, model: &mut Model, f: Add) -> AddResult<f64> {
        model.mgr.expectation(f, &self.weights)
    }

    /// Max-norm distance between two beliefs' marginals.
    pub fn distance(&self, other: &FactoredBelief) -> f64 {
        self.marginals
            .iter()
            .zip(&other.marginals)
            .flat_map(|(a, b)| a.iter().zip(b).map(|(x, y)| (x - y).abs()))
            .fold(0.0, f64::max)
    }

    /// The belief as a product of per-variable diagrams (factors).
    pub fn factors(&self, model: &mut Model) -> AddResult<Vec<Add>> {
        let vars = model.current_vars();
        vars.iter()
            .zip(&self.marginals)
            .map(|(&v, m)| model.mgr.var_table(v, m))
            .collect()
    }

    /// The projected update: the exact posterior of the factored prior after
    /// `action` and the observation `obs` (value per observation variable),
    /// projected back onto its marginals. Returns the belief and `P(obs | b, a)`
    /// (`None` when the observation is impossible).
    pub fn update(
        &self,
        model: &mut Model,
        action: usize,
        obs: &[usize],
    ) -> AddResult<Option<(Self, f64)>> {
        let mut factors = self.factors(model)?;
        factors.extend_from_slice(&model.actions[action].cpts);
        // Every observation variable is fixed in every function: an observation
        // function may mention other observation variables.
        let fixed: Vec<(Var, usize)> = model
            .obs_vars
            .iter()
            .zip(obs)
            .map(|(ov, &x)| (ov.var, x))
            .collect();
        for &f in model.actions[action].obs.clone().iter() {
            factors.push(model.mgr.restrict(f, &fixed)?);
        }
        let cur = model.current_vars();
        let joint = model.mgr.multiply_sum_out(&factors, &cur)?;
        let next = model.next_vars();
        let total = model.mgr.sum_out(joint, &next)?;
        let p = model.mgr.constant_value(total)?.unwrap_or(0.0);
        if p <= 0.0 || p.is_nan() {
            return Ok(None);
        }
        let mut marginals = Vec::with_capacity(next.len());
        let mut assign = vec![0usize; model.mgr.var_count()];
        for (i, &v) in next.iter().enumerate() {
            let others: Vec<Var> = next.iter().copied().filter(|&w| w != v).collect();
            let m = model.mgr.sum_out(joint, &others)?;
            let n = model.state_vars[i].values.len();
            let mut row = Vec::with_capacity(n);
            for j in 0..n {
                assign[v.index()] = j;
                row.push((model.mgr.eval(m, &assign)? / p).max(0.0));
            }
            let t: f64 = row.iter().sum();
            row.iter_mut().for_each(|x| *x /= t);
            marginals.push(row);
        }
        Ok(Some((Self::new(model, marginals), p)))
    }
}

/// Draws an index from unnormalised weights.
pub fn draw(rng: &mut impl Rng, weights: &[f64]) -> usize {
    let total: f64 = weights.iter().sum();
    let mut u = rng.gen::<f64>() * total;
    for (i, &w) in weights.iter().enumerate() {
        if u < w {
            return i;
        }
        u -= w;
    }
    weights.iter().rposition(|&w| w > 0.0).unwrap_or(0)
}

/// A topological order of the state variables for `action` (synchronic arcs:
/// a CPT that mentions another next-step variable comes after it).
pub fn sampling_order(model: &mut Model, action: usize) -> AddResult<Vec<usize>> {
    let n = model.state_vars.len();
    let next = model.next_vars();
    let mut deps = Vec::with_capacity(n);
    for i in 0..n {
        let sup = model.mgr.support_mask(model.actions[action].cpts[i])?;
        deps.push(
            (0..n)
                .filter(|&k| k != i && sup[next[k].index()])
                .collect::<Vec<_>>(),
        );
    }
    // A cycle cannot happen (the loader rejects them); fall back to index order.
    Ok(crate::model::dependency_order(&deps).unwrap_or_else(|_| (0..n).collect()))
}

/// Samples the next state and the observation after `action` in `state`.
/// `order` is [`sampling_order`] of the action.
pub fn sample_step(
    model: &mut Model,
    rng: &mut impl Rng,
    state: &[usize],
    action: usize,
    order: &[usize],
) -> AddResult<(Vec<usize>, Vec<usize>)> {
    let mut assign = vec![0usize; model.mgr.var_count()];
    for (i, s) in model.state_vars.iter().enumerate() {
        assign[s.var.index()] = state[i];
    }
    let mut next = vec![0usize; state.len()];
    for &i in order {
        let v = model.state_vars[i].next;
        let f = model.actions[action].cpts[i];
        let n = model.state_vars[i].values.len();
        let mut w = Vec::with_capacity(n);
        for j in 0..n {
            assign[v.index()] = j;
            w.push(model.mgr.eval(f, &assign)?);
        }
        let j = draw(rng, &w);
        assign[v.index()] = j;
        next[i] = j;
    }
    // An observation function may mention other observation variables: draw
    // them in dependency order (index order when none does).
    let m = model.obs_vars.len();
    let mut deps = Vec::with_capacity(m);
    for j in 0..m {
        let sup = model.mgr.support_mask(model.actions[action].obs[j])?;
        deps.push(
            (0..m)
                .filter(|&k| k != j && sup[model.obs_vars[k].var.index()])
                .collect::<Vec<_>>(),
        );
    }
    let obs_order = crate::model::dependency_order(&deps).unwrap_or_else(|_| (0..m).collect());
    let mut obs = vec![0usize; m];
    for j in obs_order {
        let v = model.obs_vars[j].var;
        let f = model.actions[action].obs[j];
        let n = model.obs_vars[j].values.len();
        let mut w = Vec::with_capacity(n);
        for x in 0..n {
            assign[v.index()] = x;
            w.push(model.mgr.eval(f, &assign)?);
        }
        let x = draw(rng, &w);
        assign[v.index()] = x;
        obs[j] = x;
    }
    Ok((next, obs))
}

/// Samples a state from a factored belief.
pub fn sample_state(rng: &mut impl Rng, b: &FactoredBelief) -> Vec<usize> {
    b.marginals.iter().map(|m| draw(rng, m)).collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    /// `o2` is a function of `o1` (and declared first): `o2 = p` exactly when
    /// `o1 = u`.
    const MODEL: &str = "\
(variables (x a b))
(observations (o2 p q) (o1 u v))
action go
  x (SAMEx)
  observe
    o2 (o1' (u (o2' (p (1)))) (v (o2' (q (1)))))
    o1 (x' (a (o1' (u (0.8)) (v (0.2)))) (b (o1' (u (0.3)) (v (0.7)))))
  endobserve
endaction
reward (0)
discount 0.9
";

    #[test]
    fn observation_functions_over_other_observation_variables() {
        let mut m = Model::from_bytes("dep.sp", MODEL.as_bytes()).unwrap();
        let b = FactoredBelief::new(&m, vec![vec![0.5, 0.5]]);
        // (o2 p, o1 u): P = 0.5 * 0.8 + 0.5 * 0.3; posterior of a 0.4 / 0.55.
        let (post, p) = b.update(&mut m, 0, &[0, 0]).unwrap().unwrap();
        assert!((p - 0.55).abs() < 1e-12, "{p}");
        assert!((post.marginals[0][0] - 0.4 / 0.55).abs() < 1e-12);
        assert!(
            b.update(&mut m, 0, &[1, 0]).unwrap().is_none(),
            "(q, u) is impossible"
        );
        // Sampling draws o1 before the o2 that depends on it.
        let order = sampling_order(&mut m, 0).unwrap();
        let mut rng = rand::rngs::StdRng::seed_from_u64(3);
        let mut seen = [0usize; 2];
        for _ in 0..200 {
            let (_, o) = sample_step(&mut m, &mut rng, &[0], 0, &order).unwrap();
            assert_eq!(o[0], o[1], "o2 = p exactly when o1 = u: {o:?}");
            seen[o[1]] += 1;
        }
        assert!(seen[0] > 0 && seen[1] > 0, "{seen:?}");
    }
}
