//! The `softgrain` binary: parse flags, run, map errors to an exit code.

use clap::Parser;
use std::process::ExitCode;

fn main() -> ExitCode {
    let cli = softgrain::cli::Cli::parse();
    match softgrain::cli::run(cli) {
        Ok(code) => ExitCode::from(code),
        Err(e) => {
            softgrain::logln!("error: {}", softgrain::cli::error_text(&e));
            ExitCode::from(softgrain::cli::exit::ERROR)
        }
    }
}
