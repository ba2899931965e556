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

use super::backup::fold_actions;
use super::Clock;
use crate::model::Model;

/// One backup's work for a worker.
struct Job {
    /// The value over next-step variables.
    v_next: Arc<AddTable>,
    gamma: f64,
    eps: f64,
    tie: f64,
}

/// A worker's answer: its partial value and policy (roots 0 and 1 of the
/// table) and the largest error of its merges.
type Reply = AddResult<(AddTable, f64)>;

/// Workers for the actions beyond the first range.
pub(crate) struct Workers {
    links: Vec<(Sender<Job>, Receiver<Reply>)>,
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
        let ranges: Vec<Range<usize>> = (0..t).map(|k| k * na / t..(k + 1) * na / t).collect();
        let mut links = Vec::with_capacity(t.saturating_sub(1));
        for range in &ranges[1..] {
            let range = range.clone();
            let mut replica = model.replica()?;
            clock.arm(&mut replica);
            let (job_tx, job_rx) = channel::<Job>();
            let (reply_tx, reply_rx) = channel::<Reply>();
            scope.spawn(move || {
                while let Ok(job) = job_rx.recv() {
                    let reply = work(&mut replica, &job, range.clone());
                    if reply_tx.send(reply).is_err() {
                        break;
                    }
                }
            });
            links.push((job_tx, reply_rx));
        }
        Ok(Workers { links, ranges })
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
        eps: f64,
        tie: f64,
    ) -> AddResult<()> {
        let table = Arc::new(model.mgr.export(&[v_next])?);
        for (tx, _) in &self.links {
            tx.send(Job {
                v_next: Arc::clone(&table),
                gamma,
                eps,
                tie,
            })
            .map_err(|_| AddError::Invalid("a backup worker stopped".into()))?;
        }
        Ok(())
    }

    /// Receives every worker's partial result (all of them, so that the next
    /// backup starts clean even after an error) into `model`'s manager, in
    /// action order.
    pub(crate) fn receive(&self, model: &mut Model) -> AddResult<Vec<(Add, Add, f64)>> {
        let mut replies = Vec::with_capacity(self.links.len());
        for (_, rx) in &self.links {
            replies.push(
                rx.recv()
                    .map_err(|_| AddError::Invalid("a backup worker stopped".into()))
                    .and_then(|r| r),
            );
        }
        let mut out = Vec::with_capacity(replies.len());
        for r in replies {
            let (table, err) = r?;
            let h = model.mgr.import(&table)?;
            out.push((h[0], h[1], err));
        }
        Ok(out)
    }
}

/// A worker's part of one backup; its manager keeps only the model afterwards.
fn work(model: &mut Model, job: &Job, range: Range<usize>) -> Reply {
    let r = (|| {
        let v = model.mgr.import(&job.v_next)?[0];
        let (pv, pp, err) = fold_actions(model, v, range, job.gamma, job.eps, job.tie)?;
        Ok((model.mgr.export(&[pv, pp])?, err))
    })();
    model.gc(&mut ())?;
    r
}

/// Back-projections for Perseus on worker threads: each worker owns a replica
/// of the model and projects the vectors it is sent through the actions it is
/// asked for ([`super::perseus`] imports the results).
pub(crate) struct Projectors {
    links: Vec<(Sender<ProjectJob>, Receiver<AddResult<AddTable>>)>,
}

/// Vectors (roots of `alphas`) and the (action, vector) pairs to project.
struct ProjectJob {
    alphas: Arc<AddTable>,
    pairs: Vec<(usize, usize)>,
}

impl Projectors {
    /// Starts `threads - 1` projectors in `scope`.
    pub(crate) fn start<'scope>(
        scope: &'scope Scope<'scope, '_>,
        model: &mut Model,
        threads: usize,
        clock: &Clock,
        project: fn(&mut Model, usize, Add) -> AddResult<Add>,
    ) -> AddResult<Projectors> {
        let mut links = Vec::new();
        for _ in 1..threads.max(1) {
            let mut replica = model.replica()?;
            clock.arm(&mut replica);
            let (job_tx, job_rx) = channel::<ProjectJob>();
            let (reply_tx, reply_rx) = channel::<AddResult<AddTable>>();
            scope.spawn(move || {
                while let Ok(job) = job_rx.recv() {
                    let r = (|| {
                        let alphas = replica.mgr.import(&job.alphas)?;
                        let mut gs = Vec::with_capacity(job.pairs.len());
                        for &(a, k) in &job.pairs {
                            gs.push(project(&mut replica, a, alphas[k])?);
                        }
                        replica.mgr.export(&gs)
                    })();
                    let r = r.and_then(|t| replica.gc(&mut ()).map(|_| t));
                    if reply_tx.send(r).is_err() {
                        break;
                    }
                }
            });
            links.push((job_tx, reply_rx));
        }
        Ok(Projectors { links })
    }

    /// How many workers there are (the caller makes one more share).
    pub(crate) fn workers(&self) -> usize {
        self.links.len()
    }

    /// Sends `shares[k]` (pairs of action and index into `alphas`) to worker `k`.
    pub(crate) fn send(
        &self,
        model: &Model,
        alphas: &[Add],
        shares: Vec<Vec<(usize, usize)>>,
    ) -> AddResult<()> {
        let table = Arc::new(model.mgr.export(alphas)?);
        for ((tx, _), pairs) in self.links.iter().zip(shares) {
            tx.send(ProjectJob {
                alphas: Arc::clone(&table),
                pairs,
            })
            .map_err(|_| AddError::Invalid("a projection worker stopped".into()))?;
        }
        Ok(())
    }

    /// Every worker's projections, imported into `model`'s manager, in the
    /// order of their shares (all are received, even after an error).
    pub(crate) fn receive(&self, model: &mut Model) -> AddResult<Vec<Vec<Add>>> {
        let replies: Vec<AddResult<AddTable>> = self
            .links
            .iter()
            .map(|(_, rx)| {
                rx.recv()
                    .map_err(|_| AddError::Invalid("a projection worker stopped".into()))
                    .and_then(|r| r)
            })
            .collect();
        let mut out = Vec::with_capacity(replies.len());
        for r in replies {
            out.push(model.mgr.import(&r?)?);
        }
        Ok(out)
    }
}
