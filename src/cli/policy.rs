//! `sperseus policy show` and `sperseus policy convert`.

use std::path::PathBuf;
use std::process::ExitCode;

use clap::Subcommand;

use crate::policy::{Format, PolicyFile};

/// `sperseus policy ...`.
#[derive(Debug, Subcommand)]
pub enum PolicyCommand {
    /// Print a readable summary of a policy file.
    Show {
        /// The policy file.
        policy: PathBuf,
        /// Also write Graphviz files (value, policy or vectors) into this folder.
        #[arg(long)]
        dot: Option<PathBuf>,
    },
    /// Convert a policy file to another encoding: RON text (to read or diff),
    /// binary, or compressed binary. Nothing is lost either way.
    Convert {
        /// The policy file (any encoding: told by its content).
        input: PathBuf,
        /// The file to write (atomically).
        output: PathBuf,
        /// `ron`, `bin` or `zst`. Default: by the output's extension (`.ron`,
        /// `.bin`, `.zst`), else `zst`.
        #[arg(long)]
        format: Option<Format>,
    },
}

fn read(path: &std::path::Path) -> Result<PolicyFile, ExitCode> {
    PolicyFile::read(path).map_err(|e| {
        eprintln!("error: {e}");
        ExitCode::from(2)
    })
}

/// Runs a `policy` subcommand.
pub fn run(cmd: PolicyCommand) -> ExitCode {
    match cmd {
        PolicyCommand::Show { policy, dot } => {
            let p = match read(&policy) {
                Ok(p) => p,
                Err(code) => return code,
            };
            print!("{}", crate::policy::show(&p));
            if let Some(dir) = dot {
                match crate::policy::write_dot(&p, &dir) {
                    Ok(files) => {
                        for f in files {
                            println!("wrote {}", f.display());
                        }
                    }
                    Err(e) => {
                        eprintln!("error: {e}");
                        return ExitCode::FAILURE;
                    }
                }
            }
            ExitCode::SUCCESS
        }
        PolicyCommand::Convert {
            input,
            output,
            format,
        } => {
            let p = match read(&input) {
                Ok(p) => p,
                Err(code) => return code,
            };
            let format = format.unwrap_or_else(|| Format::for_path(&output));
            if let Err(e) = p.write_as(&output, format) {
                eprintln!("error: {e}");
                return ExitCode::FAILURE;
            }
            ExitCode::SUCCESS
        }
    }
}
