//! Worker threads (`--threads`): for MDP backups ([`Workers`]) and for
//! Perseus back-projections ([`Projectors`]).
//!
//! A diagram manager is single-threaded by design, so each worker owns a
//! replica of the model ([`Model::replica`]) in a manager of its own. A backup
//! splits the actions into contiguous ranges, one per thread: the solver's
//! thread folds the first range itself, each worker imports the value (an
//! [`AddTable`]), folds its range into a partial value and policy and sends
//! them back the same way, and the solver's thread folds the partial results in
//! action order. The value is the same maximum as with one thread. So is the
//! policy, except where Q-values are within the tie tolerance of each other
//! without being equal (rounding differences): such near ties may break
//! differently, so a policy file is reproducible for a given seed and thread
//! count (none differed in the corpus runs).

use std::ops::Range;
use std::sync::mpsc::{channel, Receiver, Sender};
use std::sync::Arc;
use std::thread::Scope;

use add::{Add, AddError, AddResult, AddTable};

use super::backup::{fold_within, Regression};
use super::Clock;
use crate::model::Model;

/// Threads that each own a replica of the model and answer jobs of type `J`
/// with `handle`; after each job a worker's manager keeps only the model.
struct Pool<J, R> {
    links: Vec<(Sender<J>, Receiver<AddResult<R>>)>,
}

impl<J: Send, R: Send> Pool<J, R> {
    /// Starts `n` workers in `scope`, each with a replica of `model` armed with
    /// `clock`'s limits.
    fn start<'scope>(
        scope: &'scope Scope<'scope, '_>,
        model: &mut Model,
        n: usize,
        clock: &Clock,
        handle: fn(&mut Model, J) -> AddResult<R>,
    ) -> AddResult<Self>
    where
        J: 'scope,
        R: 'scope,
    {
        let mut links = Vec::with_capacity(n);
        for _ in 0..n {
            let mut replica = model.replica()?;
            clock.arm(&mut replica);
            let (job_tx, job_rx) = channel::<J>();
            let (reply_tx, reply_rx) = channel::<AddResult<R>>();
            scope.spawn(move || {
                while let Ok(job) = job_rx.recv() {
                    let r = handle(&mut replica, job);
                    // Collect even after an error (the replica may be full).
                    let collected = replica.gc(&mut ());
                    let r = r.and_then(|x| collected.map(|_| x));
                    if reply_tx.send(r).is_err() {
                        break;
                    }
                }
            });
            links.push((job_tx, reply_rx));
        }
        Ok(Pool { links })
    }

    /// Sends one job to each worker, in order.
    fn send(&self, jobs: impl IntoIterator<Item = J>) -> AddResult<()> {
        for ((tx, _), job) in self.links.iter().zip(jobs) {
            tx.send(job)
                .map_err(|_| AddError::Invalid("a worker thread stopped".into()))?;
        }
        Ok(())
    }

    /// Every worker's answer, in order: all of them are received, even after an
    /// error, so that the next round starts clean.
    fn receive(&self) -> Vec<AddResult<R>> {
        self.links
            .iter()
            .map(|(_, rx)| {
                rx.recv()
                    .map_err(|_| AddError::Invalid("a worker thread stopped".into()))
                    .and_then(|r| r)
            })
            .collect()
    }
}

/// One backup's work for a worker.
struct Job {
    /// The value over next-step variables, then the care set if any.
    v_next: Arc<AddTable>,
    range: Range<usize>,
    gamma: f64,
    eps: f64,
    tie: f64,
    budget: Option<u64>,
}

/// Workers for the actions beyond the first range.
pub(crate) struct Workers {
    /// Answers: the partial value and policy (roots 0 and 1 of the table) and
    /// the largest error of the merges.
    pool: Pool<Job, (AddTable, f64)>,
    /// `ranges[0]` is folded by the caller, `ranges[k]` by worker `k - 1`.
    ranges: Vec<Range<usize>>,
}

impl Workers {
    /// Starts `threads - 1` workers in `scope` (none when there is one action
    /// or one thread), each with a replica of `model` armed with `clock`'s
    /// limits.
    pub(crate) fn start<'scope>(
        scope: &'scope Scope<'scope, '_>,
        model: &mut Model,
        threads: usize,
        clock: &Clock,
    ) -> AddResult<Workers> {
        let na = model.actions.len();
        let t = threads.clamp(1, na.max(1));
        let ranges = (0..t).map(|k| k * na / t..(k + 1) * na / t).collect();
        let pool = Pool::start(scope, model, t - 1, clock, backup_part)?;
        Ok(Workers { pool, ranges })
    }

    /// The actions the caller folds itself.
    pub(crate) fn own_range(&self) -> Range<usize> {
        self.ranges[0].clone()
    }

    /// Sends a backup of `v_next` to every worker.
    pub(crate) fn send(
        &self,
        model: &Model,
        v_next: Add,
        gamma: f64,
        reg: Regression,
        tie: f64,
        budget: Option<u64>,
    ) -> AddResult<()> {
        let mut roots = vec![v_next];
        roots.extend(reg.care);
        let table = Arc::new(model.mgr.export(&roots)?);
        self.pool.send(self.ranges[1..].iter().map(|range| Job {
            v_next: Arc::clone(&table),
            range: range.clone(),
            gamma,
            eps: reg.eps,
            tie,
            budget,
        }))
    }

    /// Receives every worker's partial result into `model`'s manager, in
    /// action order.
    pub(crate) fn receive(&self, model: &mut Model) -> AddResult<Vec<(Add, Add, f64)>> {
        let mut out = Vec::with_capacity(self.ranges.len() - 1);
        for r in self.pool.receive() {
            let (table, err) = r?;
            let h = model.mgr.import(&table)?;
            out.push((h[0], h[1], err));
        }
        Ok(out)
    }
}

/// A worker's part of one backup.
fn backup_part(model: &mut Model, job: Job) -> AddResult<(AddTable, f64)> {
    let h = model.mgr.import(&job.v_next)?;
    let reg = Regression {
        eps: job.eps,
        care: h.get(1).copied(),
    };
    let (pv, pp, err) = fold_within(model, h[0], job.range, job.gamma, reg, job.tie, job.budget)?;
    Ok((model.mgr.export(&[pv, pp])?, err))
}

/// Back-projections for Perseus on worker threads: each worker owns a replica
/// of the model and projects the vectors it is sent through the actions it is
/// asked for ([`super::perseus`] imports the results).
pub(crate) struct Projectors {
    pool: Pool<ProjectJob, AddTable>,
    project: fn(&mut Model, usize, Add) -> AddResult<Add>,
}

/// Vectors (roots of `alphas`), the (action, vector) pairs to project, and the
/// projection.
struct ProjectJob {
    alphas: Arc<AddTable>,
    pairs: Vec<(usize, usize)>,
    project: fn(&mut Model, usize, Add) -> AddResult<Add>,
}

impl Projectors {
    /// Starts `threads - 1` projectors in `scope`, which compute `project`.
    pub(crate) fn start<'scope>(
        scope: &'scope Scope<'scope, '_>,
        model: &mut Model,
        threads: usize,
        clock: &Clock,
        project: fn(&mut Model, usize, Add) -> AddResult<Add>,
    ) -> AddResult<Projectors> {
        let pool = Pool::start(scope, model, threads.max(1) - 1, clock, projections)?;
        Ok(Projectors { pool, project })
    }

    /// How many workers there are (the caller makes one more share).
    pub(crate) fn workers(&self) -> usize {
        self.pool.links.len()
    }

    /// Sends `shares[k]` (pairs of action and index into `alphas`) to worker `k`.
    pub(crate) fn send(
        &self,
        model: &Model,
        alphas: &[Add],
        shares: Vec<Vec<(usize, usize)>>,
    ) -> AddResult<()> {
        let table = Arc::new(model.mgr.export(alphas)?);
        self.pool.send(shares.into_iter().map(|pairs| ProjectJob {
            alphas: Arc::clone(&table),
            pairs,
            project: self.project,
        }))
    }

    /// Every worker's projections, imported into `model`'s manager, in the
    /// order of their shares.
    pub(crate) fn receive(&self, model: &mut Model) -> AddResult<Vec<Vec<Add>>> {
        let mut out = Vec::with_capacity(self.workers());
        for r in self.pool.receive() {
            out.push(model.mgr.import(&r?)?);
        }
        Ok(out)
    }
}

/// A projector's share: the projections of its pairs, as one table.
fn projections(model: &mut Model, job: ProjectJob) -> AddResult<AddTable> {
    let alphas = model.mgr.import(&job.alphas)?;
    let mut gs = Vec::with_capacity(job.pairs.len());
    for &(a, k) in &job.pairs {
        gs.push((job.project)(model, a, alphas[k])?);
    }
    model.mgr.export(&gs)
}
