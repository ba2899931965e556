//! The model of a small POMDP as sparse flat tables over joint states and
//! joint observations, for the dense upper bounds ([`super::upper`]).
//!
//! States and joint observations are numbered row-major over their variables
//! in declaration order (the first most significant), like
//! [`crate::solve::factored::FactoredBelief::joint_support`].

use add::{Add, AddResult, Var};

use crate::model::Model;

/// One action's transitions and observations: per state `s`, the successors
/// `s'` with `T(s'|s,a) > 0`, and per successor the joint-observation
/// probabilities `O(o | s, s', a)`.
pub(super) struct ActionTables {
    /// `next[s]`: `(s', T(s'|s,a))`.
    pub(super) next: Vec<Vec<(u32, f64)>>,
    /// `obs[s]`: for the `k`-th successor of `s`, `obs[s][k * O .. (k + 1) * O]`.
    pub(super) obs: Vec<Vec<f64>>,
    /// `R_a(s)`.
    pub(super) reward: Vec<f64>,
}

/// Flat tables of a model.
pub(super) struct FlatTables {
    /// Number of joint states.
    pub(super) states: usize,
    /// Number of joint observations.
    pub(super) observations: usize,
    /// Per action.
    pub(super) actions: Vec<ActionTables>,
    /// `sum_f max_v r_fv(s)`: the information rewards a fully informed agent
    /// collects each step (zero without IR factors).
    pub(super) ir_max: Vec<f64>,
    /// `ir[f][v][s]`: information rewards.
    pub(super) ir: Vec<Vec<Vec<f64>>>,
}

impl FlatTables {
    /// The tables of `model`, or `None` when some action's dense table of
    /// `T * O` over (states, next states, observations) would exceed
    /// `max_entries`.
    pub(super) fn build(model: &mut Model, max_entries: u128) -> AddResult<Option<FlatTables>> {
        let states = model.state_count();
        let observations = model.joint_observation_count();
        if states.saturating_mul(states).saturating_mul(observations) > max_entries {
            return Ok(None);
        }
        let (ns, no) = (states as usize, observations as usize);
        // Level order: cur0 next0 cur1 next1 ... obs0 obs1 ... (the fast path
        // of `to_dense`), with the digit positions of each.
        let mut vars: Vec<Var> = Vec::new();
        let mut radix: Vec<usize> = Vec::new();
        for sv in &model.state_vars {
            vars.push(sv.var);
            vars.push(sv.next);
            radix.push(sv.values.len());
            radix.push(sv.values.len());
        }
        for ov in &model.obs_vars {
            vars.push(ov.var);
            radix.push(ov.values.len());
        }
        let nsv = model.state_vars.len();
        let cur = model.current_vars();
        let mut actions = Vec::with_capacity(model.actions.len());
        for a in 0..model.actions.len() {
            let act = model.actions[a].clone();
            let mut joint = model.mgr.one();
            for &f in act.cpts.iter().chain(&act.obs) {
                joint = model.mgr.times(joint, f)?;
            }
            let table = model.mgr.to_dense(joint, &vars)?;
            let mut next: Vec<Vec<(u32, f64)>> = vec![Vec::new(); ns];
            let mut obs: Vec<Vec<f64>> = vec![Vec::new(); ns];
            // Decode each entry's digits into (s, s', o).
            let mut digits = vec![0usize; radix.len()];
            let mut last: Vec<Option<u32>> = vec![None; ns];
            // Row-major over the level order: for one (s, s') pair, the
            // observation digits vary fastest, so its observations are
            // consecutive entries.
            for &p in &table {
                if p != 0.0 {
                    let (mut s, mut s2, mut o) = (0usize, 0usize, 0usize);
                    for i in 0..nsv {
                        s = s * radix[2 * i] + digits[2 * i];
                        s2 = s2 * radix[2 * i + 1] + digits[2 * i + 1];
                    }
                    for (j, d) in digits[2 * nsv..].iter().enumerate() {
                        o = o * radix[2 * nsv + j] + d;
                    }
                    if last[s] != Some(s2 as u32) {
                        next[s].push((s2 as u32, 0.0));
                        obs[s].extend(std::iter::repeat_n(0.0, no));
                        last[s] = Some(s2 as u32);
                    }
                    let k = next[s].len() - 1;
                    obs[s][k * no + o] = p;
                }
                // Next digits (last fastest).
                for i in (0..digits.len()).rev() {
                    digits[i] += 1;
                    if digits[i] < radix[i] {
                        break;
                    }
                    digits[i] = 0;
                }
            }
            // T(s'|s) = sum_o T O; O = T O / T.
            for s in 0..ns {
                for (k, e) in next[s].iter_mut().enumerate() {
                    let row = &mut obs[s][k * no..(k + 1) * no];
                    let t: f64 = row.iter().sum();
                    e.1 = t;
                    if t > 0.0 {
                        row.iter_mut().for_each(|x| *x /= t);
                    }
                }
            }
            let reward = model.mgr.to_dense(act.reward, &cur)?;
            actions.push(ActionTables { next, obs, reward });
        }
        let mut ir = Vec::with_capacity(model.ir_factors.len());
        let mut ir_max = vec![0.0; ns];
        for f in model.ir_factors.clone() {
            let mut rows = Vec::with_capacity(f.rewards.len());
            for &r in &f.rewards {
                rows.push(model.mgr.to_dense(r, &cur)?);
            }
            for (s, m) in ir_max.iter_mut().enumerate() {
                *m += rows.iter().map(|r| r[s]).fold(f64::NEG_INFINITY, f64::max);
            }
            ir.push(rows);
        }
        Ok(Some(FlatTables {
            states: ns,
            observations: no,
            actions,
            ir_max,
            ir,
        }))
    }

    /// A diagram over current state variables as a dense vector over states.
    pub(super) fn dense(model: &Model, f: Add) -> AddResult<Vec<f64>> {
        model.mgr.to_dense(f, &model.current_vars())
    }
}
