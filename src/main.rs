//! The `sperseus` command-line program; see `sperseus --help`.

use clap::Parser;

fn main() -> std::process::ExitCode {
    sperseus::cli::run(sperseus::cli::Cli::parse())
}
