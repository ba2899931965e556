//! The sets a solve starts from, each a lower bound: pure strategies (the value
//! of always doing one action), constant bounds, the myopic set.

use add::{Add, AddResult, Roots};

use super::compliance::uncovered;
use super::flat_tables::{ActionTables, FlatTables};
use super::ir::worst_case_ir;
use super::iteration::gc_trigger;
use super::options::TABLE_ENTRIES;
use super::projections::compile_regression;
use crate::model::Model;
use crate::solve::Clock;
use crate::vectors::Vector;

/// Most evaluation sweeps of a pure strategy (every sweep keeps a lower bound;
/// Perseus improves them anyway).
pub(super) const PURE_ITERATIONS: usize = 1000;

/// Work budget of all pure-strategy evaluations together, in node constructions
/// ([`add::Manager::work`]; about 3 s here). Counted, not timed, so that the
/// initial vectors (and the policy) do not depend on the machine's speed.
pub(super) const PURE_WORK: u64 = 30_000_000;

/// Pure strategies: for each action the value of always doing it (with the IR
/// values of best worst case), by iteration from a constant lower bound, so each
/// iterate is a lower bound of that policy's value. Pointwise-dominated vectors
/// are dropped.
///
/// With `tables` (models with table backups, see `table_backup`), each
/// evaluation sweeps the sparse transitions instead of a dense regression
/// (TagAvoid's one 870-valued variable made that a dense 870 x 870 product per
/// sweep: 4.9 s of a 20-iteration solve).
pub(super) fn pure_strategies(
    model: &mut Model,
    gamma: f64,
    tol: f64,
    clock: &Clock,
    (extra, tables): (&mut dyn Roots, Option<&FlatTables>),
) -> AddResult<Vec<Vector>> {
    let mut out: Vec<Vector> = Vec::new();
    let (ir_choice, ir_rewards, _) = worst_case_ir(model)?;
    let mut ir_sum: Option<Add> = None;
    for r in ir_rewards {
        ir_sum = Some(match ir_sum {
            None => r,
            Some(s) => model.mgr.plus(s, r)?,
        });
    }
    // With action constraints, "always a" may not comply: its vector is then
    // the constant value of the worst reward of any action forever.
    let global_lo = match model.constraints {
        Some(_) => lowest_reward(model, ir_sum)?,
        None => f64::NEG_INFINITY,
    };
    for a in 0..model.actions.len() {
        let mut r = model.actions[a].reward;
        if let Some(s) = ir_sum {
            r = model.mgr.plus(r, s)?;
        }
        if !repeatable(model, a) {
            out.push(Vector {
                alpha: model.mgr.constant(global_lo / (1.0 - gamma))?,
                action: a,
                ir: ir_choice.clone(),
                strategy: None,
            });
            continue;
        }
        let lo = model.mgr.leaf_min(r)?;
        if let Some(t) = tables {
            let alpha = pure_strategy_sparse(
                model,
                &t.actions[a],
                r,
                lo / (1.0 - gamma),
                (gamma, tol),
                clock,
            )?;
            out.push(Vector {
                alpha,
                action: a,
                ir: ir_choice.clone(),
                strategy: None,
            });
            continue;
        }
        let started = model.mgr.work();
        let budget = PURE_WORK / model.actions.len() as u64;
        if let Some(v) =
            pure_strategy_dense(model, a, r, lo / (1.0 - gamma), gamma, tol, clock, budget)?
        {
            out.push(Vector {
                alpha: v,
                action: a,
                ir: ir_choice.clone(),
                strategy: None,
            });
            continue;
        }
        let mut v = model.mgr.constant(lo / (1.0 - gamma))?;
        let prime = model.prime_map();
        let mut trigger = gc_trigger(model);
        for _ in 0..PURE_ITERATIONS {
            if clock.interrupted().is_some() || model.mgr.work() - started > budget {
                break;
            }
            let st = model.mgr.stats();
            if st.nodes + st.leaves > trigger {
                model.gc(&mut (&mut out, &mut v, &mut r, &mut ir_sum, &mut *extra))?;
                trigger = gc_trigger(model);
            }
            let vp = model.mgr.rename(v, &prime)?;
            let e = crate::solve::backup::regress(model, a, vp)?;
            let e = model.mgr.scale(e, gamma)?;
            let nv = model.mgr.plus(r, e)?;
            let d = model.mgr.minus(nv, v)?;
            let change = model
                .mgr
                .leaf_max(d)?
                .abs()
                .max(model.mgr.leaf_min(d)?.abs());
            v = nv;
            if change <= tol {
                break;
            }
        }
        out.push(Vector {
            alpha: v,
            action: a,
            ir: ir_choice.clone(),
            strategy: None,
        });
    }
    // Drop pointwise-dominated vectors (keeping one of each set that action
    // constraints require, see `compliance`).
    let mut keep = vec![true; out.len()];
    for i in 0..out.len() {
        for j in 0..out.len() {
            if i != j && keep[j] && keep[i] {
                let d = model.mgr.minus(out[i].alpha, out[j].alpha)?;
                if model.mgr.leaf_max(d)? <= 0.0 && (out[i].alpha != out[j].alpha || i > j) {
                    keep[i] = false;
                }
            }
        }
    }
    let mut kept: Vec<Vector> = out
        .iter()
        .zip(&keep)
        .filter(|(_, k)| **k)
        .map(|(v, _)| v.clone())
        .collect();
    if let Some(c) = model.constraints.clone() {
        for s in uncovered(&c, &kept) {
            if let Some(v) = out.iter().find(|v| s.contains(&v.action)) {
                kept.push(v.clone());
            }
        }
    }
    Ok(kept)
}

/// The evaluation of [`pure_strategies`] for action `a` (reward `r`, start
/// value `start`) on dense tables over the states, when a sweep fits
/// ([`add::DENSE_TABLE_LIMIT`]) and the states are at most [`TABLE_ENTRIES`];
/// the same iteration, stopped by the same rules (`budget` counts the dense
/// table entries written, [`add::Manager::run_dense`]).
#[allow(clippy::too_many_arguments)]
pub(super) fn pure_strategy_dense(
    model: &mut Model,
    a: usize,
    r: Add,
    start: f64,
    gamma: f64,
    tol: f64,
    clock: &Clock,
    budget: u64,
) -> AddResult<Option<Add>> {
    if model.state_count() > TABLE_ENTRIES {
        return Ok(None);
    }
    let (cur, next) = (model.current_vars(), model.next_vars());
    let Some(e) = compile_regression(model, a, &next, &[], &cur)? else {
        return Ok(None);
    };
    let rt = model.mgr.to_dense(r, &cur)?;
    let mut v = vec![start; rt.len()];
    let started = model.mgr.work();
    for _ in 0..PURE_ITERATIONS {
        if clock.interrupted().is_some() || model.mgr.work() - started > budget {
            break;
        }
        let ev = model.mgr.run_dense(&e, &v)?;
        let mut change = 0.0f64;
        for ((x, &rx), ex) in v.iter_mut().zip(&rt).zip(ev) {
            let nx = rx + gamma * ex;
            change = change.max((nx - *x).abs());
            *x = nx;
        }
        if change <= tol {
            break;
        }
    }
    Ok(Some(model.mgr.from_dense(&cur, &v)?))
}

/// The value of always doing the action of `act` with reward `r`, by at most
/// [`PURE_ITERATIONS`] sweeps of its sparse transitions from the constant lower
/// bound `start` (each sweep keeps a lower bound), until a sweep changes no
/// state by more than `tol` or the solve is stopped.
fn pure_strategy_sparse(
    model: &mut Model,
    act: &ActionTables,
    r: Add,
    start: f64,
    (gamma, tol): (f64, f64),
    clock: &Clock,
) -> AddResult<Add> {
    let cur = model.current_vars();
    let rt = model.mgr.to_dense(r, &cur)?;
    let mut v = vec![start; rt.len()];
    let mut nv = v.clone();
    for _ in 0..PURE_ITERATIONS {
        if clock.interrupted().is_some() {
            break;
        }
        let mut change = 0.0f64;
        for (s, (x, &rx)) in nv.iter_mut().zip(&rt).enumerate() {
            let e: f64 = act.next[s].iter().map(|&(s2, p)| p * v[s2 as usize]).sum();
            *x = rx + gamma * e;
            change = change.max((*x - v[s]).abs());
        }
        std::mem::swap(&mut v, &mut nv);
        if change <= tol {
            break;
        }
    }
    model.mgr.from_dense(&cur, &v)
}

/// One constant vector per action: `min_s R_a(s) / (1 - gamma)`, a lower bound
/// on the value of always doing `a` with the IR values of best worst case.
pub(super) fn constant_bounds(model: &mut Model, gamma: f64) -> AddResult<Vec<Vector>> {
    let (ir, _, ir_min) = worst_case_ir(model)?;
    let mut out = Vec::with_capacity(model.actions.len());
    let global_lo = match model.constraints {
        Some(_) => lowest_reward(model, None)? + ir_min,
        None => f64::NEG_INFINITY,
    };
    for a in 0..model.actions.len() {
        let lo = if repeatable(model, a) {
            model.mgr.leaf_min(model.actions[a].reward)? + ir_min
        } else {
            global_lo
        };
        let alpha = model.mgr.constant(lo / (1.0 - gamma))?;
        out.push(Vector {
            alpha,
            action: a,
            ir: ir.clone(),
            strategy: None,
        });
    }
    Ok(out)
}

/// Whether "always do `a`" complies with the model's action constraints.
fn repeatable(model: &Model, a: usize) -> bool {
    model.constraints.as_ref().is_none_or(|c| c.repeatable[a])
}

/// The smallest reward of any action at any state (plus `extra`, the IR rewards
/// of best worst case, when given).
fn lowest_reward(model: &mut Model, extra: Option<Add>) -> AddResult<f64> {
    let mut lo = f64::INFINITY;
    for a in 0..model.actions.len() {
        let mut r = model.actions[a].reward;
        if let Some(s) = extra {
            r = model.mgr.plus(r, s)?;
        }
        lo = lo.min(model.mgr.leaf_min(r)?);
    }
    Ok(lo)
}

/// The myopic set: each action's immediate reward as its vector.
pub(super) fn myopic_set(model: &Model) -> Vec<Vector> {
    (0..model.actions.len())
        .map(|a| Vector {
            alpha: model.actions[a].reward,
            action: a,
            ir: vec![0; model.ir_factors.len()],
            strategy: None,
        })
        .collect()
}
