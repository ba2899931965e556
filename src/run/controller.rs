//! Policy execution: a [`Controller`] holds a model and an imported policy, tracks
//! the belief and chooses actions.
//!
//! - **Belief tracking** ([`BeliefMode`], [`Controller::with_belief`]): the
//!   exact joint belief as one diagram ([`crate::run::belief`]), or a product
//!   of per-variable marginals ([`crate::run::factored`]) whose update and
//!   expectations never build a joint diagram. `Auto` (the default) is exact
//!   on small models and factored on large ones ([`BeliefMode::resolve`]).
//!   Everything that reads the belief (decisions, IR choices, marginals) works
//!   with both; a model that needs the joint (unobservable events) refuses
//!   `Factored` ([`ControlError::BeliefMode`]). MDP policies observe the state, so their
//!   belief is a point mass, tracked exactly whatever the mode.
//!
//! - **POMDP policies** (alpha vectors): the action is that of the vector with the
//!   largest `E_b[alpha_k]` in the current step's set (ties: the first vector);
//!   its value is that expectation. [`Controller::observe`] takes one value index
//!   per observation variable.
//! - **Information actions (POMDP-IR)** change only the reward, so they are
//!   chosen at the current belief: per factor the value of largest expected
//!   reward, ties to the null value (a commit only above its threshold `beta`,
//!   [`crate::solve::perseus::ir::prefer_null`]). A vector stands for its plan
//!   with the IR choices it was built with; with the IR choices of the current
//!   belief the same plan is worth `E_b[alpha_k] - E_b[R_ir_k] + E_b[R_ir_b] >=
//!   E_b[alpha_k]`, and the vector maximising that is chosen and its value
//!   reported (without IR factors this is the rule above).
//! - **MDP policies**: the controller tracks the true state as a point-mass
//!   belief, and the "observation" passed to [`Controller::observe`] is the next
//!   state (one value index per state variable). The action is the policy
//!   diagram's leaf at the state and the value is the value diagram's. When the
//!   state is not known (after [`Controller::reset`] with an initial belief that is
//!   not a point mass), the action maximises `E_b[Q_a]`,
//!   `Q_a(s) = R_a(s) + gamma sum_{s'} T_a(s'|s) V(s')`, which is exact here since
//!   the state is observed after the first step.
//! - **Finite horizon** (a policy with several steps, or a header horizon): decision
//!   `t` uses `steps[t]`; after the horizon's last decision has been observed,
//!   [`Controller::is_done`] is true and [`Controller::action`] is
//!   [`ControlError::HorizonEnded`]. A stationary policy (one step) runs forever.
//!
//! The controller collects garbage in the model's manager now and then, keeping
//! the belief and the policy's diagrams; handles the caller made with
//! [`Controller::model_mut`] do not survive a later [`Controller::observe`].
//!
//! ```no_run
//! use sperseus::{policy::PolicyFile, run::Controller, Model};
//! let model = Model::load("spudd_models/tiger.sp".as_ref()).unwrap();
//! let policy = PolicyFile::read("tiger.policy".as_ref()).unwrap();
//! let mut c = Controller::new(model, &policy).unwrap();
//! c.reset().unwrap();
//! let d = c.action().unwrap();
//! println!("do {}", c.model().actions[d.action].name);
//! c.observe(&[0]).unwrap(); // growl = hearLeft
//! println!("{:?}", c.belief_marginals().unwrap());
//! ```

use add::{Add, AddError, PackedTable, Roots};

use crate::model::Model;
use crate::policy::{PolicyBody, PolicyError, PolicyFile};
use crate::run::belief::{self, Belief, BeliefError, UpdatePlan};
use crate::run::factored::{self, BeliefMode, FactoredPlan};
use crate::run::lookahead::{self, LeafSet, LookaheadOptions, LookaheadReport};
use crate::solve::factored::FactoredBelief;
use crate::solve::perseus::ir::prefer_null;

/// What to do now.
#[derive(Clone, Debug, PartialEq)]
pub struct Decision {
    /// Action index (into `model.actions`).
    pub action: usize,
    /// One value index per information-reward factor (`model.ir_factors`).
    pub ir: Vec<usize>,
    /// The policy's value of the belief (POMDP: `E_b[alpha]` of the chosen vector,
    /// with its IR rewards replaced by those of the IR choices made at `b`;
    /// MDP: `V(s)` or `E_b[Q_a]`). NaN when unknown (an overridden action with no
    /// vector of its own).
    pub value: f64,
    /// The model's action constraints allow only the previous action now (it is
    /// held: `C(a, o) = {a}` for the last action and observation).
    pub held: bool,
}

/// Errors of a [`Controller`].
#[derive(Debug, thiserror::Error)]
pub enum ControlError {
    /// The policy cannot be used with the model.
    #[error("{0}")]
    Policy(#[from] PolicyError),
    /// The policy file is inconsistent.
    #[error("invalid policy: {0}")]
    BadPolicy(String),
    /// `action`, `observe` or `act` before `reset`.
    #[error("no episode is running: reset first")]
    NotStarted,
    /// The finite horizon's last decision has been made and observed.
    #[error("the policy's horizon of {0} decisions has ended: reset to start again")]
    HorizonEnded(usize),
    /// An action index out of range.
    #[error("no action with index {0}")]
    BadAction(usize),
    /// An action the model's constraints do not allow after the last action
    /// and observation.
    #[error("action `{action}` is not allowed after `{after}` and this observation (allowed: {allowed})")]
    NotAllowed {
        /// The refused action.
        action: String,
        /// The last action.
        after: String,
        /// The allowed actions, space separated.
        allowed: String,
    },
    /// An observation that a controller never receives (the model marks it
    /// unobservable online: the event passes unseen).
    #[error("observation {0} is unobservable online: a controller never receives it (its event passes unseen; report the next perceived observation instead)")]
    Unobservable(String),
    /// A belief operation failed (for example an impossible observation).
    #[error("{0}")]
    Belief(#[from] BeliefError),
    /// The belief mode asked for cannot track this model's belief.
    #[error("--belief: {0}")]
    BeliefMode(String),
    /// A diagram operation failed.
    #[error("decision diagram: {0}")]
    Add(#[from] AddError),
    /// Lookahead options the policy or model cannot use.
    #[error("lookahead: {0}")]
    Lookahead(String),
}

/// The belief a controller tracks.
#[derive(Clone, Debug)]
enum Tracked {
    /// The exact joint belief.
    Exact(Belief),
    /// A product of marginals (no diagram handles).
    Factored(FactoredBelief),
}

impl Roots for Tracked {
    fn for_each_root(&mut self, f: &mut dyn FnMut(&mut Add)) {
        if let Tracked::Exact(b) = self {
            b.for_each_root(f)
        }
    }
}

/// One alpha vector, imported.
#[derive(Clone, Debug)]
struct Vector {
    alpha: Add,
    action: usize,
    ir: Vec<usize>,
}

/// The imported policy.
#[derive(Clone, Debug)]
enum Steps {
    /// `(value, policy)` per step (the value when the file has it).
    Mdp(Vec<(Option<Add>, Add)>),
    /// Alpha vectors per step.
    Pomdp(Vec<Vec<Vector>>),
}

/// The steps of the policy not imported yet: a controller imports a step's
/// diagrams when it first decides with it, so a robot with a large
/// finite-horizon policy starts on the first step's diagrams alone.
#[derive(Clone, Debug)]
struct Lazy {
    /// The policy's node table.
    table: PackedTable,
    /// Per step, the table roots of its diagrams (vectors; or the value, if
    /// kept, then the policy), until imported.
    roots: Vec<Option<Vec<u32>>>,
}

impl Roots for Steps {
    fn for_each_root(&mut self, f: &mut dyn FnMut(&mut Add)) {
        match self {
            Steps::Mdp(s) => {
                for (v, p) in s {
                    if let Some(v) = v {
                        f(v);
                    }
                    f(p);
                }
            }
            Steps::Pomdp(s) => {
                for set in s {
                    for v in set {
                        f(&mut v.alpha);
                    }
                }
            }
        }
    }
}

impl Steps {
    fn len(&self) -> usize {
        match self {
            Steps::Mdp(s) => s.len(),
            Steps::Pomdp(s) => s.len(),
        }
    }
}

/// Runs a policy: belief tracking and action choice (see the module docs).
pub struct Controller {
    model: Model,
    steps: Steps,
    horizon: Option<usize>,
    discount: f64,
    belief: Option<Tracked>,
    /// The belief mode in use ([`BeliefMode::resolve`]: `Auto` switches from
    /// exact to factored within an episode).
    mode: BeliefMode,
    /// How each action's factored update is computed (factored mode).
    fplan: Option<FactoredPlan>,
    /// The model's initial belief projected on its marginals (factored
    /// mode, once computed).
    init_factored: Option<FactoredBelief>,
    state: Option<Vec<usize>>,
    t: usize,
    pending: Option<Decision>,
    gc_floor: usize,
    /// How each action's belief update is computed (POMDP policies).
    plan: Option<UpdatePlan>,
    /// The actions the model's constraints allow now, with the last action
    /// (`None`: every action).
    allowed: Option<(Vec<bool>, usize)>,
    /// The steps not imported yet.
    lazy: Lazy,
    /// Online lookahead ([`Controller::set_lookahead`]).
    look: Look,
}

/// A controller's lookahead: its options, the report of the last search
/// (with the episode and step it was for) and running totals.
#[derive(Clone, Debug, Default)]
struct Look {
    options: Option<LookaheadOptions>,
    /// Resets so far (the episode index of the next search is this minus 1).
    resets: u64,
    last: Option<(u64, usize, LookaheadReport)>,
    stats: LookaheadStats,
}

/// Totals of a controller's lookahead searches ([`Controller::lookahead_stats`]).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct LookaheadStats {
    /// Decisions searched.
    pub decisions: u64,
    /// The sum of the depths reached.
    pub depth_sum: u64,
    /// Decisions where not even depth 1 completed, or where `auto` tracked a
    /// factored belief (the offline action kept).
    pub fallbacks: u64,
    /// Decisions whose action differs from the offline policy's.
    pub changed: u64,
    /// The total wall time of the searches, in seconds.
    pub seconds: f64,
    /// The longest search, in seconds.
    pub max_seconds: f64,
}

/// Garbage is collected when the manager holds more than twice the nodes and
/// leaves left by the last collection plus this many.
const GC_SLACK: usize = 200_000;

impl Controller {
    /// Imports `policy` into `model`'s manager after checking that it was solved
    /// for this model (fingerprint) and that its indices are consistent. The
    /// belief is tracked as [`BeliefMode::Auto`] chooses.
    pub fn new(model: Model, policy: &PolicyFile) -> Result<Controller, ControlError> {
        Controller::with_belief(model, policy, BeliefMode::Auto)
    }

    /// [`new`](Self::new) with the belief tracked as `mode` says
    /// ([`BeliefMode::resolve`]; MDP policies always track their point-mass
    /// belief exactly). `Factored` on a model that needs the exact joint is
    /// [`ControlError::BeliefMode`].
    pub fn with_belief(
        mut model: Model,
        policy: &PolicyFile,
        mode: BeliefMode,
    ) -> Result<Controller, ControlError> {
        policy.check_model(&model)?;
        // Every step holds placeholders until `load_step` imports its diagrams.
        let n_roots = policy.table.roots().len();
        let zero = model.mgr.zero();
        let mut step_roots: Vec<Option<Vec<u32>>> = Vec::new();
        let root = |i: u32| -> Result<Add, ControlError> {
            if (i as usize) < n_roots {
                Ok(zero)
            } else {
                Err(ControlError::BadPolicy(format!(
                    "diagram {i} is not in the table ({n_roots} roots)"
                )))
            }
        };
        let steps = match &policy.body {
            PolicyBody::Mdp { steps } => {
                step_roots = steps
                    .iter()
                    .map(|s| Some(s.value.into_iter().chain([s.policy]).collect()))
                    .collect();
                Steps::Mdp(
                    steps
                        .iter()
                        .map(|s| Ok((s.value.map(root).transpose()?, root(s.policy)?)))
                        .collect::<Result<_, ControlError>>()?,
                )
            }
            PolicyBody::Pomdp { steps } => {
                let mut out = Vec::with_capacity(steps.len());
                for (t, set) in steps.iter().enumerate() {
                    if set.is_empty() {
                        return Err(ControlError::BadPolicy(format!(
                            "step {t} has no alpha vectors"
                        )));
                    }
                    let mut vs = Vec::with_capacity(set.len());
                    for (k, a) in set.iter().enumerate() {
                        if a.action >= model.actions.len() {
                            return Err(ControlError::BadPolicy(format!(
                                "step {t} vector {k}: action {} out of range",
                                a.action
                            )));
                        }
                        let mut ir = a.ir.clone();
                        if ir.is_empty() && !model.ir_factors.is_empty() {
                            ir = vec![usize::MAX; model.ir_factors.len()];
                        }
                        if ir.len() != model.ir_factors.len() {
                            return Err(ControlError::BadPolicy(format!(
                                "step {t} vector {k}: {} IR choices, the model has {} IR factors",
                                ir.len(),
                                model.ir_factors.len()
                            )));
                        }
                        for (x, f) in ir.iter().zip(&model.ir_factors) {
                            if *x != usize::MAX && *x >= f.values.len() {
                                return Err(ControlError::BadPolicy(format!(
                                    "step {t} vector {k}: IR value {x} out of range for `{}`",
                                    f.name
                                )));
                            }
                        }
                        vs.push(Vector {
                            alpha: root(a.root)?,
                            action: a.action,
                            ir,
                        });
                    }
                    out.push(vs);
                    step_roots.push(Some(set.iter().map(|a| a.root).collect()));
                }
                Steps::Pomdp(out)
            }
        };
        if steps.len() == 0 {
            return Err(ControlError::BadPolicy("the policy has no steps".into()));
        }
        let horizon = match policy.model.horizon {
            Some(h) => Some(h as usize),
            None if steps.len() > 1 => Some(steps.len()),
            None => None,
        };
        let mode = match steps {
            Steps::Pomdp(_) => mode.resolve(&model).map_err(ControlError::BeliefMode)?,
            Steps::Mdp(_) => BeliefMode::Exact,
        };
        let (plan, fplan) = match (&steps, mode) {
            (Steps::Pomdp(_), BeliefMode::Factored) => (None, Some(FactoredPlan::new(&mut model)?)),
            (Steps::Pomdp(_), BeliefMode::Auto) => (
                Some(UpdatePlan::new(&mut model)?),
                Some(FactoredPlan::new(&mut model)?),
            ),
            (Steps::Pomdp(_), _) => (Some(UpdatePlan::new(&mut model)?), None),
            (Steps::Mdp(_), _) => (None, None),
        };
        let lazy = Lazy {
            table: policy.table.clone(),
            roots: step_roots,
        };
        let gc_floor = model.mgr.stats().nodes + model.mgr.stats().leaves;
        let mut c = Controller {
            discount: policy.model.discount,
            model,
            steps,
            horizon,
            belief: None,
            mode,
            fplan,
            init_factored: None,
            state: None,
            t: 0,
            pending: None,
            gc_floor,
            plan,
            allowed: None,
            lazy,
            look: Look::default(),
        };
        c.load_step(0)?;
        c.gc_floor = c.model.mgr.stats().nodes + c.model.mgr.stats().leaves;
        Ok(c)
    }

    /// Imports the diagrams of step `t` unless they are in already: at the
    /// start only the first step's (and those of the steps with the same
    /// roots, as the stationary part of a finite-horizon policy has), then,
    /// the first time another step is needed, every remaining step's at once
    /// (one pass over the table instead of one per step).
    fn load_step(&mut self, t: usize) -> Result<(), ControlError> {
        if self.lazy.roots.get(t).is_none_or(Option::is_none) {
            return Ok(());
        }
        let first = self.lazy.roots.iter().all(Option::is_some);
        let wanted: Vec<usize> = if first {
            let r = &self.lazy.roots[t];
            (0..self.lazy.roots.len())
                .filter(|&u| &self.lazy.roots[u] == r)
                .collect()
        } else {
            (0..self.lazy.roots.len())
                .filter(|&u| self.lazy.roots[u].is_some())
                .collect()
        };
        let mut all = Vec::new();
        let mut spans = Vec::with_capacity(wanted.len());
        for &u in &wanted {
            let r = self.lazy.roots[u].take().expect("wanted");
            spans.push(all.len()..all.len() + r.len());
            all.extend(r);
        }
        let dds = self.model.mgr.import_packed_roots(&self.lazy.table, &all)?;
        for (&u, span) in wanted.iter().zip(spans) {
            let dds = &dds[span];
            match &mut self.steps {
                Steps::Pomdp(s) => {
                    for (v, &d) in s[u].iter_mut().zip(dds) {
                        v.alpha = d;
                    }
                }
                Steps::Mdp(s) => {
                    let (value, policy) = &mut s[u];
                    if let Some(v) = value {
                        *v = dds[0];
                    }
                    *policy = *dds.last().expect("a policy root");
                }
            }
        }
        if self.lazy.roots.iter().all(Option::is_none) {
            // Nothing left to import: the table is not needed any more.
            self.lazy.table = PackedTable::default();
        }
        Ok(())
    }

    /// The model (read only).
    pub fn model(&self) -> &Model {
        &self.model
    }

    /// The model, for computations in its manager. Handles made through it are
    /// invalidated by the controller's next garbage collection (in `observe`).
    /// The model's own diagrams must not be replaced: the controller's
    /// [`UpdatePlan`] was made from its CPTs and observation functions.
    pub fn model_mut(&mut self) -> &mut Model {
        &mut self.model
    }

    /// Gives the model back.
    pub fn into_model(self) -> Model {
        self.model
    }

    /// Whether the policy is an MDP policy (observations are next states).
    pub fn is_mdp(&self) -> bool {
        matches!(self.steps, Steps::Mdp(_))
    }

    /// The number of decisions of a finite-horizon policy (`None`: stationary).
    pub fn horizon(&self) -> Option<usize> {
        self.horizon
    }

    /// Decisions observed so far in this episode (the index of the next decision).
    pub fn step(&self) -> usize {
        self.t
    }

    /// Whether a finite horizon has ended.
    pub fn is_done(&self) -> bool {
        self.horizon.is_some_and(|h| self.t >= h)
    }

    /// Whether an episode is running (`reset` was called).
    pub fn is_started(&self) -> bool {
        self.belief.is_some()
    }

    /// The current exact belief (`None` before `reset`, and when the belief is
    /// factored: see [`factored_belief`](Self::factored_belief)).
    pub fn belief(&self) -> Option<Belief> {
        match &self.belief {
            Some(Tracked::Exact(b)) => Some(*b),
            _ => None,
        }
    }

    /// The current factored belief (`None` before `reset`, and when the belief
    /// is exact: see [`belief`](Self::belief)).
    pub fn factored_belief(&self) -> Option<&FactoredBelief> {
        match &self.belief {
            Some(Tracked::Factored(b)) => Some(b),
            _ => None,
        }
    }

    /// How the belief is tracked now: [`BeliefMode::Exact`] or
    /// [`BeliefMode::Factored`] (what `Auto` resolved to; on a large model it
    /// turns factored within an episode once the exact belief grows, and
    /// exact again at the next reset).
    pub fn belief_mode(&self) -> BeliefMode {
        match (&self.belief, self.mode) {
            (Some(Tracked::Factored(_)), _) | (None, BeliefMode::Factored) => BeliefMode::Factored,
            _ => BeliefMode::Exact,
        }
    }

    /// MDP policies: the tracked state, when known.
    pub fn state(&self) -> Option<&[usize]> {
        self.state.as_deref()
    }

    /// The discount the policy was solved with.
    pub fn discount(&self) -> f64 {
        self.discount
    }

    /// Starts an episode from the model's initial belief (step 0). For an MDP
    /// policy, the state is known if the initial belief is a point mass.
    pub fn reset(&mut self) -> Result<(), ControlError> {
        if self.mode == BeliefMode::Factored {
            let b = match &self.init_factored {
                Some(b) => b.clone(),
                None => {
                    let init = self.model.init;
                    let b = FactoredBelief::from_joint(&mut self.model, init)?;
                    self.init_factored = Some(b.clone());
                    b
                }
            };
            self.state = None;
            self.start(Tracked::Factored(b));
            return Ok(());
        }
        let b = Belief::initial(&self.model);
        self.reset_to_belief(b)
    }

    /// Starts an episode from the belief `b` (a distribution over the model's
    /// current state variables, e.g. the initial belief conditioned on what is
    /// known of this run; see [`crate::run::scenario`]). A factored controller
    /// tracks the product of its marginals.
    pub fn reset_to_belief(&mut self, b: Belief) -> Result<(), ControlError> {
        self.state = if self.is_mdp() {
            b.as_point(&mut self.model)?
        } else {
            None
        };
        let t = if self.mode == BeliefMode::Factored {
            Tracked::Factored(FactoredBelief::from_joint(&mut self.model, b.dd)?)
        } else {
            Tracked::Exact(b)
        };
        self.start(t);
        Ok(())
    }

    /// Starts an episode at a known state (`state[i]`: value index of state
    /// variable `i`): a point-mass belief.
    pub fn reset_to_state(&mut self, state: &[usize]) -> Result<(), ControlError> {
        let b = Belief::point(&mut self.model, state)?;
        let t = if self.mode == BeliefMode::Factored {
            Tracked::Factored(FactoredBelief::point(&self.model, state))
        } else {
            Tracked::Exact(b)
        };
        self.state = Some(state.to_vec());
        self.start(t);
        Ok(())
    }

    /// What every reset does: the belief, step 0, no pending decision and no
    /// constraint carried over from an earlier episode.
    fn start(&mut self, b: Tracked) {
        self.belief = Some(b);
        self.t = 0;
        self.pending = None;
        self.allowed = None;
        self.look.resets += 1;
    }

    /// The decision for the current step: the policy's choice, or the action set
    /// by [`act`](Self::act). Computed once per step.
    pub fn action(&mut self) -> Result<Decision, ControlError> {
        let b = self.belief.clone().ok_or(ControlError::NotStarted)?;
        if let Some(h) = self.horizon.filter(|&h| self.t >= h) {
            return Err(ControlError::HorizonEnded(h));
        }
        if let Some(d) = &self.pending {
            return Ok(d.clone());
        }
        let d = self.choose(&b)?;
        // The search expands exact beliefs: once `auto` has moved to a
        // factored one, decisions are the policy's (counted as fallbacks).
        let d = match b {
            Tracked::Exact(e) => self.look_ahead(e, d)?,
            Tracked::Factored(_) => self.offline_fallback(d),
        };
        self.pending = Some(d.clone());
        Ok(d)
    }

    /// Turns online lookahead on (`Some`) or off (`None`): every later
    /// decision of [`action`](Self::action) is a depth-`D` expectimax search
    /// from the current belief with the policy's vectors as leaf values
    /// ([`crate::run::lookahead`]); [`act`](Self::act) is unchanged. Only for
    /// POMDP policies (alpha vectors), and not for models with observations
    /// that are unobservable online.
    pub fn set_lookahead(&mut self, options: Option<LookaheadOptions>) -> Result<(), ControlError> {
        if let Some(o) = &options {
            o.validate().map_err(ControlError::Lookahead)?;
            if self.is_mdp() {
                return Err(ControlError::Lookahead(
                    "an MDP policy has no alpha vectors to search with (lookahead is for POMDP policies)"
                        .into(),
                ));
            }
            if self
                .model
                .constraints
                .as_ref()
                .is_some_and(|c| c.has_unobservable())
            {
                return Err(ControlError::Lookahead(
                    "the model has observations that are unobservable online; the search does not model unperceived events"
                        .into(),
                ));
            }
            if self.mode == BeliefMode::Factored {
                return Err(ControlError::Lookahead(
                    "the search expands exact beliefs: use --belief exact or auto (auto searches while it tracks the exact belief)"
                        .into(),
                ));
            }
        }
        self.look.options = options;
        self.pending = None;
        Ok(())
    }

    /// The lookahead options (`None`: off).
    pub fn lookahead(&self) -> Option<&LookaheadOptions> {
        self.look.options.as_ref()
    }

    /// The report of the search behind the current step's decision (`None`
    /// when lookahead is off, before [`action`](Self::action), or when the
    /// constraints left a single action).
    pub fn lookahead_report(&self) -> Option<&LookaheadReport> {
        match &self.look.last {
            Some((e, t, r)) if *e == self.look.resets && *t == self.t => Some(r),
            _ => None,
        }
    }

    /// Totals of the searches so far.
    pub fn lookahead_stats(&self) -> &LookaheadStats {
        &self.look.stats
    }

    /// The lookahead's decision given the offline one (which it returns
    /// unchanged when lookahead is off or only one action is allowed).
    /// The policy's decision where a search was asked for but cannot run (a
    /// factored belief): counted as a fallback.
    fn offline_fallback(&mut self, offline: Decision) -> Decision {
        if self.look.options.is_some() {
            self.look.stats.decisions += 1;
            self.look.stats.fallbacks += 1;
            self.look.last = None;
        }
        offline
    }

    fn look_ahead(&mut self, b: Belief, offline: Decision) -> Result<Decision, ControlError> {
        let Some(opts) = self.look.options.clone() else {
            return Ok(offline);
        };
        let allowed = self.allowed_actions();
        if allowed.len() <= 1 {
            return Ok(offline);
        }
        let steps_to_go = self.horizon.map(|h| h.saturating_sub(self.t));
        let target = opts.depth.min(steps_to_go.unwrap_or(usize::MAX));
        let last = self.steps.len() - 1;
        let mut leaves = Vec::with_capacity(target + 1);
        for k in 0..=target {
            let u = (self.t + k).min(last);
            self.load_step(u)?;
            let Steps::Pomdp(s) = &self.steps else {
                return Ok(offline);
            };
            leaves.push(LeafSet {
                alphas: s[u].iter().map(|v| v.alpha).collect(),
                actions: s[u].iter().map(|v| v.action).collect(),
                ir: s[u].iter().map(|v| v.ir.clone()).collect(),
            });
        }
        let Some(plan) = self.plan.as_ref() else {
            return Ok(offline);
        };
        let episode = self.look.resets.saturating_sub(1);
        let problem = lookahead::Problem {
            belief: b,
            plan,
            discount: self.discount,
            steps_to_go,
            leaves: &leaves,
            allowed: &allowed,
            offline: (offline.action, offline.value),
            seed: lookahead::decision_seed(opts.seed, episode, self.t as u64),
        };
        let r = lookahead::search(&mut self.model, &problem, &opts)?;
        let st = &mut self.look.stats;
        st.decisions += 1;
        st.depth_sum += r.depth as u64;
        st.fallbacks += u64::from(r.depth == 0);
        st.changed += u64::from(r.action != offline.action);
        let secs = r.elapsed.as_secs_f64();
        st.seconds += secs;
        st.max_seconds = st.max_seconds.max(secs);
        let d = Decision {
            action: r.action,
            ir: offline.ir,
            value: r.value,
            held: offline.held,
        };
        self.look.last = Some((self.look.resets, self.t, r));
        Ok(d)
    }

    /// Overrides the action of the current step. The IR choices and value are
    /// those of the best vector with that action (POMDP), else the IR values
    /// maximising their expected reward and `E_b[Q_a]` (MDP) or NaN.
    pub fn act(&mut self, action: usize) -> Result<Decision, ControlError> {
        let b = self.belief.clone().ok_or(ControlError::NotStarted)?;
        if let Some(h) = self.horizon.filter(|&h| self.t >= h) {
            return Err(ControlError::HorizonEnded(h));
        }
        if action >= self.model.actions.len() {
            return Err(ControlError::BadAction(action));
        }
        if let Some((set, after)) = &self.allowed {
            if !set[action] {
                let names = |i: usize| self.model.actions[i].name.clone();
                return Err(ControlError::NotAllowed {
                    action: names(action),
                    after: names(*after),
                    allowed: (0..set.len())
                        .filter(|&b| set[b])
                        .map(names)
                        .collect::<Vec<_>>()
                        .join(" "),
                });
            }
        }
        let held = self.is_held();
        let t = self.t.min(self.steps.len() - 1);
        self.load_step(t)?;
        let d = match &self.steps {
            Steps::Pomdp(s) => {
                let set: Vec<Vector> = s[t]
                    .iter()
                    .filter(|v| v.action == action)
                    .cloned()
                    .collect();
                let (ir, values) = self.ir_adjusted(&b, &set)?;
                let mut best: Option<f64> = None;
                for &x in &values {
                    if best.is_none_or(|y| x > y) {
                        best = Some(x);
                    }
                }
                match best {
                    Some(x) => Decision {
                        action,
                        ir,
                        value: x,
                        held,
                    },
                    None => Decision {
                        action,
                        ir: self.fill_ir(&b, &[])?,
                        value: f64::NAN,
                        held,
                    },
                }
            }
            Steps::Mdp(_) => Decision {
                action,
                ir: self.fill_ir(&b, &[])?,
                value: self.mdp_q(&b, action)?,
                held,
            },
        };
        self.pending = Some(d.clone());
        Ok(d)
    }

    /// Records the outcome of the current step's action and moves to the next
    /// step. POMDP policies: `values[j]` is the value index of observation
    /// variable `j`. MDP policies: `values[i]` is the next value of state
    /// variable `i`. An impossible observation (or transition) is an error and
    /// leaves the controller unchanged.
    pub fn observe(&mut self, values: &[usize]) -> Result<(), ControlError> {
        let d = self.action()?;
        let b = self.belief.clone().ok_or(ControlError::NotStarted)?;
        if self.is_mdp() {
            let Tracked::Exact(b) = b else {
                return Err(ControlError::BeliefMode(
                    "an MDP policy tracks its state exactly".into(),
                ));
            };
            let p = belief::transition_probability(&mut self.model, &b, d.action, values)?;
            if p.is_nan() || p <= 0.0 {
                let s = self
                    .model
                    .state_vars
                    .iter()
                    .zip(values)
                    .map(|(v, &x)| format!("{}={}", v.name, v.values[x]))
                    .collect::<Vec<_>>()
                    .join(" ");
                return Err(BeliefError::ImpossibleObservation {
                    action: self.model.actions[d.action].name.clone(),
                    observation: format!("(next state) {s}"),
                }
                .into());
            }
            let nb = Belief::point(&mut self.model, values)?;
            self.belief = Some(Tracked::Exact(nb));
            self.state = Some(values.to_vec());
        } else {
            let allowed = match &self.model.constraints {
                Some(c) => {
                    if values.len() == self.model.obs_vars.len() && c.is_unobservable(values) {
                        return Err(ControlError::Unobservable(self.describe_obs(values)));
                    }
                    let n = self.model.actions.len();
                    let set = c.allowed_after(d.action, values, n);
                    (set.iter().any(|&x| !x)).then_some((set, d.action))
                }
                None => None,
            };
            let nb = match b {
                Tracked::Exact(b) if self.mode == BeliefMode::Auto => {
                    self.auto_update(b, d.action, values)?
                }
                Tracked::Exact(b) => {
                    // Events that passed unseen since the last perceived one.
                    let b = belief::unperceived_mixture(&mut self.model, &b, d.action)?;
                    Tracked::Exact(match &self.plan {
                        Some(p) => p.update(&mut self.model, &b, d.action, values)?,
                        None => belief::update(&mut self.model, &b, d.action, values)?,
                    })
                }
                // (a factored controller refuses models with unobservable
                // events at construction)
                Tracked::Factored(b) => {
                    let plan = match &self.fplan {
                        Some(p) => p,
                        None => self.fplan.insert(FactoredPlan::new(&mut self.model)?),
                    };
                    Tracked::Factored(plan.update(&mut self.model, &b, d.action, values)?.0)
                }
            };
            self.belief = Some(nb);
            self.allowed = allowed;
        }
        self.t += 1;
        self.pending = None;
        self.maybe_gc()?;
        Ok(())
    }

    /// MDP policies: records that the next state is `values` even when the
    /// model gives it probability zero (an intervention of a scripted run,
    /// [`crate::run::scenario`]), and moves to the next step. POMDP
    /// policies: the same as [`observe`](Self::observe).
    pub fn observe_intervened(&mut self, values: &[usize]) -> Result<(), ControlError> {
        if !self.is_mdp() {
            return self.observe(values);
        }
        self.action()?;
        let nb = Belief::point(&mut self.model, values)?;
        self.belief = Some(Tracked::Exact(nb));
        self.state = Some(values.to_vec());
        self.t += 1;
        self.pending = None;
        self.maybe_gc()?;
        Ok(())
    }

    /// The marginal of every state variable under the current belief.
    pub fn belief_marginals(&mut self) -> Result<Vec<Vec<f64>>, ControlError> {
        match self.belief.as_ref().ok_or(ControlError::NotStarted)? {
            Tracked::Exact(b) => {
                let b = *b;
                Ok(belief::marginals(&mut self.model, &b)?)
            }
            Tracked::Factored(b) => Ok(b.marginals.clone()),
        }
    }

    /// The update of an exact belief under `auto` on a large model: exact
    /// within a budget of [`factored::AUTO_MAX_UPDATE_BUILT`] node
    /// constructions, and while the result has at most
    /// [`factored::AUTO_MAX_BELIEF_NODES`] nodes; else factored from here on
    /// (the step from the marginals of `b`, or the marginals of the result).
    fn auto_update(
        &mut self,
        b: Belief,
        action: usize,
        values: &[usize],
    ) -> Result<Tracked, ControlError> {
        let start = self.model.mgr.built();
        self.model
            .mgr
            .set_build_limit(Some(start.saturating_add(factored::AUTO_MAX_UPDATE_BUILT)));
        let r = match &self.plan {
            Some(p) => p.update(&mut self.model, &b, action, values),
            None => belief::update(&mut self.model, &b, action, values),
        };
        self.model.mgr.set_build_limit(None);
        match r {
            Ok(nb) if self.model.mgr.node_count(nb.dd)? <= factored::AUTO_MAX_BELIEF_NODES => {
                Ok(Tracked::Exact(nb))
            }
            Ok(nb) => Ok(Tracked::Factored(FactoredBelief::from_joint(
                &mut self.model,
                nb.dd,
            )?)),
            Err(BeliefError::Add(AddError::BuildLimit { .. })) => {
                let fb = FactoredBelief::from_joint(&mut self.model, b.dd)?;
                let plan = match &self.fplan {
                    Some(p) => p,
                    None => self.fplan.insert(FactoredPlan::new(&mut self.model)?),
                };
                Ok(Tracked::Factored(
                    plan.update(&mut self.model, &fb, action, values)?.0,
                ))
            }
            Err(e) => Err(e.into()),
        }
    }

    /// `E_b[f_k]` under the current belief for every diagram of `fs`.
    fn values(&mut self, b: &Tracked, fs: &[Add]) -> Result<Vec<f64>, ControlError> {
        Ok(match b {
            Tracked::Exact(b) => belief::values_of(&self.model, b, fs)?,
            Tracked::Factored(b) => factored::values_of(&mut self.model, b, fs)?,
        })
    }

    /// Collects garbage now, keeping the belief and the policy.
    pub fn gc(&mut self) -> Result<(), ControlError> {
        let st = self.model.gc(&mut (&mut self.belief, &mut self.steps))?;
        self.gc_floor = st.nodes_after + st.leaves_after;
        Ok(())
    }

    fn maybe_gc(&mut self) -> Result<(), ControlError> {
        let st = self.model.mgr.stats();
        if st.nodes + st.leaves > 2 * self.gc_floor + GC_SLACK {
            self.gc()?;
        }
        Ok(())
    }

    fn choose(&mut self, b: &Tracked) -> Result<Decision, ControlError> {
        let t = self.t.min(self.steps.len() - 1);
        self.load_step(t)?;
        match &self.steps {
            Steps::Pomdp(s) => {
                let set = s[t].clone();
                let (ir, values) = self.ir_adjusted(b, &set)?;
                let allowed = self.allowed.as_ref().map(|(a, _)| a);
                let mut best = None;
                let mut best_v = f64::NEG_INFINITY;
                for (k, &x) in values.iter().enumerate() {
                    if allowed.is_some_and(|a| !a[set[k].action]) {
                        continue;
                    }
                    if best.is_none() || x > best_v {
                        best_v = x;
                        best = Some(k);
                    }
                }
                let held = self.is_held();
                let Some(best) = best else {
                    // No vector of an allowed action (a policy solved without
                    // the constraints): the held action, else the first allowed.
                    let (a, last) = self.allowed.as_ref().expect("restricted");
                    let action = if a[*last] {
                        *last
                    } else {
                        a.iter().position(|&x| x).unwrap_or(0)
                    };
                    return Ok(Decision {
                        action,
                        ir: self.fill_ir(b, &[])?,
                        value: f64::NAN,
                        held,
                    });
                };
                Ok(Decision {
                    action: set[best].action,
                    ir,
                    value: best_v,
                    held,
                })
            }
            Steps::Mdp(s) => {
                let (value, policy) = s[t];
                if let Some(state) = self.state.clone() {
                    let assign = self.assignment(&state);
                    let leaf = self.model.mgr.eval(policy, &assign)?;
                    let a = leaf.round();
                    if !(a >= 0.0 && a == leaf && (a as usize) < self.model.actions.len()) {
                        return Err(ControlError::BadPolicy(format!(
                            "policy leaf {leaf} is not an action index"
                        )));
                    }
                    let v = match value {
                        Some(value) => self.model.mgr.eval(value, &assign)?,
                        None => f64::NAN,
                    };
                    Ok(Decision {
                        action: a as usize,
                        ir: self.fill_ir(b, &[])?,
                        value: v,
                        held: false,
                    })
                } else {
                    let mut best = (0, f64::NEG_INFINITY);
                    for a in 0..self.model.actions.len() {
                        let q = self.mdp_q(b, a)?;
                        if q.is_nan() {
                            return Err(ControlError::BadPolicy(format!(
                                "step {t}: the policy file does not keep the value that \
                                 choosing under a belief needs (set the state instead)"
                            )));
                        }
                        if q > best.1 {
                            best = (a, q);
                        }
                    }
                    Ok(Decision {
                        action: best.0,
                        ir: self.fill_ir(b, &[])?,
                        value: best.1,
                        held: false,
                    })
                }
            }
        }
    }

    /// `E_b[R_a + gamma sum_{s'} T_a V_{t+1}(s')]` for an MDP policy (NaN
    /// when the file did not keep `V_{t+1}`).
    fn mdp_q(&mut self, b: &Tracked, a: usize) -> Result<f64, ControlError> {
        let Tracked::Exact(b) = b else {
            return Ok(f64::NAN);
        };
        if self.horizon.is_some_and(|h| self.t + 1 < h) {
            self.load_step((self.t + 1).min(self.steps.len() - 1))?;
        }
        let Steps::Mdp(s) = &self.steps else {
            return Ok(f64::NAN);
        };
        let next_value = match self.horizon {
            None => s[0].0,
            Some(h) if self.t + 1 < h => match s[(self.t + 1).min(s.len() - 1)].0 {
                Some(v) => Some(v),
                None => return Ok(f64::NAN),
            },
            Some(_) => None,
        };
        let reward = self.model.actions[a].reward;
        let r = belief::value_of(&mut self.model, b, reward)?;
        let Some(v) = next_value else {
            return Ok(r);
        };
        let prime = self.model.prime_map();
        let vp = self.model.mgr.rename(v, &prime)?;
        let mut factors = vec![b.dd];
        factors.extend_from_slice(&self.model.actions[a].cpts);
        factors.push(vp);
        let mut order = self.model.current_vars();
        order.extend(self.model.next_vars());
        let e = self.model.mgr.multiply_sum_out(&factors, &order)?;
        let e = self.model.mgr.constant_value(e)?.unwrap_or(f64::NAN);
        Ok(r + self.discount * e)
    }

    /// IR choices: the given ones, with missing entries (`usize::MAX`, or all when
    /// `given` is empty) set to the value of largest expected reward.
    fn fill_ir(&mut self, b: &Tracked, given: &[usize]) -> Result<Vec<usize>, ControlError> {
        let n = self.model.ir_factors.len();
        let mut out = Vec::with_capacity(n);
        for i in 0..n {
            let g = given.get(i).copied().unwrap_or(usize::MAX);
            if g != usize::MAX {
                out.push(g);
                continue;
            }
            let rewards = self.model.ir_factors[i].rewards.clone();
            let values = self.values(b, &rewards)?;
            out.push(prefer_null(
                &mut self.model.mgr,
                &self.model.ir_factors[i],
                &values,
            )?);
        }
        Ok(out)
    }

    /// Whether the constraints allow only the last action now.
    fn is_held(&self) -> bool {
        self.allowed
            .as_ref()
            .is_some_and(|(a, last)| a.iter().enumerate().all(|(b, &x)| x == (b == *last)))
    }

    /// The actions allowed now (every action when unconstrained).
    pub fn allowed_actions(&self) -> Vec<usize> {
        match &self.allowed {
            Some((a, _)) => (0..a.len()).filter(|&b| a[b]).collect(),
            None => (0..self.model.actions.len()).collect(),
        }
    }

    /// `var=value` pairs of a joint observation.
    fn describe_obs(&self, values: &[usize]) -> String {
        self.model
            .obs_vars
            .iter()
            .zip(values)
            .map(|(v, &x)| format!("{}={}", v.name, v.values.get(x).map_or("?", |s| s.as_str())))
            .collect::<Vec<_>>()
            .join(" ")
    }

    /// The IR choices at `b` and each vector's value with them:
    /// `E_b[alpha_k] - E_b[R_ir_k] + E_b[R_ir_b]` (a vector's IR choices that
    /// are unknown, `usize::MAX`, count as the belief's).
    fn ir_adjusted(
        &mut self,
        b: &Tracked,
        set: &[Vector],
    ) -> Result<(Vec<usize>, Vec<f64>), ControlError> {
        let alphas: Vec<Add> = set.iter().map(|v| v.alpha).collect();
        let mut values = self.values(b, &alphas)?;
        let ir = self.fill_ir(b, &[])?;
        for (f, &best) in ir.iter().enumerate() {
            let rewards = self.model.ir_factors[f].rewards.clone();
            let e = self.values(b, &rewards)?;
            for (x, v) in values.iter_mut().zip(set) {
                let own = v.ir[f];
                if own != usize::MAX && own != best {
                    *x += e[best] - e[own];
                }
            }
        }
        Ok((ir, values))
    }

    /// A full manager assignment with the current state variables set.
    fn assignment(&self, state: &[usize]) -> Vec<usize> {
        let mut a = vec![0usize; self.model.mgr.var_count()];
        for (sv, &x) in self.model.state_vars.iter().zip(state) {
            a[sv.var.index()] = x;
        }
        a
    }
}
