//! `sperseus solve`: options, progress display, policy and report output.

use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Duration;

use clap::Args;
use indicatif::{ProgressBar, ProgressStyle};

use crate::model::Model;
use crate::policy::{CheckpointWriter, Format, PolicyFile};
use crate::solve::dense_backup::BackupMode;
use crate::solve::mdp::{self, MdpOptions};
use crate::solve::perseus::{self, PerseusOptions, PerseusSolution};
use crate::solve::{Limits, ProgressEvent, Report, SeriesPoint, StopFlag};

/// Options of `sperseus solve`.
#[derive(Debug, Args)]
pub struct SolveArgs {
    /// The model file.
    pub model: PathBuf,
    /// Where to write the policy (written atomically).
    #[arg(short, long)]
    pub output: PathBuf,
    /// Encoding of the policy file: `ron` (text), `bin` (binary) or `zst`
    /// (zstd-compressed binary). Default: by the output's extension (`.ron`,
    /// `.bin`, `.zst`), else `zst`.
    #[arg(long)]
    pub format: Option<Format>,
    /// Write a JSON summary of the solve to this file.
    #[arg(long)]
    pub report: Option<PathBuf>,
    /// No progress display.
    #[arg(short, long)]
    pub quiet: bool,
    /// Stop after this many seconds (the best policy so far is written).
    #[arg(long, value_parser = parse_seconds)]
    pub time_limit: Option<f64>,
    /// Stop (writing the best policy so far) once the process's resident
    /// memory exceeds this many bytes: plain bytes or with a binary suffix
    /// (`4G`, `512M`, `100K`; K = 1024). Linux only (it reads
    /// `/proc/self/status`).
    #[arg(long, value_parser = crate::solve::parse_bytes)]
    pub max_memory: Option<u64>,
    /// Stop after this many iterations.
    #[arg(long)]
    pub iterations: Option<u64>,
    /// Convergence tolerance (default: the file's, else format.md's default).
    #[arg(long)]
    pub tolerance: Option<f64>,
    /// Override the file's discount factor (a warning is printed).
    #[arg(long)]
    pub discount: Option<f64>,
    /// Override the file's horizon (0: solve as an infinite-horizon problem).
    #[arg(long)]
    pub horizon: Option<u32>,
    /// MDPs: merge value leaves within this distance after each backup (APRICODD).
    #[arg(long)]
    pub max_error: Option<f64>,
    /// MDPs, with --max-error: merge within the same distance inside each
    /// backup too (every intermediate result of its eliminations), for models
    /// where one exact backup does not fit in memory; slower otherwise.
    #[arg(long, requires = "max_error")]
    pub merge_inside: bool,
    /// MDPs: solve only for the states reachable from the file's initial
    /// state (found first, step by step): smaller diagrams where many states
    /// cannot occur. Each step's value and policy are exact on the states its
    /// decision can meet, unspecified elsewhere; the report's value statistics
    /// are over the first decision's states.
    #[arg(long)]
    pub reachable: bool,
    /// POMDPs: seed of every random choice.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// POMDPs: belief-sampling rounds.
    #[arg(long)]
    pub rounds: Option<usize>,
    /// POMDPs: belief points per round.
    #[arg(long)]
    pub beliefs: Option<usize>,
    /// POMDPs: most alpha vectors per set.
    #[arg(long)]
    pub max_vectors: Option<usize>,
    /// POMDPs: steps of a belief-sampling episode.
    #[arg(long)]
    pub episode_length: Option<usize>,
    /// POMDPs: probability of a random action while sampling beliefs.
    #[arg(long)]
    pub explore: Option<f64>,
    /// POMDPs: most belief points per round from bound-guided trials toward the
    /// initial belief, on models that have them (small or sparse ones, see the
    /// README); default a quarter of `--beliefs`, 0 for none.
    #[arg(long)]
    pub trials: Option<usize>,
    /// POMDPs: whether each round backs up the points of the rounds before it
    /// too, as SARSOP keeps its sampled beliefs (`true`), or only its own
    /// (`false`, as Symbolic Perseus); default: kept on the models that have
    /// bound-guided trials.
    #[arg(long)]
    pub keep_points: Option<bool>,
    /// Finite-horizon POMDPs cut short (time or iteration limit): whether the
    /// decisions without point backups are completed by backups at the
    /// beliefs of QMDP episodes, written where those episodes find them at
    /// least as good as QMDP (the reported value is then the written
    /// policy's), or act as QMDP does (`false`, the default: the episodes and
    /// the time kept for them cost point backups; see the README).
    #[arg(long)]
    pub complete_cut: Option<bool>,
    /// Finite-horizon POMDPs: whether simulated episodes choose the vector
    /// sets written (`true`, the default): for a solve cut short, QMDP's
    /// vectors or a solved set reused at the decisions without point
    /// backups; for a complete one, QMDP's vectors at its first decisions
    /// where they do clearly better than its plans. `false` writes the
    /// floor, or the plans whose value V(b0) bounds.
    #[arg(long)]
    pub select_fill: Option<bool>,
    /// Threads, each with its own copy of the model's diagrams: MDP value
    /// iteration (and a POMDP's QMDP bound) splits each backup's actions among
    /// them (dense backups share their tables, without copies); Perseus with
    /// exact strategies (infinite horizon) splits the back-projections of new
    /// vectors into diagrams (dense-table ones, for small models, stay on the
    /// solver's thread); finite-horizon Perseus with predictive or dense-table
    /// strategies splits each step's point backups (once a step takes 20 ms)
    /// and, on small models, its dense back-projections; infinite-horizon point backups run on one. POMDP
    /// policies are the same for any thread count; an MDP's can differ where
    /// Q-values equal up to rounding break ties. `--max-nodes` applies to each
    /// thread. Default: one per core (at most 4) for POMDPs, 1 for MDPs, so
    /// that a file's policy is the same on every machine.
    #[arg(long)]
    pub threads: Option<usize>,
    /// POMDPs: continue from the vectors of this policy file.
    #[arg(long)]
    pub resume: Option<PathBuf>,
    /// POMDPs: how backups choose observation strategies. `exact` back-projects
    /// every vector (diagrams over state and observation variables); `predictive`
    /// grows a probability-ordered tree over observation variables from predicted
    /// beliefs; `auto` is predictive above 64 joint observations or from 128
    /// states, when the model allows it (observation functions of next-state
    /// variables, no synchronic arcs).
    #[arg(long, value_enum, default_value_t = StrategyArg::Auto)]
    pub strategy_search: StrategyArg,
    /// Stop (writing the best policy so far) when the diagrams reach this many
    /// nodes plus leaves.
    #[arg(long, default_value_t = crate::solve::DEFAULT_MAX_NODES)]
    pub max_nodes: usize,
    /// MDPs: how backups are computed. `diagrams` keeps every function a
    /// diagram; `dense` computes each action's regression, the maximum and the
    /// policy on arrays over the states (at most 2^22 of them) and makes
    /// diagrams of the new value and policy only; `auto` uses diagrams, and
    /// moves to dense backups once a diagram backup costs more work than a
    /// dense one would.
    #[arg(long, value_enum, default_value_t = BackupArg::Auto)]
    pub backups: BackupArg,
    /// POMDPs with action constraints: solve as if there were none (plain
    /// Perseus), to compare with the constraint-compliant policy; `run` and
    /// `simulate` still enforce the model's constraints.
    #[arg(long)]
    pub ignore_constraints: bool,
    /// POMDPs: stop once the upper bound at the initial belief is this close
    /// to the lower bound: an absolute gap (`0.5`) or a relative one (`1%`).
    #[arg(long, value_parser = parse_gap)]
    pub target_gap: Option<perseus::TargetGap>,
}

/// Parses `--time-limit`: a finite number of seconds, at least 0, that a
/// duration can hold.
fn parse_seconds(s: &str) -> Result<f64, String> {
    let t: f64 = s.trim().parse().map_err(|_| {
        format!("`{s}` is not a number of seconds: expected a number like `60` or `2.5`")
    })?;
    if !(t >= 0.0 && t.is_finite()) || Duration::try_from_secs_f64(t).is_err() {
        return Err(format!(
            "`{s}`: the time limit must be a finite number of seconds >= 0"
        ));
    }
    Ok(t)
}

/// `G` (absolute) or `G%` (relative), G >= 0.
fn parse_gap(s: &str) -> Result<perseus::TargetGap, String> {
    let (num, rel) = match s.strip_suffix('%') {
        Some(n) => (n, true),
        None => (s, false),
    };
    let g: f64 = num
        .trim()
        .parse()
        .map_err(|_| format!("`{s}` is not a gap: expected a number like `0.5` or `1%`"))?;
    if !(g >= 0.0 && g.is_finite()) {
        return Err(format!("`{s}`: the gap must be a finite number >= 0"));
    }
    Ok(if rel {
        perseus::TargetGap::Relative(g / 100.0)
    } else {
        perseus::TargetGap::Absolute(g)
    })
}

/// Values of `--backups`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum BackupArg {
    /// Diagrams until a backup costs more than a dense one.
    Auto,
    /// Always diagrams.
    Diagrams,
    /// Always dense tables.
    Dense,
}

impl From<BackupArg> for BackupMode {
    fn from(a: BackupArg) -> Self {
        match a {
            BackupArg::Auto => BackupMode::Auto,
            BackupArg::Diagrams => BackupMode::Diagrams,
            BackupArg::Dense => BackupMode::Dense,
        }
    }
}

/// Values of `--strategy-search`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum StrategyArg {
    /// Exact back-projections.
    Exact,
    /// Predicted beliefs on an observation tree.
    Predictive,
    /// Predictive above 64 joint observations, or from 128 states when states
    /// times joint observations exceed 1024 (when the model allows it); on
    /// models with sparse flat tables (and no IR or constraints), tables instead.
    Auto,
    /// Exact strategies on sparse flat tables of the joint states (infinite
    /// horizons, at most 16,384 states).
    Tables,
}

impl From<StrategyArg> for perseus::StrategySearch {
    fn from(a: StrategyArg) -> Self {
        match a {
            StrategyArg::Exact => perseus::StrategySearch::Exact,
            StrategyArg::Predictive => perseus::StrategySearch::Predictive,
            StrategyArg::Auto => perseus::StrategySearch::Auto,
            StrategyArg::Tables => perseus::StrategySearch::Tables,
        }
    }
}

impl SolveArgs {
    /// The encoding of the policy file.
    fn output_format(&self) -> Format {
        self.format
            .unwrap_or_else(|| Format::for_path(&self.output))
    }

    /// The options as given, as `name=value` pairs: what the policy file
    /// records (`solver.options`) for reproducibility.
    /// [`options_list`](Self::options_list) for an MDP solve: with the
    /// thread count when more than one, since an MDP's policy can differ with
    /// it where Q-values equal up to rounding break ties.
    pub fn mdp_options_list(&self) -> Vec<(String, String)> {
        let mut v = self.options_list();
        if let Some(t) = self.threads.filter(|&t| t > 1) {
            v.push(("threads".to_string(), t.to_string()));
        }
        v
    }

    pub fn options_list(&self) -> Vec<(String, String)> {
        let mut v = Vec::new();
        let mut put = |k: &str, x: Option<String>| {
            if let Some(x) = x {
                v.push((k.to_string(), x));
            }
        };
        put("time_limit", self.time_limit.map(|x| x.to_string()));
        put("max_memory", self.max_memory.map(|x| x.to_string()));
        put("iterations", self.iterations.map(|x| x.to_string()));
        put("tolerance", self.tolerance.map(|x| x.to_string()));
        put("discount", self.discount.map(|x| x.to_string()));
        put("horizon", self.horizon.map(|x| x.to_string()));
        put("max_error", self.max_error.map(|x| x.to_string()));
        put(
            "merge_inside",
            self.merge_inside.then(|| "true".to_string()),
        );
        put("reachable", self.reachable.then(|| "true".to_string()));
        // Not `threads`: every thread count gives a POMDP the same policy
        // (an MDP's is recorded by `mdp_options_list`).
        put("seed", Some(self.seed.to_string()));
        put("rounds", self.rounds.map(|x| x.to_string()));
        put("beliefs", self.beliefs.map(|x| x.to_string()));
        put("max_vectors", self.max_vectors.map(|x| x.to_string()));
        put("episode_length", self.episode_length.map(|x| x.to_string()));
        put("explore", self.explore.map(|x| x.to_string()));
        put("trials", self.trials.map(|x| x.to_string()));
        put("keep_points", self.keep_points.map(|x| x.to_string()));
        put("complete_cut", self.complete_cut.map(|x| x.to_string()));
        put("select_fill", self.select_fill.map(|x| x.to_string()));
        if self.backups != BackupArg::Auto {
            put(
                "backups",
                Some(format!("{:?}", self.backups).to_lowercase()),
            );
        }
        put(
            "target_gap",
            self.target_gap.map(|g| match g {
                perseus::TargetGap::Absolute(x) => x.to_string(),
                perseus::TargetGap::Relative(x) => format!("{}%", x * 100.0),
            }),
        );
        put(
            "ignore_constraints",
            self.ignore_constraints.then(|| "true".to_string()),
        );
        if self.strategy_search != StrategyArg::Auto {
            put(
                "strategy_search",
                Some(format!("{:?}", self.strategy_search).to_lowercase()),
            );
        }
        v
    }

    /// The limits of the solve: the time limit, the stop flag, and (MDPs) the
    /// iteration limit; for POMDPs `--iterations` is Perseus' own budget
    /// ([`PerseusOptions::iterations`]), not a limit.
    pub fn limits(&self, stop: StopFlag, pomdp: bool) -> Limits {
        Limits {
            time_limit: self.time_limit.map(Duration::from_secs_f64),
            max_iterations: if pomdp { None } else { self.iterations },
            stop,
            max_memory: self.max_memory,
        }
    }

    /// The options of an MDP solve.
    pub fn mdp_options(&self) -> MdpOptions {
        MdpOptions {
            discount: self.discount,
            horizon: self.horizon.map(|h| if h == 0 { None } else { Some(h) }),
            tolerance: self.tolerance,
            max_error: self.max_error,
            merge_inside: self.merge_inside,
            threads: self.threads.unwrap_or(1),
            backups: self.backups.into(),
            kept_value_nodes: None,
            reachable: self.reachable,
            q_functions: false,
        }
    }

    /// The first MDP-only flag given (an error for a POMDP).
    pub fn mdp_only_flag(&self) -> Option<&'static str> {
        [
            ("--max-error", self.max_error.is_some()),
            ("--merge-inside", self.merge_inside),
            ("--reachable", self.reachable),
            ("--backups", self.backups != BackupArg::Auto),
        ]
        .into_iter()
        .find_map(|(flag, given)| given.then_some(flag))
    }

    /// The options of a POMDP solve, without `resume` (the caller reads
    /// `--resume`'s file).
    pub fn perseus_options(&self) -> PerseusOptions {
        let d = PerseusOptions::default();
        PerseusOptions {
            seed: self.seed,
            rounds: self.rounds.unwrap_or(d.rounds),
            iterations: self.iterations.unwrap_or(d.iterations),
            beliefs: self.beliefs.unwrap_or(d.beliefs),
            max_vectors: self.max_vectors.unwrap_or(d.max_vectors),
            episode_length: self.episode_length.unwrap_or(d.episode_length),
            explore: self.explore.unwrap_or(d.explore),
            trials: self.trials,
            keep_points: self.keep_points,
            complete_cut: self.complete_cut.unwrap_or(d.complete_cut),
            select_fill: self.select_fill.unwrap_or(d.select_fill),
            tolerance: self.tolerance,
            discount: self.discount,
            horizon: self.horizon.map(|h| if h == 0 { None } else { Some(h) }),
            strategy_search: self.strategy_search.into(),
            threads: self.threads.unwrap_or_else(default_pomdp_threads),
            ignore_constraints: self.ignore_constraints,
            target_gap: self.target_gap,
            ..d
        }
    }
}

/// The default `--threads` of a POMDP solve: one per core, at most
/// [`MOST_DEFAULT_THREADS`] (each thread holds a copy of the model's
/// diagrams). A POMDP's policy does not depend on it.
pub fn default_pomdp_threads() -> usize {
    std::thread::available_parallelism()
        .map_or(1, std::num::NonZeroUsize::get)
        .min(MOST_DEFAULT_THREADS)
}

/// The most threads a POMDP solve takes by default.
pub const MOST_DEFAULT_THREADS: usize = 4;

/// A spinner on a terminal, nothing otherwise (or with `--quiet`).
pub struct Progress {
    bar: Option<ProgressBar>,
}

impl Progress {
    /// A display for a solve.
    pub fn new(quiet: bool) -> Self {
        if quiet {
            return Progress { bar: None };
        }
        let bar = ProgressBar::new_spinner();
        bar.set_style(
            ProgressStyle::with_template("{spinner} [{elapsed_precise}] {msg}")
                .expect("valid template"),
        );
        bar.enable_steady_tick(Duration::from_millis(200));
        Progress { bar: Some(bar) }
    }

    /// Shows an event.
    pub fn show(&self, e: &ProgressEvent) {
        if let Some(b) = &self.bar {
            b.set_message(format!(
                "iteration {}  error {:.3e}  value {} nodes  policy {}  {:.1}s {}",
                e.iteration, e.bellman_error, e.value_nodes, e.policy_nodes, e.elapsed, e.note
            ));
        }
    }

    /// Removes the display.
    pub fn finish(&self) {
        if let Some(b) = &self.bar {
            b.finish_and_clear();
        }
    }
}

/// Runs `sperseus solve`.
pub fn run(args: SolveArgs) -> ExitCode {
    let mut model = match super::load_model(&args.model) {
        Ok(m) => m,
        Err(code) => return code,
    };
    if let Some(g) = args.discount {
        if g != model.discount {
            eprintln!(
                "warning: solving with discount {g} instead of the file's {}",
                model.discount
            );
        }
    }
    if args.max_memory.is_some() && crate::solve::resident_memory().is_none() {
        eprintln!("error: --max-memory needs the resident memory of /proc/self/status (Linux)");
        return ExitCode::from(2);
    }
    let stop = StopFlag::new();
    stop.install_ctrlc();
    model.mgr.set_node_limit(Some(args.max_nodes));
    let limits = args.limits(stop, model.is_pomdp());
    if model.is_pomdp() {
        return run_pomdp(args, model, limits);
    }
    let opts = args.mdp_options();
    let progress = Progress::new(args.quiet);
    let start = std::time::Instant::now();
    let mut series = Vec::new();
    let result = mdp::solve(&mut model, &opts, &limits, &mut |e| {
        series.push(SeriesPoint::of(e));
        progress.show(e)
    });
    progress.finish();
    let sol = match result {
        Ok(s) => s,
        Err(e) => {
            eprintln!("error: {e}");
            return ExitCode::FAILURE;
        }
    };
    let seconds = start.elapsed().as_secs_f64();
    // The report may need a few new nodes even when the solve hit the limit.
    model.mgr.set_node_limit(None);
    let file = match sol.to_policy(&model, args.mdp_options_list()) {
        Ok(f) => f,
        Err(e) => {
            eprintln!("error: {e}");
            return ExitCode::FAILURE;
        }
    };
    if let Err(e) = file.write_as(&args.output, args.output_format()) {
        eprintln!("error: {e}");
        return ExitCode::FAILURE;
    }
    let report = match sol.report(&mut model, seconds) {
        Ok(r) => Report { series, ..r },
        Err(e) => {
            eprintln!("error: {e}");
            return ExitCode::FAILURE;
        }
    };
    if let Some(path) = &args.report {
        let text = serde_json::to_string_pretty(&report).expect("serialisable") + "\n";
        if let Err(e) = crate::policy::write_atomic(path, text.as_bytes()) {
            eprintln!("error: {e}");
            return ExitCode::FAILURE;
        }
    }
    if !args.quiet {
        eprintln!(
            "{}: {} iterations, Bellman error {:.3e}, value {} nodes, policy {} nodes, V(init) {:.6}, {:.2}s; policy written to {}",
            report.stop_reason,
            report.iterations,
            report.bellman_error,
            report.value_nodes,
            report.policy_nodes,
            report.initial_value,
            seconds,
            args.output.display()
        );
    }
    ExitCode::SUCCESS
}

fn run_pomdp(args: SolveArgs, mut model: Model, limits: Limits) -> ExitCode {
    if let Some(flag) = args.mdp_only_flag() {
        eprintln!(
            "error: {flag} applies to MDPs only, and {} is a POMDP",
            args.model.display()
        );
        return ExitCode::from(2);
    }
    let mut opts = args.perseus_options();
    if let Some(path) = &args.resume {
        let start = PolicyFile::read(path).and_then(|p| p.check_model(&model).map(|()| p));
        match start {
            Ok(p) => opts.resume = Some(p),
            Err(e) => {
                eprintln!("error: cannot resume from {}: {e}", path.display());
                return ExitCode::from(2);
            }
        }
    }
    let progress = Progress::new(args.quiet);
    let start = std::time::Instant::now();
    let options = args.options_list();
    // Written after an iteration at most every CHECKPOINT_INTERVAL, so a killed
    // solve keeps a recent policy; the solver hands each file to a writer
    // thread and goes on (writing is serialisation and I/O).
    let writer = CheckpointWriter::start_as(args.output.clone(), args.output_format());
    let mut build_error = None;
    let mut series = Vec::new();
    let result = perseus::solve(
        &mut model,
        &opts,
        &limits,
        &mut |e| {
            series.push(SeriesPoint::of(e));
            progress.show(e)
        },
        &mut |model, sol| {
            if !writer.due() {
                return;
            }
            match sol.to_policy(model, options.clone()) {
                Ok(f) => writer.send(f),
                Err(e) => build_error = Some(e.to_string()),
            }
        },
    );
    progress.finish();
    // Every checkpoint is on disk (or failed) before the final one is written.
    let write_error = build_error.or(writer.finish());
    if let Some(e) = write_error {
        eprintln!("error: {e}");
        return ExitCode::FAILURE;
    }
    let sol = match result {
        Ok(s) => s,
        Err(e) => {
            eprintln!("error: {e}");
            return ExitCode::FAILURE;
        }
    };
    let seconds = start.elapsed().as_secs_f64();
    model.mgr.set_node_limit(None);
    match sol
        .to_policy(&model, args.options_list())
        .and_then(|f| f.write_as(&args.output, args.output_format()))
    {
        Ok(()) => {}
        Err(e) => {
            eprintln!("error: {e}");
            return ExitCode::FAILURE;
        }
    }
    let report = match sol.report(&mut model, seconds) {
        Ok(r) => Report { series, ..r },
        Err(e) => {
            eprintln!("error: {e}");
            return ExitCode::FAILURE;
        }
    };
    if let Some(path) = &args.report {
        let text = serde_json::to_string_pretty(&report).expect("serialisable") + "\n";
        if let Err(e) = crate::policy::write_atomic(path, text.as_bytes()) {
            eprintln!("error: {e}");
            return ExitCode::FAILURE;
        }
    }
    if !args.quiet {
        let bounds = match (report.upper_bound, report.relative_gap) {
            (Some(u), Some(g)) => format!(
                ", upper bound {u:.6} ({}), gap {:.3}%",
                report.upper_bound_kind.as_deref().unwrap_or("?"),
                100.0 * g
            ),
            _ => String::new(),
        };
        eprintln!(
            "{}: {} iterations, {} vectors ({} nodes), {} belief points, V(b0) {:.6}{bounds}, {:.2}s; policy written to {}",
            report.stop_reason,
            report.iterations,
            set_len(&sol),
            report.value_nodes,
            sol.belief_points,
            report.initial_value,
            seconds,
            args.output.display()
        );
        if let Some(p) = &report.plateau {
            eprintln!("note: {p}");
        }
        if let Some(n) = report.written_value_beliefs {
            eprintln!(
                "note: V(b0) is the exact value of the policy written (its whole tree of \
                 observations, {n} beliefs)"
            );
        } else if let Some(e) = report.selection.as_ref().map(|s| s.estimate) {
            eprintln!(
                "note: V(b0) bounds the optimum; the policy written is estimated at {:.6} \
                 (standard error {:.6}, the {} episodes of `simulate --seed {}`) and is at \
                 least {:.6} with {}% confidence",
                e.mean,
                e.standard_error,
                e.episodes,
                e.seed,
                e.lower_bound.value,
                100.0 * e.lower_bound.confidence
            );
        }
    }
    ExitCode::SUCCESS
}

fn set_len(sol: &PerseusSolution) -> usize {
    sol.steps[0].len()
}
