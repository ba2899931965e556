//! The solver's options, and the thresholds (measured) that pick its strategy
//! search and its dense-table paths.

/// Default of [`PerseusOptions::shared_step`] (measured on Tiger, 100 points,
/// horizon 10: 0.60 s on one thread, 0.68 s on two with every step shared).
pub const SHARED_STEP: std::time::Duration = std::time::Duration::from_millis(20);

/// Options of the POMDP solver (defaults: the reference's, see `Default`).
#[derive(Clone, Debug)]
pub struct PerseusOptions {
    /// Seed of every random choice.
    pub seed: u64,
    /// Belief-sampling rounds.
    pub rounds: usize,
    /// Perseus iterations in all (over every round).
    pub iterations: u64,
    /// Belief points per round.
    pub beliefs: usize,
    /// Most alpha vectors kept per set.
    pub max_vectors: usize,
    /// Steps of a sampling episode.
    pub episode_length: usize,
    /// Probability of a uniformly random action while sampling.
    pub explore: f64,
    /// Most belief points per round from bound-guided trials, on models that
    /// have them (`None`: a quarter of `beliefs`; `0`: none).
    pub trials: Option<usize>,
    /// Whether a round's points join those of the rounds before it (`None`:
    /// on the models that have bound-guided trials, see `exploration`).
    pub keep_points: Option<bool>,
    /// Finite horizons cut short: whether the decisions left without point
    /// backups are completed with backups at few points, so that the value
    /// reported is the written policy's (see `completion`); else (the
    /// default) they act as QMDP does (the floor).
    pub complete_cut: bool,
    /// Finite horizons: whether simulated episodes choose the sets written
    /// (see `selection`): a cut solve's fill, and QMDP's vectors at a
    /// complete solve's first decisions where they act clearly better; else
    /// the floor, or the solve's own plans.
    pub select_fill: bool,
    /// Probability that a sampling episode follows the QMDP policy at a sampled
    /// true state (otherwise the current alpha-vector policy).
    pub qmdp_episodes: f64,
    /// Improvement threshold of the stopping rule (default: the model's).
    pub tolerance: Option<f64>,
    /// Iterations without improvement above the tolerance that end a round.
    pub patience: u64,
    /// Override the discount.
    pub discount: Option<f64>,
    /// Override the horizon (`Some(None)`: infinite).
    pub horizon: Option<Option<u32>>,
    /// Leaf-merging tolerance for new vectors, relative to the value range
    /// (`0` disables merging).
    pub merge: f64,
    /// A policy of this model to resume from: its vectors replace the pure
    /// strategies (stationary POMDP policies only).
    pub resume: Option<crate::policy::PolicyFile>,
    /// How backups choose observation strategies.
    pub strategy_search: StrategySearch,
    /// Threads for the QMDP bound's value iteration, with exact strategies
    /// and an infinite horizon for the back-projections of new vectors, and
    /// with a finite horizon for each step's point backups (infinite-horizon
    /// point backups use one); see the `workers` module. The policy is the
    /// same for any thread count.
    pub threads: usize,
    /// Finite horizons on threads: a step's point backups are shared with the
    /// worker threads when the step before took at least this long (below
    /// it, sending the set costs more than the threads save).
    pub shared_step: std::time::Duration,
    /// Solve a model with action constraints as if it had none (to compare a
    /// constraint-compliant policy with an unconstrained one run under them).
    pub ignore_constraints: bool,
    /// Stop once the upper bound is this close to the lower bound at `b0`.
    pub target_gap: Option<TargetGap>,
}

/// A target for the gap between the bounds at the initial belief.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum TargetGap {
    /// `upper - lower <= g`.
    Absolute(f64),
    /// `upper - lower <= g * max(|upper|, |lower|)` (`g` a fraction: `1%` is 0.01).
    Relative(f64),
}

impl TargetGap {
    /// Whether the gap `(absolute, relative)` meets the target.
    pub fn met(self, gap: (f64, f64)) -> bool {
        match self {
            TargetGap::Absolute(g) => gap.0 <= g,
            TargetGap::Relative(g) => gap.1 <= g,
        }
    }
}

/// How a backup chooses its observation strategy.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum StrategySearch {
    /// Exact: back-project every vector through every action (a diagram over
    /// state and observation variables), then an observation decision tree.
    Exact,
    /// By predicted factored beliefs on a probability-ordered observation tree
    /// (never a diagram over observations; see the `predictive` module).
    Predictive,
    /// Predictive when the model allows it and has more than
    /// [`AUTO_PREDICTIVE_OBSERVATIONS`] joint observations, or at least
    /// [`AUTO_PREDICTIVE_STATES`] states and more than [`AUTO_EXACT_ENTRIES`]
    /// states times joint observations; else exact.
    #[default]
    Auto,
    /// Exact strategies on the sparse flat tables, without back-projection
    /// diagrams (models with flat tables, an infinite horizon and no action
    /// constraints; see the `table_backup` module). Auto uses them where it
    /// would choose predictive strategies on a model whose tables are sparse.
    Tables,
}

/// Joint observation count above which [`StrategySearch::Auto`] is predictive.
pub const AUTO_PREDICTIVE_OBSERVATIONS: u128 = 64;

/// Up to this many joint observations, exact strategies are searched on dense
/// tables over the observations: per vector `E_b[g_ak(., o)]` for every joint
/// `o`, then the best vector per `o`. Above it, the search splits only where the
/// diagrams do (an observation decision tree, [`add::Manager::sum_of_max_combination`]).
pub const TABLE_OBSERVATIONS: u128 = 64;

/// Up to this many states times joint observations, exact strategies also keep
/// every back-projection as a dense table, and `E_b[g_ak(., o)]` is a sum over
/// the states of nonzero probability at `b`.
pub const TABLE_ENTRIES: u128 = 1 << 13;

/// State count from which [`StrategySearch::Auto`] is predictive (unless the
/// states times joint observations are at most [`AUTO_EXACT_ENTRIES`]).
/// Measured with diagram back-projections (CPU s, V(b0), exact vs predictive):
/// cycle4 (16 states) 2.0 s 43.48 vs 1.0 s 43.25; 3legs4 (16) 2.0 s 54.84 vs
/// 1.4 s 54.78; cycle7 (128) 17-23 s 60.95 vs 9.3 s 60.92; 3legs7 (128) 37-41 s
/// 74.09 vs 21 s 74.13; robot, patrol and tiger equal.
pub const AUTO_PREDICTIVE_STATES: u128 = 128;

/// Up to this many states times joint observations, [`StrategySearch::Auto`]
/// is exact: back-projections are dense tables ([`TABLE_ENTRIES`]), cheap at
/// this size. Measured (wall s, V(b0), exact vs predictive, default options):
/// cycle7 (128 x 2) 2.4 s 60.951 vs 3.1 s 60.924; 3legs7 (128 x 2) 3.1 s 74.170
/// vs 3.6 s 73.833; cycle10 (1024 x 2) 15.1 s 79.084 vs 13.9 s 79.380; 3legs10
/// (1024 x 2) 22.9 s 91.706 vs 28.9 s 92.124.
pub const AUTO_EXACT_ENTRIES: u128 = 1024;

impl Default for PerseusOptions {
    fn default() -> Self {
        PerseusOptions {
            seed: 1,
            rounds: 5,
            iterations: 150,
            beliefs: 100,
            max_vectors: 100,
            episode_length: 50,
            explore: 0.4,
            trials: None,
            keep_points: None,
            complete_cut: false,
            select_fill: true,
            qmdp_episodes: 0.5,
            tolerance: None,
            patience: 5,
            discount: None,
            horizon: None,
            merge: 1e-6,
            resume: None,
            strategy_search: StrategySearch::Auto,
            threads: 1,
            ignore_constraints: false,
            target_gap: None,
            shared_step: SHARED_STEP,
        }
    }
}
