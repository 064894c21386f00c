//! The command line: [`args`] declares the flags of every subcommand (clap), [`commands`]
//! turns them into validated library options, calls the library and prints. Errors go up as
//! `anyhow` with context and are printed by `main` with `{:#}`.

pub mod args;
pub mod commands;

pub use args::{Cli, Command};

/// Runs the parsed command line.
pub fn run(cli: Cli) -> anyhow::Result<()> {
    match cli.command {
        Command::Plan(a) => commands::plan(a),
        Command::Run(a) => commands::run(a),
        Command::Status(a) => commands::status(a),
        Command::Aggregate(a) => commands::aggregate(a),
        Command::Fit(a) => commands::fit(a),
        Command::Render(a) => commands::render(a),
        Command::Movie(a) => commands::movie(a),
        Command::Plot(a) => commands::plot(&a.dir),
        Command::Accuracy(a) => commands::accuracy(a),
        Command::Scene(a) => commands::scene(a),
        Command::Keys => {
            print!("{}", crate::params::registry::markdown_table());
            Ok(())
        }
        Command::Schema(a) => commands::schema(a),
        Command::Compact(a) => commands::compact(a),
    }
}
