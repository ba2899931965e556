//! One Perseus iteration: back up points in random order until every point is
//! improved, keeping `V_{n+1}(b) >= V_n(b)` at each; garbage collection inside
//! it; back-projections on worker threads.

use std::time::Instant;

use add::{AddResult, Roots};
use rand::rngs::StdRng;
use rand::Rng;

use super::compliance::keep_coverage;
use super::context::Ctx;
use super::point_backup::{backup_among, prepare_backups};
use super::point_values::PointValues;
use super::profile::{timed, TIMERS};
use super::projections::Projections;
use super::projectors::{project_on_workers, Projectors};
use crate::model::Model;
use crate::solve::factored::FactoredBelief;
use crate::solve::Clock;
use crate::vectors::Vector;

/// The solver state a collection inside an iteration must keep.
pub(super) struct IterationRoots<'a> {
    set: &'a mut Vec<Vector>,
    new_set: &'a mut Vec<Vector>,
    proj: &'a mut Projections,
    pv: &'a mut PointValues,
    extra: &'a mut dyn Roots,
}

impl IterationRoots<'_> {
    /// [`collect`](Self::collect) when the store has passed `trigger` (nodes
    /// plus leaves), then moves the trigger to [`gc_trigger`].
    pub(super) fn collect_if_due(
        &mut self,
        model: &mut Model,
        trigger: &mut usize,
    ) -> AddResult<()> {
        let st = model.mgr.stats();
        if st.nodes + st.leaves > *trigger {
            self.collect(model)?;
            *trigger = gc_trigger(model);
        }
        Ok(())
    }

    /// Collects garbage, keeping every diagram these roots hold; projections
    /// and point values are kept for the vectors of `set` (and point values for
    /// those of `new_set`) only.
    pub(super) fn collect(&mut self, model: &mut Model) -> AddResult<()> {
        self.proj.retain(self.set);
        self.pv.retain(self.set, self.new_set);
        timed(
            |t| &mut t.gc,
            || {
                model.gc(&mut (
                    &mut *self.set,
                    &mut *self.new_set,
                    &mut *self.proj,
                    &mut *self.pv,
                    &mut *self.extra,
                ))
            },
        )?;
        self.proj.retain(self.set);
        self.pv.retain(self.set, self.new_set);
        Ok(())
    }
}

/// One Perseus iteration over `points` against `set`. Returns the new set and
/// the largest improvement at a point.
#[allow(clippy::too_many_arguments)]
pub(super) fn perseus_iteration(
    model: &mut Model,
    ctx: &mut Ctx,
    points: &[FactoredBelief],
    set: &mut Vec<Vector>,
    rng: &mut StdRng,
    proj: &mut Projections,
    (clock, projectors): (&Clock, Option<&Projectors>),
    pv: &mut PointValues,
    extra: &mut dyn Roots,
) -> AddResult<Option<(Vec<Vector>, f64)>> {
    let mut old = Vec::with_capacity(points.len());
    let t_eval = Instant::now();
    for i in 0..points.len() {
        old.push(pv.best(model, points, set, i)?);
    }
    TIMERS.with(|x| x.borrow_mut().evaluation += t_eval.elapsed().as_secs_f64());
    prepare_backups(model, ctx, set, proj)?;
    let mut new_set: Vec<Vector> = Vec::new();
    let mut trigger = gc_trigger(model);
    // Every vector of the set is back-projected through every action up front
    // (backups would ask for all of them anyway; measured: the QMDP bound skips
    // almost no action), so that garbage can be collected between projections.
    let eager = if ctx.predictive || ctx.tabled {
        0
    } else {
        set.len()
    };
    proj.project_batches(model, &set[..eager])?;
    if let Some(p) = projectors {
        project_on_workers(model, p, &set[..eager], proj)?;
    }
    for k in 0..eager {
        for a in 0..model.actions.len() {
            proj.position(model, a, set[k].alpha)?;
            IterationRoots {
                set: &mut *set,
                new_set: &mut new_set,
                proj: &mut *proj,
                pv: &mut *pv,
                extra: &mut *extra,
            }
            .collect_if_due(model, &mut trigger)?;
        }
    }
    let mut pass = Pass {
        points,
        set,
        rng,
        proj,
        clock,
        pv,
        extra,
        new_set: &mut new_set,
        trigger: &mut trigger,
    };
    let Some(mut imp) = pass.improve(model, ctx, &old, None)? else {
        return Ok(None);
    };
    // Action constraints (CC-Perseus): the best value among the vectors of each
    // restricted set of allowed actions gets its own Perseus pass, so that the
    // successors a constraint forces improve too (see `compliance`).
    if let Some(c) = model.constraints.clone() {
        for only in &c.required {
            let mut old_s = Vec::with_capacity(points.len());
            for i in 0..points.len() {
                old_s.push(pass.pv.best_among(model, points, pass.set, i, only)?);
            }
            match pass.improve(model, ctx, &old_s, Some(only))? {
                Some(x) => imp = imp.max(x),
                None => return Ok(None),
            }
        }
    }
    // Every restricted successor set keeps a vector (a fallback: the passes
    // above keep one wherever it is best).
    keep_coverage(model, points, pv, set, &mut new_set)?;
    Ok(Some((new_set, imp.max(0.0))))
}

/// What a Perseus pass works on.
struct Pass<'p, 'r> {
    points: &'p [FactoredBelief],
    set: &'p mut Vec<Vector>,
    rng: &'p mut StdRng,
    proj: &'p mut Projections,
    clock: &'p Clock,
    pv: &'p mut PointValues,
    extra: &'p mut (dyn Roots + 'r),
    new_set: &'p mut Vec<Vector>,
    trigger: &'p mut usize,
}

impl Pass<'_, '_> {
    /// Backs up points in random order (among the actions of `only`, all when
    /// `None`) until the best value among `new_set`'s vectors of those actions
    /// reaches `old` (the same for `set`) at every point; the largest
    /// improvement at a point, or `None` when interrupted.
    fn improve(
        &mut self,
        model: &mut Model,
        ctx: &Ctx,
        old: &[(usize, f64)],
        only: Option<&[usize]>,
    ) -> AddResult<Option<f64>> {
        let points = self.points;
        let counts = |v: &Vector| only.is_none_or(|s| s.contains(&v.action));
        // cur[i]: value of point i under new_set (its vectors of `only`).
        let mut cur = vec![f64::NEG_INFINITY; points.len()];
        for v in self.new_set.iter().filter(|v| counts(v)) {
            let values = self.pv.of(model, points, v.alpha)?;
            for (c, &x) in cur.iter_mut().zip(values) {
                *c = c.max(x);
            }
        }
        let slack = 1e-12;
        let mut todo: Vec<usize> = (0..points.len())
            .filter(|&j| cur[j] < old[j].1 - slack)
            .collect();
        while !todo.is_empty() {
            if self.clock.interrupted().is_some() {
                // Discard the unfinished iteration: the previous set stays in force.
                return Ok(None);
            }
            // Backups leave much garbage (intermediate products of projections); a
            // store that stays near its live size is several times faster to work in
            // (its tables stay in the processor's caches).
            IterationRoots {
                set: &mut *self.set,
                new_set: &mut *self.new_set,
                proj: &mut *self.proj,
                pv: &mut *self.pv,
                extra: &mut *self.extra,
            }
            .collect_if_due(model, self.trigger)?;
            let pick = self.rng.gen_range(0..todo.len());
            let i = todo[pick];
            // A new vector must improve the point by more than `min_gain`; otherwise
            // the old best vector (whose back-projections are already computed) is
            // kept. Either way V_{n+1}(b) >= V_n(b).
            let wanted = old[i].1 + ctx.min_gain;
            let (v, _q) = backup_among(
                model,
                ctx,
                &points[i],
                self.set,
                self.proj,
                Some(wanted),
                only,
            )?;
            let v = match v {
                Some(v) if points[i].expect(model, v.alpha)? > wanted => Some(v),
                _ => None,
            };
            let chosen = match v {
                Some(v) => v,
                None => {
                    TIMERS.with(|x| x.borrow_mut().rejected += 1);
                    self.set[old[i].0].clone()
                }
            };
            if !self
                .new_set
                .iter()
                .any(|x| x.alpha == chosen.alpha && x.action == chosen.action)
            {
                if self.new_set.len() >= ctx.opts.max_vectors {
                    // Full: keep the point's old best vector only if it is needed.
                    if cur[i] < old[i].1 - slack {
                        self.new_set.push(self.set[old[i].0].clone());
                    }
                } else {
                    self.new_set.push(chosen);
                }
            }
            let last = self.new_set.len() - 1;
            if counts(&self.new_set[last]) {
                let added = self.new_set[last].alpha;
                let values = self.pv.of(model, points, added)?;
                for &j in &todo {
                    if values[j] > cur[j] {
                        cur[j] = values[j];
                    }
                }
            }
            todo.retain(|&j| cur[j] < old[j].1 - slack);
            if cur[i] < old[i].1 - slack {
                // Cannot happen (the chosen vector covers point i), but never loop.
                todo.retain(|&j| j != i);
            }
        }
        let imp = (0..points.len())
            .filter(|&i| old[i].1 > f64::NEG_INFINITY)
            .map(|i| cur[i] - old[i].1)
            .fold(f64::NEG_INFINITY, f64::max);
        Ok(Some(imp))
    }
}

/// Store size (nodes and leaves) past which `perseus_iteration` collects garbage:
/// twice the live size plus a fixed slack (so a collection, whose cost is about
/// the live size, is paid for by at least as much work).
pub(super) fn gc_trigger(model: &Model) -> usize {
    let st = model.mgr.stats();
    2 * (st.nodes + st.leaves) + GC_SLACK
}

/// Fixed part of [`gc_trigger`].
pub(super) const GC_SLACK: usize = 150_000;
