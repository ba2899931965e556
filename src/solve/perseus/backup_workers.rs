//! Point backups on worker threads (`--threads`), for finite horizons. Every
//! point of a step is backed up against the same set, independently of the
//! others, so the points are dealt out (point `k` to thread `k mod t`); each
//! worker backs up its share on a replica of the model, and the solver's thread
//! imports the new vectors and hands them back in the points' order. A
//! diagram's function does not depend on the manager that built it (leaves
//! are compared by their bits), so the vectors are those one thread would
//! build, and the step's set is the same for any number of threads.

use std::sync::Arc;
use std::thread::Scope;

use add::{AddError, AddResult, AddTable};

use super::context::{BackupParts, Ctx};
use super::options::PerseusOptions;
use super::point_backup::backup_among;
use super::projections::Projections;
use crate::model::Model;
use crate::solve::factored::FactoredBelief;
use crate::solve::workers::Pool;
use crate::solve::Clock;
use crate::vectors::Vector;

thread_local! {
    static SHARED: std::cell::Cell<u64> = const { std::cell::Cell::new(0) };
}

/// How many steps (of finite-horizon solves run on this thread) have been
/// shared with worker threads (`--threads`): for tests and diagnostics, since
/// a step's set is the same either way.
pub fn shared_steps() -> u64 {
    SHARED.with(std::cell::Cell::get)
}

/// Worker threads that back up belief points against a vector set.
pub(super) struct BackupWorkers {
    pool: Pool<Job, Reply>,
    /// The solve's options, for the workers' contexts (backups read none of
    /// them; a context holds them).
    opts: Arc<PerseusOptions>,
}

/// What a worker is asked for: its share of a step's dense back-projections
/// (tabled projections), or of its backups.
enum Job {
    /// The action matrices ([`Projections::action_matrix`]) of the set (its
    /// diagrams) for the actions given, `j` joint observations.
    Tables(Arc<AddTable>, Vec<usize>, usize),
    Backups(BackupJob),
}

/// A worker's answer to a [`Job`]: per action asked for, the set's action
/// matrix ([`Projections::action_matrix`]).
enum Reply {
    Tables(Vec<Vec<f64>>),
    Backups(Answer),
}

/// A worker's share of a step: the set (its vectors' diagrams in `set`, and
/// per vector its action and IR choices), the context, and the points.
struct BackupJob {
    set: Arc<AddTable>,
    meta: Arc<Vec<(usize, Vec<usize>)>>,
    parts: Arc<BackupParts>,
    opts: Arc<PerseusOptions>,
    points: Vec<FactoredBelief>,
    passes: Vec<Option<Vec<usize>>>,
    /// The action matrices of the set, when projections are tabled: a
    /// worker does not project again.
    tables: Option<Arc<Vec<Arc<Vec<f64>>>>>,
    /// The solve's limits, checked before each point (backups that build few
    /// nodes seldom meet the manager's own checks).
    clock: Clock,
}

/// A worker's backups: per pass, per point the new vector's action, IR
/// choices and whether it has a strategy (`None`: no vector), and the value;
/// the vectors' diagrams (alpha, then the strategy when there is one) in
/// `table`.
struct Answer {
    table: AddTable,
    results: Vec<Vec<Built>>,
}

/// A backup's vector without its diagrams (see [`Answer`]), and its value.
type Built = (Option<(usize, Vec<usize>, bool)>, f64);

/// Backups per pass, per point: the vector (if any) and its value.
type ByPass = Vec<Vec<(Option<Vector>, f64)>>;

impl BackupWorkers {
    /// Starts `threads - 1` workers in `scope` (the solver's thread takes a
    /// share too).
    pub(super) fn start<'scope>(
        scope: &'scope Scope<'scope, '_>,
        model: &mut Model,
        threads: usize,
        clock: &Clock,
        opts: &PerseusOptions,
    ) -> AddResult<BackupWorkers> {
        let pool = Pool::start(scope, model, threads.max(1) - 1, clock, answer)?;
        let opts = Arc::new(PerseusOptions {
            resume: None,
            ..opts.clone()
        });
        Ok(BackupWorkers { pool, opts })
    }

    /// How many threads take a share of a step (this one and the workers).
    pub(super) fn threads(&self) -> usize {
        self.pool.len() + 1
    }

    /// The backups of every point of `points` against `set`, one pass per
    /// element of `passes` (among the actions it lists; all when `None`), as
    /// [`backup_among`] (without a wanted value) gives them: per pass, in the
    /// points' order. The first error (this thread's share first, then the
    /// workers' in order) is returned, after every worker has answered.
    pub(super) fn backups(
        &self,
        model: &mut Model,
        ctx: &Ctx,
        (points, clock): (&[FactoredBelief], &Clock),
        set: &[Vector],
        proj: &mut Projections,
        passes: &[Option<&[usize]>],
    ) -> AddResult<ByPass> {
        let t = self.pool.len() + 1;
        let alphas: Vec<add::Add> = set.iter().map(|v| v.alpha).collect();
        let table = Arc::new(model.mgr.export(&alphas)?);
        let meta = Arc::new(set.iter().map(|v| (v.action, v.ir.clone())).collect());
        let parts = Arc::new(ctx.backup_parts());
        let tables = match ctx.state_table && !ctx.predictive {
            true => Some(Arc::new(self.tables(
                model,
                (proj, ctx.obs_table),
                set,
                &table,
            )?)),
            false => None,
        };
        let jobs = (1..t).map(|w| {
            Job::Backups(BackupJob {
                set: Arc::clone(&table),
                meta: Arc::clone(&meta),
                parts: Arc::clone(&parts),
                opts: Arc::clone(&self.opts),
                points: points.iter().skip(w).step_by(t).cloned().collect(),
                passes: passes.iter().map(|p| p.map(<[usize]>::to_vec)).collect(),
                tables: tables.clone(),
                clock: clock.clone(),
            })
        });
        self.pool.send(jobs)?;
        let own: AddResult<ByPass> = passes
            .iter()
            .map(|&only| {
                points
                    .iter()
                    .step_by(t)
                    .map(|b| {
                        if clock.interrupted().is_some() {
                            return Err(AddError::Interrupted);
                        }
                        backup_among(model, ctx, b, set, proj, None, only)
                    })
                    .collect()
            })
            .collect();
        let answers = self.pool.receive();
        let own = own?;
        let mut shares = vec![own];
        for answer in answers {
            match answer? {
                Reply::Backups(a) => shares.push(imported(model, a)?),
                Reply::Tables(_) => unreachable!("backups were asked for"),
            }
        }
        // Point k is share k mod t's (k div t)-th.
        let mut out = Vec::with_capacity(passes.len());
        for p in 0..passes.len() {
            let mut of_pass: Vec<_> = shares.iter_mut().map(|s| s[p].drain(..)).collect();
            let mut r = Vec::with_capacity(points.len());
            for k in 0..points.len() {
                r.push(of_pass[k % t].next().expect("a backup for every point"));
            }
            out.push(r);
        }
        SHARED.with(|c| c.set(c.get() + 1));
        Ok(out)
    }

    /// The action matrices ([`Projections::action_matrix`]) of `set` (its
    /// diagrams in `table`), per action: action `a`'s is computed by thread
    /// `a mod t` (this one first), and `proj` keeps them all.
    fn tables(
        &self,
        model: &mut Model,
        (proj, j): (&mut Projections, usize),
        set: &[Vector],
        table: &Arc<AddTable>,
    ) -> AddResult<Vec<Arc<Vec<f64>>>> {
        let t = self.pool.len() + 1;
        let na = model.actions.len();
        let share = |w: usize| (w..na).step_by(t).collect::<Vec<usize>>();
        self.pool
            .send((1..t).map(|w| Job::Tables(Arc::clone(table), share(w), j)))?;
        let own: AddResult<Vec<Arc<Vec<f64>>>> = share(0)
            .into_iter()
            .map(|a| proj.shared_matrix(model, a, set, j))
            .collect();
        let answers = self.pool.receive();
        let mut out = vec![None; na];
        for (a, m) in share(0).into_iter().zip(own?) {
            out[a] = Some(m);
        }
        for (w, answer) in answers.into_iter().enumerate() {
            let Reply::Tables(by_action) = answer? else {
                unreachable!("tables were asked for")
            };
            for (a, m) in share(w + 1).into_iter().zip(by_action) {
                let m = Arc::new(m);
                proj.insert_matrix(a, set, Arc::clone(&m));
                out[a] = Some(m);
            }
        }
        Ok(out
            .into_iter()
            .map(|m| m.expect("a matrix for every action"))
            .collect())
    }
}

/// A worker's answer as vectors of `model`'s manager.
fn imported(model: &mut Model, answer: Answer) -> AddResult<ByPass> {
    let mut roots = model.mgr.import(&answer.table)?.into_iter();
    let mut next = || roots.next().expect("a diagram for every root");
    let mut out = Vec::with_capacity(answer.results.len());
    for pass in answer.results {
        let mut r = Vec::with_capacity(pass.len());
        for (built, q) in pass {
            let v = built.map(|(action, ir, has_strategy)| Vector {
                alpha: next(),
                action,
                ir,
                strategy: has_strategy.then(&mut next),
            });
            r.push((v, q));
        }
        out.push(r);
    }
    Ok(out)
}

/// A worker's answer to `job`.
fn answer(model: &mut Model, job: Job) -> AddResult<Reply> {
    match job {
        Job::Tables(table, actions, j) => {
            let set: Vec<Vector> = model
                .mgr
                .import(&table)?
                .into_iter()
                .map(|alpha| Vector {
                    alpha,
                    action: 0,
                    ir: Vec::new(),
                    strategy: None,
                })
                .collect();
            let mut proj = Projections::new(model, true);
            proj.reuse_compiled();
            let mut out = Vec::with_capacity(actions.len());
            for a in actions {
                let m = proj.shared_matrix(model, a, &set, j)?;
                out.push(Arc::try_unwrap(m).unwrap_or_else(|m| (*m).clone()));
            }
            proj.keep_compiled();
            Ok(Reply::Tables(out))
        }
        Job::Backups(job) => Ok(Reply::Backups(back_up(model, job)?)),
    }
}

/// A worker's share: the set imported, a context and projections of its own,
/// and [`backup_among`] at each of its points.
fn back_up(model: &mut Model, job: BackupJob) -> AddResult<Answer> {
    let alphas = model.mgr.import(&job.set)?;
    let set: Vec<Vector> = alphas
        .into_iter()
        .zip(job.meta.iter())
        .map(|(alpha, (action, ir))| Vector {
            alpha,
            action: *action,
            ir: ir.clone(),
            strategy: None,
        })
        .collect();
    let ctx = (*job.parts).clone().into_ctx(&job.opts);
    let mut proj = Projections::new(model, ctx.state_table);
    if let Some(ms) = &job.tables {
        for (a, m) in ms.iter().enumerate() {
            proj.insert_matrix(a, &set, Arc::clone(m));
        }
    }
    let mut roots = Vec::new();
    let mut results = Vec::with_capacity(job.passes.len());
    for only in &job.passes {
        let mut r = Vec::with_capacity(job.points.len());
        for b in &job.points {
            if job.clock.interrupted().is_some() {
                return Err(AddError::Interrupted);
            }
            let (v, q) = backup_among(model, &ctx, b, &set, &mut proj, None, only.as_deref())?;
            let built = v.map(|v| {
                roots.push(v.alpha);
                roots.extend(v.strategy);
                (v.action, v.ir, v.strategy.is_some())
            });
            r.push((built, q));
        }
        results.push(r);
    }
    let table = model.mgr.export(&roots)?;
    Ok(Answer { table, results })
}
