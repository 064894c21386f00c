//! The command line: [`args`] declares the flags of every subcommand (clap), [`commands`]
//! turns them into validated library options, calls the library and prints. Errors go up as
//! `anyhow` with context and are printed by `main` with `{:#}`. Nothing here computes a result or
//! writes a dataset file: every number comes from the library.

pub mod args;
pub mod commands;
pub mod out;
pub mod slurm;

pub use args::{Cli, Command};

/// Exit codes (README, "Exit codes"): what a script or Slurm can tell apart.
pub mod exit {
    /// Success; for `run`, every selected replica done; for `status`, the dataset is complete.
    pub const OK: u8 = 0;
    /// An error: the message says what (bad input, an unreadable dataset, a full disk, ...).
    pub const ERROR: u8 = 1;
    /// The command line did not parse (clap).
    pub const USAGE: u8 = 2;
    /// Some replicas failed (their stop reasons are recorded; the others are written).
    pub const FAILED: u8 = 10;
    /// Some replicas are pending (not yet run), none failed or damaged.
    pub const PENDING: u8 = 11;
    /// Some replicas are damaged (`run` redoes them).
    pub const DAMAGED: u8 = 12;
}

/// Runs the parsed command line; the exit code on success ([`exit`]).
pub fn run(cli: Cli) -> anyhow::Result<u8> {
    let code = dispatch(cli)?;
    match out::take_error() {
        Some(e) => Err(anyhow::Error::new(e).context("writing to stdout")),
        None => Ok(code),
    }
}

fn dispatch(cli: Cli) -> anyhow::Result<u8> {
    let ok = |r: anyhow::Result<()>| r.map(|()| exit::OK);
    match cli.command {
        Command::Plan(a) => ok(commands::plan(a)),
        Command::Run(a) => commands::run(a),
        Command::Results(a) => ok(commands::results(a)),
        Command::Status(a) => commands::status(a),
        Command::Slurm(a) => ok(commands::slurm(a)),
        Command::Aggregate(a) => ok(commands::aggregate(a)),
        Command::Fit(a) => ok(commands::fit(a)),
        Command::Render(a) => ok(commands::render(a)),
        Command::Movie(a) => ok(commands::movie(a)),
        Command::Plot(a) => ok(commands::plot(a)),
        Command::Report(a) => ok(commands::report(a)),
        Command::Accuracy(a) => ok(commands::accuracy(a)),
        Command::Scene(a) => ok(commands::scene(a)),
        Command::Keys => {
            crate::out!("{}", crate::params::registry::markdown_table());
            Ok(exit::OK)
        }
        Command::Schema(a) => ok(commands::schema(a)),
        Command::Compact(a) => ok(commands::compact(a)),
        Command::Completions(a) => {
            use clap::CommandFactory;
            let mut cmd = Cli::command();
            let mut text = Vec::new();
            clap_complete::generate(a.shell, &mut cmd, "softgrain", &mut text);
            out::stdout_bytes(&text);
            Ok(exit::OK)
        }
    }
}

/// An error's message with its causes, each said once: a cause whose text its parent already
/// contains (an OS error that a path-naming message embeds) is not repeated.
pub fn error_text(e: &anyhow::Error) -> String {
    let mut out = String::new();
    for c in e.chain() {
        let t = c.to_string();
        if t.is_empty() || out.contains(&t) {
            continue;
        }
        if !out.is_empty() {
            out.push_str(": ");
        }
        out.push_str(&t);
    }
    escape_controls(&out)
}

pub use crate::progress::escape_controls;
