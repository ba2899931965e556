//! Flattening a factored [`Model`] into explicit tables ([`Flat`]: joint states, joint
//! observations, sparse transition and observation rows, expected rewards) and writing them as a
//! Cassandra `.pomdp` file.
//!
//! Limits: at most [`MAX_STATES`] (8,192) joint states and [`MAX_OBSERVATIONS`] joint observations, and at
//! most [`MAX_ENTRIES`] nonzero table entries. The format cannot express a horizon, information
//! actions, or observations that depend on the state before the transition; such models are
//! refused with a message saying why.

use std::fmt::Write as _;

use add::{Add, AddResult, Manager, Var};

use super::ExportError;
use crate::format::pomdp::Row;
use crate::model::Model;

/// The most joint states a `.pomdp` file is written for. Reading a `.pomdp` file back builds one
/// diagram node per state row with a child per state, so it costs `states^2` per action: about
/// 0.1 s per action at this size, 50 s in all for RockSample_7_8's 12,800 states and 13 actions.
pub const MAX_STATES: u128 = 1 << 13;
/// The most joint observations a `.pomdp` file is written for.
pub const MAX_OBSERVATIONS: u128 = 1 << 16;
/// The most nonzero transition and observation entries a `.pomdp` file is written with.
pub const MAX_ENTRIES: usize = 20_000_000;

/// A model as explicit tables over joint states and joint observations (row-major: the first
/// declared variable varies slowest).
#[derive(Debug, Clone, PartialEq)]
pub struct Flat {
    /// A name per joint state.
    pub states: Vec<String>,
    /// Action names.
    pub actions: Vec<String>,
    /// A name per joint observation (empty for an MDP).
    pub observations: Vec<String>,
    /// Whether [`Flat::states`], [`Flat::actions`] and [`Flat::observations`] are spelled as
    /// `.pomdp` names (else they are written as counts).
    pub named: [bool; 3],
    /// The initial belief.
    pub start: Vec<f64>,
    /// `transitions[a][s]`: the next-state distribution.
    pub transitions: Vec<Vec<Row>>,
    /// `observation_rows[a][s']`: the observation distribution.
    pub observation_rows: Vec<Vec<Row>>,
    /// `rewards[a][s]`: the expected immediate reward.
    pub rewards: Vec<Vec<f64>>,
    /// The discount factor.
    pub discount: f64,
}

fn is_pomdp_name(s: &str) -> bool {
    let b = s.as_bytes();
    !b.is_empty()
        && b[0].is_ascii_alphabetic()
        && b.iter()
            .all(|c| c.is_ascii_alphanumeric() || *c == b'_' || *c == b'-')
        && !crate::format::pomdp::is_reserved(s)
}

/// Joint names (values joined by `-`), when they are valid and distinct `.pomdp` names.
fn joint_names(domains: &[&[String]]) -> Option<Vec<String>> {
    let mut out = vec![String::new()];
    for d in domains {
        let mut next = Vec::with_capacity(out.len() * d.len());
        for p in &out {
            for v in d.iter() {
                next.push(if p.is_empty() {
                    v.clone()
                } else {
                    format!("{p}-{v}")
                });
            }
        }
        out = next;
    }
    let ok = {
        let mut seen = hashbrown::HashSet::new();
        out.iter()
            .all(|n| is_pomdp_name(n) && seen.insert(n.as_str()))
    };
    ok.then_some(out)
}

/// Every nonzero `(index, value)` of `g` over `vars` (in manager order), row-major.
fn nonzeros(mgr: &Manager, g: Add, vars: &[Var], out: &mut Row) -> AddResult<()> {
    fn rec(
        mgr: &Manager,
        g: Add,
        vars: &[Var],
        k: usize,
        idx: u64,
        out: &mut Row,
    ) -> AddResult<()> {
        if mgr.constant_value(g)? == Some(0.0) {
            return Ok(());
        }
        if k == vars.len() {
            let v = mgr.constant_value(g)?.ok_or_else(|| {
                add::AddError::Invalid("a diagram depends on an unexpected variable".into())
            })?;
            out.push((idx as u32, v));
            return Ok(());
        }
        let n = mgr.arity(vars[k]) as u64;
        if mgr.top_var(g)? == Some(vars[k]) {
            for (j, c) in mgr.children(g)?.into_iter().enumerate() {
                rec(mgr, c, vars, k + 1, idx * n + j as u64, out)?;
            }
        } else {
            for j in 0..n {
                rec(mgr, g, vars, k + 1, idx * n + j, out)?;
            }
        }
        Ok(())
    }
    rec(mgr, g, vars, 0, 0, out)
}

/// The assignment of `vars` for row-major index `idx`.
fn assign(mgr: &Manager, vars: &[Var], mut idx: usize, out: &mut Vec<(Var, usize)>) {
    out.clear();
    for &v in vars.iter().rev() {
        let n = mgr.arity(v);
        out.push((v, idx % n));
        idx /= n;
    }
    out.reverse();
}

/// Flattens `model` into explicit tables.
pub fn flatten(model: &mut Model) -> Result<Flat, ExportError> {
    let n = model.state_count();
    let m = model.joint_observation_count();
    if n > MAX_STATES {
        return Err(ExportError::Unsupported(format!(
            "{n} states: the .pomdp writer handles at most {MAX_STATES}"
        )));
    }
    if model.is_pomdp() && m > MAX_OBSERVATIONS {
        return Err(ExportError::Unsupported(format!(
            "{m} joint observations: the .pomdp writer handles at most {MAX_OBSERVATIONS}"
        )));
    }
    let (n, m) = (n as usize, if model.is_pomdp() { m as usize } else { 0 });
    let cur = model.current_vars();
    let next = model.next_vars();
    let obs = model.observation_vars();
    let mgr = &mut model.mgr;
    let sdom: Vec<&[String]> = model
        .state_vars
        .iter()
        .map(|v| v.values.as_slice())
        .collect();
    let odom: Vec<&[String]> = model.obs_vars.iter().map(|v| v.values.as_slice()).collect();
    let (states, s_named) = match joint_names(&sdom) {
        Some(x) => (x, true),
        None => ((0..n).map(|i| format!("s{i}")).collect(), false),
    };
    let (observations, o_named) = if m == 0 {
        (Vec::new(), true)
    } else {
        match joint_names(&odom) {
            Some(x) => (x, true),
            None => ((0..m).map(|i| format!("o{i}")).collect(), false),
        }
    };
    let actions: Vec<String> = model.actions.iter().map(|a| a.name.clone()).collect();
    let a_named = {
        let mut seen = hashbrown::HashSet::new();
        actions
            .iter()
            .all(|a| is_pomdp_name(a) && seen.insert(a.as_str()))
    };
    let mut entries = 0usize;
    let mut transitions = Vec::with_capacity(actions.len());
    let mut observation_rows = Vec::with_capacity(actions.len());
    let mut rewards = Vec::with_capacity(actions.len());
    let mut asg = Vec::new();
    let mut full = vec![0usize; mgr.var_count()];
    for act in &model.actions {
        let mut joint = mgr.one();
        for &c in &act.cpts {
            joint = mgr.times(joint, c)?;
        }
        let mut rows = Vec::with_capacity(n);
        for s in 0..n {
            assign(mgr, &cur, s, &mut asg);
            let g = mgr.restrict(joint, &asg)?;
            let mut row = Row::new();
            nonzeros(mgr, g, &next, &mut row)?;
            entries += row.len();
            rows.push(row);
        }
        transitions.push(rows);
        if m > 0 {
            let mut joint = mgr.one();
            for &o in &act.obs {
                let sup = mgr.support_mask(o)?;
                if cur.iter().any(|v| sup[v.index()]) {
                    return Err(ExportError::Unsupported(format!(
                        "in action `{}`, an observation depends on the state before the transition, which a .pomdp file cannot express",
                        act.name
                    )));
                }
                joint = mgr.times(joint, o)?;
            }
            let mut rows = Vec::with_capacity(n);
            for s2 in 0..n {
                assign(mgr, &next, s2, &mut asg);
                let g = mgr.restrict(joint, &asg)?;
                let mut row = Row::new();
                nonzeros(mgr, g, &obs, &mut row)?;
                entries += row.len();
                rows.push(row);
            }
            observation_rows.push(rows);
        }
        if entries > MAX_ENTRIES {
            return Err(ExportError::Unsupported(format!(
                "more than {MAX_ENTRIES} nonzero entries: too large for a .pomdp file"
            )));
        }
        let mut r = Vec::with_capacity(n);
        for s in 0..n {
            assign(mgr, &cur, s, &mut asg);
            for &(v, j) in &asg {
                full[v.index()] = j;
            }
            r.push(mgr.eval(act.reward, &full)?);
        }
        rewards.push(r);
    }
    let mut start = Vec::with_capacity(n);
    for s in 0..n {
        assign(mgr, &cur, s, &mut asg);
        for &(v, j) in &asg {
            full[v.index()] = j;
        }
        start.push(mgr.eval(model.init, &full)?);
    }
    Ok(Flat {
        states,
        actions,
        observations,
        named: [s_named, a_named, o_named],
        start,
        transitions,
        observation_rows,
        rewards,
        discount: model.discount,
    })
}

/// Writes `model` as a `.pomdp` file.
pub fn to_pomdp(model: &mut Model) -> Result<String, ExportError> {
    if model.horizon.is_some() {
        return Err(ExportError::Unsupported(
            "the model has a finite horizon, which a .pomdp file cannot hold".into(),
        ));
    }
    if !model.ir_factors.is_empty() {
        return Err(ExportError::Unsupported(
            "the model has information actions (POMDP-IR), which a .pomdp file cannot hold".into(),
        ));
    }
    if model.constraints.is_some() {
        return Err(ExportError::Unsupported(
            "the model has action constraints (an event-driven POMDP), which a .pomdp file cannot hold"
                .into(),
        ));
    }
    let f = flatten(model)?;
    let mut out = String::new();
    let _ = writeln!(out, "# Written by sperseus convert from {}.", model.file);
    if model.state_vars.len() > 1 {
        let names: Vec<&str> = model.state_vars.iter().map(|v| v.name.as_str()).collect();
        let _ = writeln!(out, "# States: joint values of {}.", names.join(", "));
    }
    let _ = writeln!(out, "discount: {:?}", f.discount);
    out.push_str("values: reward\n");
    let list = |out: &mut String, key: &str, names: &[String], named: bool| {
        if named {
            let _ = writeln!(out, "{key}: {}", names.join(" "));
        } else {
            let _ = writeln!(out, "{key}: {}", names.len());
        }
    };
    list(&mut out, "states", &f.states, f.named[0]);
    list(&mut out, "actions", &f.actions, f.named[1]);
    if !f.observations.is_empty() {
        list(&mut out, "observations", &f.observations, f.named[2]);
    }
    let sname = |i: usize| -> String {
        if f.named[0] {
            f.states[i].clone()
        } else {
            i.to_string()
        }
    };
    let aname = |i: usize| -> String {
        if f.named[1] {
            f.actions[i].clone()
        } else {
            i.to_string()
        }
    };
    let oname = |i: usize| -> String {
        if f.named[2] {
            f.observations[i].clone()
        } else {
            i.to_string()
        }
    };
    out.push_str("\nstart:");
    for p in &f.start {
        let _ = write!(out, " {p:?}");
    }
    out.push_str("\n\n");
    for (a, rows) in f.transitions.iter().enumerate() {
        for (s, row) in rows.iter().enumerate() {
            for &(j, p) in row {
                let _ = writeln!(
                    out,
                    "T: {} : {} : {} {p:?}",
                    aname(a),
                    sname(s),
                    sname(j as usize)
                );
            }
        }
    }
    for (a, rows) in f.observation_rows.iter().enumerate() {
        for (s, row) in rows.iter().enumerate() {
            for &(o, p) in row {
                let _ = writeln!(
                    out,
                    "O: {} : {} : {} {p:?}",
                    aname(a),
                    sname(s),
                    oname(o as usize)
                );
            }
        }
    }
    let pomdp = !f.observations.is_empty();
    for (a, r) in f.rewards.iter().enumerate() {
        for (s, &v) in r.iter().enumerate() {
            if v != 0.0 {
                if pomdp {
                    let _ = writeln!(out, "R: {} : {} : * : * {v:?}", aname(a), sname(s));
                } else {
                    let _ = writeln!(out, "R: {} : {} : * {v:?}", aname(a), sname(s));
                }
            }
        }
    }
    Ok(out)
}
