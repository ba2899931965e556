//! What every point backup of a solve reads: the discount, the variables, the
//! fixed diagrams (rewards, QMDP bounds), the lookahead bounds against the set
//! being backed up, and the choice of strategy search.

use add::Var;

use crate::vectors::Vector;

use super::options::PerseusOptions;
use super::predictive::Predictor;

/// A new vector is kept only if it improves its point by more than this fraction
/// of the tolerance (else the old vector, already projected, is kept).
pub(super) const MIN_GAIN_FRACTION: f64 = 0.1;

pub(super) struct Ctx<'a> {
    /// Vectors of a resumed policy (taken by the first round).
    pub(super) start: Option<Vec<Vector>>,
    /// Smallest improvement at a point for which a new vector is kept.
    pub(super) min_gain: f64,
    /// One-step lookahead bounds against the set being backed up (see
    /// [`prepare_backups`]), flattened: per action `sum_{s',o} T_a O_a U(s')`
    /// with exact strategies, `[U]` itself with predictive ones (evaluated at the
    /// predicted beliefs), where `U = max_k alpha_k`; empty when not computed.
    pub(super) lookahead: add::FlatSet,
    /// Per action its reward, then (infinite horizons) its QMDP Q-function (an
    /// upper bound on its Q-value, future IR rewards included), flattened: one
    /// sweep per backup gives every action's `E_b[R_a]` and QMDP bound.
    pub(super) fixed: add::FlatSet,
    /// Next-state marginals from beliefs (predictive strategies only).
    pub(super) predictor: Option<Predictor>,
    /// Range of the values of the set being backed up.
    pub(super) span: f64,
    /// The vectors of the set being backed up, flattened (predictive strategies).
    pub(super) flat: add::FlatSet,
    pub(super) gamma: f64,
    pub(super) cur: Vec<Var>,
    pub(super) obs: Vec<Var>,
    /// Joint observations when at most [`TABLE_OBSERVATIONS`] (exact strategies
    /// then search them as dense tables), else 0.
    pub(super) obs_table: usize,
    /// Whether back-projections are also kept as dense tables over states and
    /// joint observations (at most [`TABLE_ENTRIES`] entries each).
    pub(super) state_table: bool,
    pub(super) merge_eps: f64,
    /// Observation strategies by predicted beliefs ([`super::predictive`])
    /// instead of exact back-projections.
    pub(super) predictive: bool,
    /// Backups on the sparse flat tables ([`super::table_backup`]): exact
    /// strategies without back-projection diagrams.
    pub(super) tabled: bool,
    /// With action constraints and observation tables: per action `a`, per
    /// action `b`, per joint observation, whether `b` may follow `a` and it
    /// ([`super::compliance::allowed_tables`]).
    pub(super) allowed_obs: Option<Vec<Vec<Vec<bool>>>>,
    /// The QMDP upper bound at `b0` ([`super::qmdp::Qmdp::upper_at_b0`]).
    pub(super) upper_qmdp: Option<f64>,
    /// Finite horizons whose MDP solve was cut: QMDP's value of the steps it
    /// reached, the greatest rewards before them ([`super::qmdp::Qmdp::upper_cut`]).
    pub(super) upper_cut: Option<f64>,
    /// Finite horizons: the fast informed bound at `b0`
    /// ([`super::upper::finite_fib`]), for models small enough.
    pub(super) upper_fib: Option<f64>,
    /// FIB and the sawtooth bound, for models small enough ([`super::upper`]).
    pub(super) sawtooth: Option<super::upper::Sawtooth>,
    pub(super) opts: &'a PerseusOptions,
}

/// The parts of a [`Ctx`] that a point backup reads, owned, so that a worker
/// thread can back up points with a context of its own
/// ([`super::backup_workers`]). A backup reads no diagram of the context
/// (its flattened sets are manager-free), nor its options.
#[derive(Clone)]
pub(super) struct BackupParts {
    min_gain: f64,
    lookahead: add::FlatSet,
    fixed: add::FlatSet,
    predictor: Option<Predictor>,
    span: f64,
    flat: add::FlatSet,
    gamma: f64,
    cur: Vec<Var>,
    obs: Vec<Var>,
    obs_table: usize,
    state_table: bool,
    merge_eps: f64,
    predictive: bool,
    tabled: bool,
    allowed_obs: Option<Vec<Vec<Vec<bool>>>>,
}

impl Ctx<'_> {
    /// What a point backup reads of this context, owned.
    pub(super) fn backup_parts(&self) -> BackupParts {
        BackupParts {
            min_gain: self.min_gain,
            lookahead: self.lookahead.clone(),
            fixed: self.fixed.clone(),
            predictor: self.predictor.clone(),
            span: self.span,
            flat: self.flat.clone(),
            gamma: self.gamma,
            cur: self.cur.clone(),
            obs: self.obs.clone(),
            obs_table: self.obs_table,
            state_table: self.state_table,
            merge_eps: self.merge_eps,
            predictive: self.predictive,
            tabled: self.tabled,
            allowed_obs: self.allowed_obs.clone(),
        }
    }
}

impl BackupParts {
    /// A context for point backups with these parts (no resumed vectors,
    /// upper bounds nor sawtooth: backups do not read them).
    pub(super) fn into_ctx(self, opts: &PerseusOptions) -> Ctx<'_> {
        Ctx {
            start: None,
            min_gain: self.min_gain,
            lookahead: self.lookahead,
            fixed: self.fixed,
            predictor: self.predictor,
            span: self.span,
            flat: self.flat,
            gamma: self.gamma,
            cur: self.cur,
            obs: self.obs,
            obs_table: self.obs_table,
            state_table: self.state_table,
            merge_eps: self.merge_eps,
            predictive: self.predictive,
            tabled: self.tabled,
            allowed_obs: self.allowed_obs,
            upper_qmdp: None,
            upper_cut: None,
            upper_fib: None,
            sawtooth: None,
            opts,
        }
    }
}
