//! `sperseus evaluate`: several policies simulated on common random numbers.

use std::path::PathBuf;
use std::process::ExitCode;

use clap::Args;

use crate::run::simulate::{self, mean_ci, SimOptions};

/// Options of `sperseus evaluate`.
#[derive(Debug, Args)]
pub struct EvaluateArgs {
    /// The model file.
    pub model: PathBuf,
    /// The policy files (each solved for this model).
    #[arg(required = true, num_args = 1..)]
    pub policies: Vec<PathBuf>,
    /// Number of episodes.
    #[arg(long, default_value_t = 1000)]
    pub episodes: u64,
    /// Steps per episode (finite-horizon policies stop at their horizon).
    #[arg(long, default_value_t = 100)]
    pub steps: u64,
    /// Seed: episode `e` of every policy draws from the same generator.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Print one JSON object instead of a table.
    #[arg(long)]
    pub json: bool,
}

/// Runs `sperseus evaluate`.
pub fn run(args: EvaluateArgs) -> ExitCode {
    let opts = SimOptions {
        episodes: args.episodes,
        steps: args.steps,
        seed: args.seed,
    };
    let mut rows = Vec::new();
    for p in &args.policies {
        let mut ctrl = match super::simulate::load_controller(&args.model, p, Default::default()) {
            Ok(c) => c,
            Err(code) => return code,
        };
        match simulate::simulate(&mut ctrl, &opts, None) {
            Ok(r) => {
                let mut j = r.to_json(ctrl.model());
                j["policy"] = p.display().to_string().into();
                rows.push((p.display().to_string(), r, j));
            }
            Err(e) => {
                eprintln!("error: {}: {e}", p.display());
                return ExitCode::FAILURE;
            }
        }
    }
    if args.json {
        let policies: Vec<_> = rows.iter().map(|r| r.2.clone()).collect();
        let out = serde_json::json!({
            "model": args.model.display().to_string(),
            "episodes": args.episodes,
            "steps": args.steps,
            "seed": args.seed,
            "policies": policies,
        });
        println!("{out}");
    } else {
        let w = rows.iter().map(|r| r.0.len()).max().unwrap_or(6).max(6);
        println!(
            "{} episodes, seed {} (common random numbers)",
            args.episodes, args.seed
        );
        println!(
            "{:<w$}  {:>6}  {:>24}  {:>22}  {:>14}",
            "policy", "steps", "mean discounted ± 95% CI", "CI", "undiscounted"
        );
        for (name, r, _) in &rows {
            let (m, _, h) = mean_ci(&r.discounted);
            println!(
                "{:<w$}  {:>6}  {:>24}  {:>22}  {:>14.4}",
                name,
                r.steps,
                format!("{m:.4} ± {h:.4}"),
                format!("[{:.4}, {:.4}]", m - h, m + h),
                r.mean_undiscounted()
            );
        }
    }
    ExitCode::SUCCESS
}
