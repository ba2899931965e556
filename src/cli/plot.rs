//! `sperseus plot`: SVG pictures of a simulation trace (the beliefs, actions
//! and observations of one episode) and of a solve's convergence.

use std::path::PathBuf;
use std::process::ExitCode;

use clap::Subcommand;

use crate::plot::{self, PlotError};

/// `sperseus plot ...`.
#[derive(Debug, Subcommand)]
pub enum PlotCommand {
    /// One episode of a `simulate --trace` file: per decision step the beliefs
    /// of chosen variables as lines, the actions, IR choices and observations
    /// as labelled marks.
    Trace {
        /// The JSON-lines trace (`sperseus simulate ... --trace FILE.jsonl`).
        trace: PathBuf,
        /// The SVG file to write.
        #[arg(short, long)]
        output: PathBuf,
        /// The episode to draw.
        #[arg(long, default_value_t = 0)]
        episode: u64,
        /// A belief to draw: `VAR=VALUE`, or `VAR` for each of its values
        /// (repeatable; default: the first value of every variable whose
        /// belief changes).
        #[arg(long = "var")]
        vars: Vec<String>,
        /// A horizontal reference line (e.g. an IR threshold; repeatable).
        #[arg(long)]
        threshold: Vec<f64>,
        /// The picture's title.
        #[arg(long)]
        title: Option<String>,
    },
    /// V(b0) per iteration, from the `series` of a `solve --report` file.
    Convergence {
        /// The report (`sperseus solve ... --report FILE.json`).
        report: PathBuf,
        /// The SVG file to write.
        #[arg(short, long)]
        output: PathBuf,
    },
}

fn read(path: &std::path::Path) -> Result<String, PlotError> {
    std::fs::read_to_string(path).map_err(|e| PlotError::Io(path.display().to_string(), e))
}

fn trace(
    path: &std::path::Path,
    episode: u64,
    vars: &[String],
    opts: plot::trace::TraceOptions,
) -> Result<String, PlotError> {
    let file = path.display().to_string();
    let steps = plot::trace::read_episode(&file, &read(path)?, episode)?;
    let series = vars
        .iter()
        .map(|v| match v.split_once('=') {
            Some((a, b)) => (a.to_string(), b.to_string()),
            None => (v.clone(), String::new()),
        })
        .collect();
    let opts = plot::trace::TraceOptions { series, ..opts };
    plot::trace::render(&steps, &opts)
}

/// Runs `sperseus plot`.
pub fn run(cmd: PlotCommand) -> ExitCode {
    let (svg, output) = match cmd {
        PlotCommand::Trace {
            trace: path,
            output,
            episode,
            vars,
            threshold,
            title,
        } => {
            let title = title.or_else(|| {
                Some(format!(
                    "{}, episode {episode}: belief per decision step",
                    path.file_name().unwrap_or_default().to_string_lossy()
                ))
            });
            let opts = plot::trace::TraceOptions {
                series: Vec::new(),
                thresholds: threshold,
                title,
            };
            (trace(&path, episode, &vars, opts), output)
        }
        PlotCommand::Convergence { report, output } => {
            let file = report.display().to_string();
            let svg = read(&report).and_then(|t| {
                let pts = plot::convergence::read_series(&file, &t)?;
                let name = report.file_name().unwrap_or_default().to_string_lossy();
                plot::convergence::render(&pts, &format!("{name}: V(b0) per iteration"))
            });
            (svg, output)
        }
    };
    match svg.and_then(|s| plot::write_svg(&output, &s)) {
        Ok(()) => {
            println!("wrote {}", output.display());
            ExitCode::SUCCESS
        }
        Err(e) => {
            eprintln!("error: {e}");
            ExitCode::from(2)
        }
    }
}
