//! `sperseus simulate`: seeded simulation of a policy (exact or factored belief
//! tracking, `--belief`).

use std::path::{Path, PathBuf};
use std::process::ExitCode;

use clap::Args;
use indicatif::{ProgressBar, ProgressStyle};

use crate::policy::PolicyFile;
use crate::run::controller::Controller;
use crate::run::factored::BeliefMode;
use crate::run::scenario::{self, RunStats, Scenario, Scripted};
use crate::run::simulate::{self, SimError, SimHooks, SimOptions};
use crate::run::trace::TraceWriter;
use crate::solve::StopFlag;

/// Options of `sperseus simulate`.
#[derive(Debug, Args)]
pub struct SimulateArgs {
    /// The model file.
    pub model: PathBuf,
    /// The policy file (solved for this model).
    pub policy: PathBuf,
    /// Number of episodes.
    #[arg(long, default_value_t = 1000)]
    pub episodes: u64,
    /// Steps per episode (finite-horizon policies stop at their horizon; default
    /// the scenario's `steps`, else 100). At least 1.
    #[arg(long, value_parser = clap::value_parser!(u64).range(1..))]
    pub steps: Option<u64>,
    /// Seed of every random draw (same seed, same output).
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Print one JSON object instead of text.
    #[arg(long)]
    pub json: bool,
    /// Write every step to this file: CSV if it ends in `.csv`, else JSON lines.
    #[arg(long)]
    pub trace: Option<PathBuf>,
    /// A scenario file (RON, or JSON when it ends in `.json`): known initial
    /// values, scripted true state, end actions, belief watches.
    #[arg(long)]
    pub scenario: Option<PathBuf>,
    /// Watch a belief: `VAR=VALUE:THRESHOLD[:ACTION]` measures the steps from a
    /// switch of VAR's true value to VALUE until b(VAR=VALUE) > THRESHOLD, and
    /// from there to ACTION (repeatable; added to the scenario's).
    #[arg(long)]
    pub detect: Vec<String>,
    /// End an episode once this action is taken (repeatable; added to the
    /// scenario's `end`).
    #[arg(long)]
    pub end: Vec<String>,
    /// No progress display (it is shown on a terminal only, never with `--json`).
    #[arg(short, long)]
    pub quiet: bool,
    /// Online lookahead (its draws are seeded from `--seed`).
    #[command(flatten)]
    pub lookahead: super::lookahead::LookaheadArgs,
    /// How the controller tracks the belief.
    #[arg(long, value_enum, default_value_t = BeliefArg::Auto)]
    pub belief: BeliefArg,
}

/// `--belief` of `simulate` and `run`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum BeliefArg {
    /// The exact joint belief, one decision diagram.
    Exact,
    /// A product of per-variable marginals: approximate, and never a joint
    /// diagram (for large models).
    Factored,
    /// Exact on models of at most 512 states and on those with unobservable
    /// events; larger ones start each episode exact and move to factored once
    /// the exact belief grows or its update gets costly.
    Auto,
}

impl From<BeliefArg> for BeliefMode {
    fn from(b: BeliefArg) -> BeliefMode {
        match b {
            BeliefArg::Exact => BeliefMode::Exact,
            BeliefArg::Factored => BeliefMode::Factored,
            BeliefArg::Auto => BeliefMode::Auto,
        }
    }
}

/// The exit code of a simulation stopped by Ctrl-C (128 + SIGINT, as a shell
/// reports a command ended by it); the statistics of the episodes completed
/// are printed first.
pub const INTERRUPTED: u8 = 130;

/// Ctrl-C: the first sets `stop` (the simulation ends after the current
/// episode), a second ends the process at once.
fn install_ctrlc(stop: &StopFlag) {
    let stop = stop.clone();
    let _ = ctrlc::set_handler(move || {
        if stop.is_set() {
            eprintln!("interrupted twice: quitting without statistics");
            std::process::exit(i32::from(INTERRUPTED));
        }
        stop.stop();
    });
}

/// A bar of episodes on a terminal (hidden elsewhere), with the mean
/// discounted return so far.
fn episode_bar(episodes: u64) -> ProgressBar {
    let bar = ProgressBar::new(episodes);
    bar.set_style(
        ProgressStyle::with_template(
            "{bar:24} {pos}/{len} episodes [{elapsed_precise}<{eta}] {msg}",
        )
        .expect("valid template"),
    );
    bar
}

/// Loads a model and a policy into a [`Controller`] tracking the belief as
/// `mode` says, printing errors.
pub fn load_controller(
    model: &Path,
    policy: &Path,
    mode: BeliefMode,
) -> Result<Controller, ExitCode> {
    let m = super::load_model(model)?;
    let p = match PolicyFile::read(policy) {
        Ok(p) => p,
        Err(e) => {
            eprintln!("error: {e}");
            return Err(ExitCode::from(2));
        }
    };
    match Controller::with_belief(m, &p, mode) {
        Ok(c) => Ok(c),
        Err(e) => {
            eprintln!("error: {e}");
            Err(ExitCode::from(2))
        }
    }
}

/// The script of a run: the scenario file's, or a plain one, with the
/// command line's watches and end actions.
fn script_of(args: &SimulateArgs, ctrl: &Controller) -> Result<Option<Scripted>, ExitCode> {
    let model = ctrl.model();
    let mut script = match &args.scenario {
        Some(path) => {
            let checked = Scenario::load(path)
                .and_then(|(s, src)| Scripted::new(&s, &src, model, args.steps));
            match checked {
                Ok(s) => Some(s),
                Err(d) => {
                    eprint!("{}", super::render(&d));
                    return Err(ExitCode::from(2));
                }
            }
        }
        None if !args.detect.is_empty() || !args.end.is_empty() => {
            Some(Scripted::plain(model, args.steps.unwrap_or(100)))
        }
        None => None,
    };
    if let Some(s) = script.as_mut() {
        for d in &args.detect {
            match scenario::parse_detect(model, d) {
                Ok(r) => s.detect.push(r),
                Err(e) => {
                    eprintln!("error: {e}");
                    return Err(ExitCode::from(2));
                }
            }
        }
        for a in &args.end {
            match model.action_index(a) {
                Some(i) => s.add_end(i),
                None => {
                    eprintln!("error: --end {a}: the model has no action `{a}`");
                    return Err(ExitCode::from(2));
                }
            }
        }
    }
    Ok(script)
}

/// Runs `sperseus simulate`.
pub fn run(args: SimulateArgs) -> ExitCode {
    let mut ctrl = match load_controller(&args.model, &args.policy, args.belief.into()) {
        Ok(c) => c,
        Err(code) => return code,
    };
    if let Err(code) = args.lookahead.apply(&mut ctrl, args.seed) {
        return code;
    }
    let mut script = match script_of(&args, &ctrl) {
        Ok(s) => s,
        Err(code) => return code,
    };
    let opts = SimOptions {
        episodes: args.episodes,
        steps: script
            .as_ref()
            .map_or(args.steps.unwrap_or(100), |s| s.steps),
        seed: args.seed,
    };
    let mut writer = match &args.trace {
        Some(p) => match TraceWriter::create(p) {
            Ok(w) => Some(w),
            Err(e) => {
                eprintln!("error: {}: {e}", p.display());
                return ExitCode::from(2);
            }
        },
        None => None,
    };
    // Per-episode counts for scripted and POMDP-IR runs.
    let mut stats = (script.is_some() || !ctrl.model().ir_factors.is_empty()).then(|| {
        let (detect, groups, end) = match &script {
            Some(s) => (
                s.detect.clone(),
                s.groups.clone(),
                (0..ctrl.model().actions.len())
                    .filter(|&a| simulate::Script::ends(s, a))
                    .collect(),
            ),
            None => (Vec::new(), Vec::new(), Vec::new()),
        };
        RunStats::new(ctrl.model(), detect, groups, end)
            .with_step_seconds(script.as_ref().and_then(|s| s.step_seconds))
    });
    let traced = writer.is_some() || stats.is_some();
    let stop = StopFlag::new();
    install_ctrlc(&stop);
    let bar = (!args.quiet && !args.json).then(|| episode_bar(opts.episodes));
    let result = {
        let mut sink = |m: &crate::model::Model, st: &simulate::TraceStep| {
            if let Some(s) = stats.as_mut() {
                s.record(st);
            }
            match writer.as_mut() {
                Some(w) => w.write(m, st),
                None => Ok(()),
            }
        };
        let script = script.as_mut().map(|s| s as &mut dyn simulate::Script);
        let mut sum = 0.0;
        let mut on_episode = |done: u64, ret: f64| {
            if let Some(b) = &bar {
                sum += ret;
                b.set_position(done);
                b.set_message(format!("mean {:.3}", sum / done as f64));
            }
        };
        simulate::simulate_hooked(
            &mut ctrl,
            &opts,
            script,
            traced.then_some(&mut sink),
            SimHooks {
                stop: Some(&stop),
                on_episode: Some(&mut on_episode),
                share: None,
            },
        )
    };
    if let Some(b) = &bar {
        b.finish_and_clear();
    }
    let result = result.and_then(|r| {
        if let Some(w) = writer.as_mut() {
            w.finish()?;
        }
        Ok::<_, SimError>(r)
    });
    if let Some(s) = stats.as_mut() {
        s.finish();
    }
    match result {
        Ok(r) => {
            if args.json {
                let mut j = r.to_json(ctrl.model());
                j["seed"] = args.seed.into();
                if let Some(s) = &stats {
                    j["per_episode"] = s.to_json(ctrl.model());
                }
                if let Some(p) = &args.scenario {
                    j["scenario"] = p.display().to_string().into();
                }
                if ctrl.lookahead().is_some() {
                    j["lookahead"] = super::lookahead::stats_json(&ctrl);
                }
                println!("{j}");
            } else {
                print!("{}", r.to_text(ctrl.model()));
                if let Some(s) = &stats {
                    print!("{}", s.to_text(ctrl.model()));
                }
                if ctrl.lookahead().is_some() {
                    print!("{}", super::lookahead::stats_text(&ctrl));
                }
            }
            if r.interrupted {
                eprintln!(
                    "interrupted: the statistics are those of the {} episodes completed (of {})",
                    r.episodes, r.requested
                );
                ExitCode::from(INTERRUPTED)
            } else {
                ExitCode::SUCCESS
            }
        }
        Err(e) => {
            eprintln!("error: {e}");
            ExitCode::FAILURE
        }
    }
}
