//! The point backup at a belief: every action's Q-value with its best
//! observation strategy (pruned by upper bounds), then the new vector of the
//! best action, built exactly. The predictive variant estimates each action's
//! Q-value on its strategy tree ([`super::predictive`]) and builds the best
//! action's vector exactly from its tree.

use std::time::Instant;

use add::{Add, AddResult};

use super::context::Ctx;
use super::ir::best_ir;
use super::predictive::{NearValues, Tree};
use super::profile::{timed, TIMERS};
use super::projections::{project, Projections};
use super::strategy::{exact_strategy, JointSupport};
use super::table_backup;
use crate::model::Model;
use crate::solve::factored::FactoredBelief;
use crate::vectors::{envelope, Vector};

/// An action of a backup, with an upper bound on its Q-value at the point.
pub(super) struct Candidate {
    pub(super) action: usize,
    pub(super) bound: f64,
    /// `E_b[R_a]` plus the IR values.
    pub(super) reward: f64,
    /// Predicted next-state marginals (predictive strategies only).
    pub(super) predicted: Option<Vec<Vec<f64>>>,
}

/// Prepares backups against `set`: the range of its values (`ctx.span`, for the
/// predictive tree's cutoff) and the lookahead bounds (`ctx.lookahead`). With `U = max_k alpha_k`
/// (pointwise), `max_k E_{b^{a,o}}[alpha_k] <= E_{b^{a,o}}[U]`, so summing over
/// observations `Q(b, a) <= E_b[R_a] + gamma * E_b[sum_{s',o} T_a O_a U]`: exact
/// strategies store that function per action. Predictive ones store `U`, whose
/// expectation at the predicted marginals bounds the tree's estimate (exactly
/// when each observation function depends on one next-state variable; with
/// wider supports the tree's product-of-marginals posteriors can exceed it a
/// little, which at worst costs a better action, never a wrong vector).
pub(super) fn prepare_backups(
    model: &mut Model,
    ctx: &mut Ctx,
    set: &[Vector],
    proj: &mut Projections,
) -> AddResult<()> {
    ctx.lookahead = add::FlatSet::default();
    ctx.flat = add::FlatSet::default();
    ctx.span = value_span(model, set)?;
    if set.is_empty() {
        return Ok(());
    }
    // The balanced envelope: on IPPC recon_3 (60 s) 13 steps were solved
    // instead of 11 with a chain of maxima (the same diagram).
    let alphas: Vec<Add> = set.iter().map(|v| v.alpha).collect();
    let u = envelope(&mut model.mgr, &alphas)?.expect("a non-empty set");
    if ctx.predictive {
        ctx.lookahead = model.mgr.flatten(&[u])?.with_dependents();
        ctx.flat = model.mgr.flatten(&alphas)?.with_dependents();
        return Ok(());
    }
    if ctx.tabled {
        let bounds = table_backup::lookahead_bounds(model, ctx, (set, &mut proj.dense))?;
        ctx.lookahead = model.mgr.flatten(&bounds)?;
        return Ok(());
    }
    let mut bounds = Vec::with_capacity(model.actions.len());
    for a in 0..model.actions.len() {
        if ctx.state_table {
            if let Some(t) = proj.project_table(model, a, u)? {
                let j = ctx.obs_table;
                let sums: Vec<f64> = t.chunks_exact(j).map(|row| row.iter().sum()).collect();
                bounds.push(model.mgr.from_dense(&ctx.cur, &sums)?);
                continue;
            }
        }
        let g = project(model, a, u)?;
        bounds.push(model.mgr.sum_out(g, &ctx.obs)?);
    }
    ctx.lookahead = model.mgr.flatten(&bounds)?;
    Ok(())
}

/// The point backup at `b` against the vector set `set` (with projections
/// `proj`): the new vector and its (estimated) value at `b`. With exact
/// strategies the value is exact, and the vector is not built (`None`) when its
/// value cannot exceed `wanted` (the caller would discard it).
pub(super) fn backup(
    model: &mut Model,
    ctx: &Ctx,
    b: &FactoredBelief,
    set: &[Vector],
    proj: &mut Projections,
    wanted: Option<f64>,
) -> AddResult<(Option<Vector>, f64)> {
    backup_among(model, ctx, b, set, proj, wanted, None)
}

/// [`backup`] among the actions of `only` (all when `None`).
pub(super) fn backup_among(
    model: &mut Model,
    ctx: &Ctx,
    b: &FactoredBelief,
    set: &[Vector],
    proj: &mut Projections,
    wanted: Option<f64>,
    only: Option<&[usize]>,
) -> AddResult<(Option<Vector>, f64)> {
    let (ir_choice, ir_value, ir_diagram) = best_ir(model, b)?;
    let mut best: Option<(f64, usize, Add)> = None;
    // Actions in decreasing order of an upper bound on their Q-value (the QMDP
    // bound and the lookahead bound, whichever is lower); an action whose bound
    // is below the best Q-value found cannot win and is skipped.
    let na = model.actions.len();
    let fixed = ctx.fixed.expectations(b.weights())?;
    let look = if ctx.predictive || ctx.lookahead.is_empty() {
        Vec::new()
    } else {
        ctx.lookahead.expectations(b.weights())?
    };
    let mut order: Vec<Candidate> = Vec::with_capacity(na);
    // The actions' predictions differ from one another only where the
    // actions act: the lookahead bound is evaluated from the first one's.
    let mut near = NearValues::default();
    for a in 0..na {
        if only.is_some_and(|l| !l.contains(&a)) {
            continue;
        }
        let reward = fixed[a] + ir_value;
        let mut ub = match fixed.get(na + a) {
            Some(&q) => q + ir_value,
            None => f64::INFINITY,
        };
        let predicted = match &ctx.predictor {
            Some(p) => {
                let m = p.predict(a, b)?;
                if !ctx.lookahead.is_empty() {
                    let u = near
                        .best(model, &ctx.lookahead, &m)?
                        .map_or(f64::INFINITY, |x| x.1);
                    ub = ub.min(reward + ctx.gamma * u);
                }
                Some(m)
            }
            None => {
                if let Some(&l) = look.get(a) {
                    ub = ub.min(reward + ctx.gamma * l);
                }
                None
            }
        };
        order.push(Candidate {
            action: a,
            bound: ub,
            reward,
            predicted,
        });
    }
    order.sort_by(|x, y| y.bound.total_cmp(&x.bound));
    if ctx.predictive {
        let (v, q) = predictive_backup(model, ctx, (set, proj), order, (ir_choice, ir_diagram))?;
        return Ok((Some(v), q));
    }
    // An action whose bound is below `wanted` cannot give a vector the caller
    // keeps either (so when no action reaches it, nothing is built).
    let floor = wanted.map_or(f64::NEG_INFINITY, |w| w - 1e-9 * w.abs().max(1.0));
    // `b`'s nonzero joint probabilities, for tabled projections (once per backup).
    let mut joint = JointSupport::default();
    for c in order {
        let (a, ub) = (c.action, c.bound);
        let bar = match &best {
            Some((bq, _, _)) => floor.max(*bq - 1e-9 * bq.abs().max(1.0)),
            None => floor,
        };
        if ub < bar {
            TIMERS.with(|x| x.borrow_mut().pruned += 1);
            continue;
        }
        let mut q = c.reward;
        let sigma = if set.is_empty() {
            model.mgr.zero()
        } else {
            let (sum, sigma) = exact_strategy(model, ctx, a, set, proj, b, &mut joint)?;
            q += ctx.gamma * sum;
            sigma
        };
        if best
            .as_ref()
            .is_none_or(|(bq, ba, _)| q > *bq || (q == *bq && a < *ba))
        {
            best = Some((q, a, sigma));
        }
    }
    let Some((q, a, sigma)) = best else {
        return Ok((None, f64::NEG_INFINITY));
    };
    // E_b[alpha] = q (merging leaves only lowers it), up to rounding.
    if wanted.is_some_and(|w| q < w - 1e-9 * q.abs().max(1.0)) {
        return Ok((None, q));
    }
    // alpha = R_a + IR + gamma * sum_o sum_k [sigma(o) = k] g_ak(s, o)
    let t_new = Instant::now();
    TIMERS.with(|x| x.borrow_mut().backups += 1);
    if ctx.tabled && !set.is_empty() {
        let dense = (set, &mut proj.dense);
        let t = table_backup::vector_table(model, ctx, a, dense, sigma, ir_diagram)?;
        let alpha = model.mgr.from_dense(&ctx.cur, &t)?;
        let v = merged_vector(model, ctx, a, alpha, ir_choice, sigma)?;
        TIMERS.with(|x| x.borrow_mut().new_vectors += t_new.elapsed().as_secs_f64());
        return Ok((Some(v), q));
    }
    if ctx.state_table {
        let choice: Vec<usize> = (model.mgr.to_dense(sigma, &ctx.obs)?.iter())
            .map(|&k| k as usize)
            .collect();
        let future = proj.future_from_matrix(model, a, set, &choice)?;
        // The sums of `finish_vector`, in its order, on the tables.
        let mut t = model.mgr.to_dense(model.actions[a].reward, &ctx.cur)?;
        for (x, f) in t.iter_mut().zip(&future) {
            *x += ctx.gamma * f;
        }
        if let Some(d) = ir_diagram {
            for (x, y) in t.iter_mut().zip(model.mgr.to_dense(d, &ctx.cur)?) {
                *x += y;
            }
        }
        let alpha = model.mgr.from_dense(&ctx.cur, &t)?;
        let v = merged_vector(model, ctx, a, alpha, ir_choice, sigma)?;
        TIMERS.with(|x| x.borrow_mut().new_vectors += t_new.elapsed().as_secs_f64());
        return Ok((Some(v), q));
    }
    let future = {
        let mut acc = model.mgr.zero();
        let used = model.mgr.leaf_values(sigma)?;
        for k in used {
            let k = k as usize;
            let g = proj.get(model, a, set[k].alpha)?;
            let m = &mut model.mgr;
            let ind = m.unary(add::UnaryOp::Equal(k as f64), sigma)?;
            let t = m.times(ind, g)?;
            acc = m.plus(acc, t)?;
        }
        model.mgr.sum_out(acc, &ctx.obs)?
    };
    let v = finish_vector(model, ctx, a, future, ir_choice, ir_diagram, sigma)?;
    TIMERS.with(|x| x.borrow_mut().new_vectors += t_new.elapsed().as_secs_f64());
    Ok((Some(v), q))
}

/// `R_a + IR + gamma * future`, leaves merged, as a vector with strategy `sigma`.
pub(super) fn finish_vector(
    model: &mut Model,
    ctx: &Ctx,
    a: usize,
    future: Add,
    ir_choice: Vec<usize>,
    ir_diagram: Option<Add>,
    sigma: Add,
) -> AddResult<Vector> {
    let m = &mut model.mgr;
    let future = m.scale(future, ctx.gamma)?;
    let mut alpha = m.plus(model.actions[a].reward, future)?;
    if let Some(d) = ir_diagram {
        alpha = model.mgr.plus(alpha, d)?;
    }
    merged_vector(model, ctx, a, alpha, ir_choice, sigma)
}

/// `alpha` with its leaves merged (rounding down), as a vector with strategy `sigma`.
pub(super) fn merged_vector(
    model: &mut Model,
    ctx: &Ctx,
    a: usize,
    mut alpha: Add,
    ir_choice: Vec<usize>,
    sigma: Add,
) -> AddResult<Vector> {
    if ctx.merge_eps > 0.0 {
        alpha = model.mgr.approximate_down(alpha, ctx.merge_eps)?.0;
    }
    let strategy = if ctx.obs.is_empty() {
        None
    } else {
        Some(sigma)
    };
    Ok(Vector {
        alpha,
        action: a,
        ir: ir_choice,
        strategy,
    })
}

/// Range of the values of `set`'s vectors (for the predictive tree's cutoff).
pub(super) fn value_span(model: &mut Model, set: &[Vector]) -> AddResult<f64> {
    let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
    for v in set {
        let (l, h) = model.mgr.leaf_range(v.alpha)?;
        lo = lo.min(l);
        hi = hi.max(h);
    }
    Ok(if hi >= lo { hi - lo } else { 0.0 })
}

/// Splits of a predictive observation tree, at most (measured on IPPC sysadmin_1,
/// discount 0.95, 10 iterations, 50 points: V(b0) 105.6 / 107.0 / 106.3 / 107.0
/// with 8 / 16 / 32 / 48 splits, the strategy search taking 3.4 / 6.1 / 8.4 /
/// 9.9 s).
const PREDICTIVE_BUDGET: usize = 16;

/// The predictive strategy tree of `action` at `b` against `set`.
pub(super) fn predictive_tree(
    model: &mut Model,
    ctx: &Ctx,
    predicted: Vec<Vec<f64>>,
    flat: &add::FlatSet,
    action: usize,
    span: f64,
) -> AddResult<Tree> {
    timed(
        |t| &mut t.strategy,
        || {
            Tree::grow(
                model,
                action,
                predicted,
                flat,
                span,
                ctx.min_gain,
                PREDICTIVE_BUDGET,
            )
        },
    )
}

/// [`backup`] with predictive strategies: each action's tree estimates its
/// Q-value; the best action's vector is built exactly from its tree.
pub(super) fn predictive_backup(
    model: &mut Model,
    ctx: &Ctx,
    (set, proj): (&[Vector], &mut Projections),
    order: Vec<Candidate>,
    (ir_choice, ir_diagram): (Vec<usize>, Option<Add>),
) -> AddResult<(Vector, f64)> {
    let span = ctx.span;
    let mut best: Option<(f64, usize, Tree)> = None;
    for c in order {
        let (a, ub) = (c.action, c.bound);
        if let Some((bq, _, _)) = &best {
            if ub < *bq - 1e-9 * bq.abs().max(1.0) {
                TIMERS.with(|x| x.borrow_mut().pruned += 1);
                continue;
            }
        }
        let mut q = c.reward;
        let tree = if set.is_empty() {
            None
        } else {
            let m = c.predicted.expect("predicted marginals");
            let t = predictive_tree(model, ctx, m, &ctx.flat, a, span)?;
            q += ctx.gamma * t.future_value();
            Some(t)
        };
        if best
            .as_ref()
            .is_none_or(|(bq, ba, _)| q > *bq || (q == *bq && a < *ba))
        {
            match tree {
                Some(t) => best = Some((q, a, t)),
                None => {
                    // No vectors to continue with: the immediate reward.
                    let zero = model.mgr.zero();
                    let v = finish_vector(model, ctx, a, zero, ir_choice, ir_diagram, zero)?;
                    return Ok((v, q));
                }
            }
        }
    }
    let (q, a, tree) = best.expect("at least one action");
    let t_new = Instant::now();
    let key = (a, ir_choice.clone(), tree.skeleton());
    if let Some(v) = proj.reused(set, &key, ir_diagram) {
        return Ok((v, q));
    }
    TIMERS.with(|x| x.borrow_mut().backups += 1);
    let alphas: Vec<Add> = set.iter().map(|v| v.alpha).collect();
    let sigma = tree.strategy(model)?;
    let h = tree.observed_value(model, a, &alphas)?;
    let next = model.next_vars();
    let cpts = model.actions[a].cpts.clone();
    let future = timed(
        |t| &mut t.projections,
        || crate::model::sum_over_next(&mut model.mgr, &[h], &cpts, &next),
    )?;
    let v = finish_vector(model, ctx, a, future, ir_choice, ir_diagram, sigma)?;
    proj.keep(key, ir_diagram, &v);
    TIMERS.with(|x| x.borrow_mut().new_vectors += t_new.elapsed().as_secs_f64());
    Ok((v, q))
}
