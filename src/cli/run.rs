//! `sperseus run`: the online decision loop of [`crate::run::session`] on
//! stdin/stdout.

use std::io::IsTerminal;
use std::path::PathBuf;
use std::process::ExitCode;

use clap::Args;

use crate::run::session::{serve_until, Interrupt, Protocol};

/// Options of `sperseus run`.
#[derive(Debug, Args)]
pub struct RunArgs {
    /// The model file.
    pub model: PathBuf,
    /// The policy file (solved for this model).
    pub policy: PathBuf,
    /// JSON lines protocol instead of the readable prompt.
    #[arg(long)]
    pub json: bool,
    /// How the controller tracks the belief.
    #[arg(long, value_enum, default_value_t = super::simulate::BeliefArg::Auto)]
    pub belief: super::simulate::BeliefArg,
    /// Seed of the lookahead's observation draws (same seed, same decisions).
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Online lookahead.
    #[command(flatten)]
    pub lookahead: super::lookahead::LookaheadArgs,
}

/// Runs `sperseus run`.
pub fn run(args: RunArgs) -> ExitCode {
    let mut ctrl =
        match super::simulate::load_controller(&args.model, &args.policy, args.belief.into()) {
            Ok(c) => c,
            Err(code) => return code,
        };
    if let Err(code) = args.lookahead.apply(&mut ctrl, args.seed) {
        return code;
    }
    let stdin = std::io::stdin();
    let protocol = if args.json {
        Protocol::Json
    } else {
        Protocol::Text {
            prompt: stdin.is_terminal(),
        }
    };
    let greeting = format!(
        "sperseus run: {} policy on {}; type `help` for the commands",
        if ctrl.is_mdp() { "MDP" } else { "POMDP" },
        args.model.display()
    );
    // Ctrl-C ends the loop: at once while it waits for a line (every reply
    // is flushed), else after the command under way (cut short, with an
    // error reply). Exit code 130, as for `simulate`.
    let interrupt = Interrupt::new();
    let handler = interrupt.clone();
    let _ = ctrlc::set_handler(move || {
        if handler.request() {
            eprintln!("interrupted");
            std::process::exit(i32::from(super::simulate::INTERRUPTED));
        }
    });
    match serve_until(
        ctrl,
        stdin.lock(),
        std::io::stdout().lock(),
        protocol,
        &greeting,
        &interrupt,
    ) {
        Ok((_, true)) => {
            eprintln!("interrupted");
            ExitCode::from(super::simulate::INTERRUPTED)
        }
        Ok(_) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: reading input: {e}");
            ExitCode::FAILURE
        }
    }
}
