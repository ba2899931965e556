//! A [`FlatPomdp`] (a `.pomdp` file) as a [`Model`]: one state variable `state` with the file's
//! states as values, one observation variable `obs` (absent for an MDP), and for each action a
//! transition diagram over `state, state'`, an observation diagram over `state', obs'` and the
//! expected reward over `state`. The solver's dense paths serve such models.

use add::{Add, AddResult, Manager, Var};

use super::build::{add_err, assemble, Parts};
use super::{Action, Model, ObsVar, StateVar};
use crate::format::pomdp::{FlatPomdp, Row};
use crate::format::{Diagnostic, Span};

/// The name of the state variable of a model read from a `.pomdp` file.
pub const STATE_VAR: &str = "state";
/// The name of the observation variable of a model read from a `.pomdp` file.
pub const OBS_VAR: &str = "obs";

/// Reads a `.pomdp` file held in memory and builds its model.
pub fn load(file: &str, text: &[u8]) -> Result<Model, Diagnostic> {
    let flat = crate::format::pomdp::parse(file, text)?;
    build(&flat).map_err(|e| add_err(file, text, e, Span::default()))
}

/// The diagram of a function of `outer` whose value at `i` is the sparse row `rows[i]` over
/// `inner`.
fn rows_diagram(mgr: &mut Manager, outer: Var, inner: Var, rows: &[Row]) -> AddResult<Add> {
    let m = mgr.arity(inner);
    let zero = mgr.zero();
    let mut kids = Vec::with_capacity(rows.len());
    let mut leaves = vec![zero; m];
    for row in rows {
        leaves.iter_mut().for_each(|x| *x = zero);
        for &(j, p) in row {
            leaves[j as usize] = mgr.constant(p)?;
        }
        kids.push(mgr.decision(inner, &leaves)?);
    }
    mgr.decision(outer, &kids)
}

/// Builds the model of a read `.pomdp` file.
pub fn build(f: &FlatPomdp) -> AddResult<Model> {
    let mut mgr = Manager::new();
    let values: Vec<&str> = f.states.iter().map(String::as_str).collect();
    let s = mgr.new_var_with_values(STATE_VAR, &values)?;
    let s2 = mgr.new_var_with_values(&format!("{STATE_VAR}'"), &values)?;
    let o = if f.is_pomdp() {
        let ov: Vec<&str> = f.observations.iter().map(String::as_str).collect();
        Some(mgr.new_var_with_values(&format!("{OBS_VAR}'"), &ov)?)
    } else {
        None
    };
    let mut actions = Vec::with_capacity(f.actions.len());
    for (a, name) in f.actions.iter().enumerate() {
        let cpt = rows_diagram(&mut mgr, s, s2, &f.transitions[a])?;
        let obs = match o {
            Some(o) => vec![rows_diagram(&mut mgr, s2, o, &f.observation_rows[a])?],
            None => Vec::new(),
        };
        let reward = mgr.from_dense(&[s], &f.rewards[a])?;
        actions.push(Action {
            name: name.clone(),
            cpts: vec![cpt],
            obs,
            reward,
        });
    }
    let init = mgr.from_dense(&[s], &f.start)?;
    let state_vars = vec![StateVar {
        name: STATE_VAR.into(),
        values: f.states.clone(),
        var: s,
        next: s2,
    }];
    let obs_vars = match o {
        Some(var) => vec![ObsVar {
            name: OBS_VAR.into(),
            values: f.observations.clone(),
            var,
        }],
        None => Vec::new(),
    };
    assemble(Parts {
        file: f.file.clone(),
        mgr,
        state_vars,
        obs_vars,
        actions,
        init,
        known_at_start: Vec::new(),
        discount: f.discount,
        warnings: f.warnings.clone(),
    })
}
