//! The command-line interface (`sperseus ...`), parsed with clap.

use std::path::PathBuf;
use std::process::ExitCode;

use clap::{Parser, Subcommand};

pub mod convert;
pub mod evaluate;
pub mod lookahead;
pub mod plot;
pub mod policy;
pub mod run;
pub mod simulate;
pub mod solve;

use crate::format::Diagnostic;
use crate::info::Info;
use crate::model::Model;

/// sperseus: factored POMDP and MDP solver on algebraic decision diagrams.
#[derive(Debug, Parser)]
#[command(name = "sperseus", version, about, long_about = None)]
pub struct Cli {
    /// What to do.
    #[command(subcommand)]
    pub command: Command,
}

/// The subcommands.
#[derive(Debug, Subcommand)]
pub enum Command {
    /// Load a model file and summarise it: variables, actions, diagram sizes, warnings.
    Info {
        /// The model file (SPUDD or Symbolic Perseus dialect, `.pomdp` or POMDPX).
        model: PathBuf,
        /// Print one JSON object instead of text.
        #[arg(long)]
        json: bool,
        /// Also count the states reachable from the initial state (within the
        /// horizon), what `solve --reachable` solves for.
        #[arg(long)]
        reachable: bool,
    },
    /// Solve a model: SPUDD value iteration for MDPs.
    Solve(Box<solve::SolveArgs>),
    /// Inspect a policy file.
    Policy {
        /// What to do with the policy.
        #[command(subcommand)]
        action: policy::PolicyCommand,
    },
    /// Simulate a policy on its model: returns with confidence intervals.
    Simulate(simulate::SimulateArgs),
    /// Run a policy online: a decision loop on stdin/stdout.
    Run(run::RunArgs),
    /// Compare policies by simulation on common random numbers.
    Evaluate(evaluate::EvaluateArgs),
    /// Convert a model to the Symbolic Perseus dialect or to a `.pomdp` file.
    Convert(convert::ConvertArgs),
    /// Draw SVG pictures: a simulation trace, a solve's convergence.
    Plot {
        /// What to draw.
        #[command(subcommand)]
        what: plot::PlotCommand,
    },
}

/// Loads a model, printing its diagnostics (rendered with the source line) on failure.
pub fn load_model(path: &std::path::Path) -> Result<Model, ExitCode> {
    match Model::load(path) {
        Ok(m) => Ok(m),
        Err(d) => {
            eprint!("{}", render(&d));
            Err(ExitCode::from(2))
        }
    }
}

pub(crate) fn render(d: &Diagnostic) -> String {
    let mut s = d.render();
    if !s.ends_with('\n') {
        s.push('\n');
    }
    s
}

/// Runs a parsed command line; returns the process exit code.
pub fn run(cli: Cli) -> ExitCode {
    match cli.command {
        Command::Solve(args) => solve::run(*args),
        Command::Policy { action } => policy::run(action),
        Command::Info {
            model,
            json,
            reachable,
        } => {
            let mut m = match load_model(&model) {
                Ok(m) => m,
                Err(code) => return code,
            };
            if !json {
                for w in &m.warnings {
                    eprint!("{}", render(w));
                }
            }
            let info = Info::of(&mut m).and_then(|i| {
                if reachable {
                    i.with_reachable(&mut m)
                } else {
                    Ok(i)
                }
            });
            match info {
                Ok(info) => {
                    if json {
                        println!("{}", serde_json::to_string(&info).expect("serialisable"));
                    } else {
                        print!("{}", info.to_text());
                    }
                    ExitCode::SUCCESS
                }
                Err(e) => {
                    eprintln!("error: {e}");
                    ExitCode::FAILURE
                }
            }
        }
        Command::Simulate(args) => simulate::run(args),
        Command::Run(args) => run::run(args),
        Command::Evaluate(args) => evaluate::run(args),
        Command::Convert(args) => convert::run(args),
        Command::Plot { what } => plot::run(what),
    }
}
