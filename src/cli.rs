//! The command line: `softgrain scene <file.toml> [--format table|jsonl]`.
//!
//! Thin by design: parse flags (clap), load and validate input ([`crate::spec`]), run
//! ([`crate::run_replica`]), print. Errors go up as `anyhow` with context and are printed by
//! `main` with `{:#}`.

use crate::protocol::{StepRecord, run_replica};
use crate::spec::Scenario;
use anyhow::{Context, Result, bail};
use clap::{Parser, Subcommand, ValueEnum};
use serde_json::{Map, Value, json};
use std::io::Write;
use std::path::PathBuf;

/// softgrain: ensembles of 2D soft-grain packings (Åström & Karttunen, PRE 73, 062301).
#[derive(Debug, Parser)]
#[command(name = "softgrain", version, about)]
pub struct Cli {
    /// What to do.
    #[command(subcommand)]
    pub command: Command,
}

/// Subcommands.
#[derive(Debug, Subcommand)]
pub enum Command {
    /// Run one replica of a scene file and print one record per recorded pressure.
    Scene {
        /// Scene file (TOML with [scene], [protocol], [relax]).
        file: PathBuf,
        /// Output format.
        #[arg(long, value_enum, default_value_t = Format::Table)]
        format: Format,
    },
}

/// Record format of `scene`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
pub enum Format {
    /// Aligned columns for reading.
    Table,
    /// One JSON object per line.
    Jsonl,
}

/// The flat record of one step (the names of the steps table's columns).
pub fn record_json(rec: &StepRecord) -> Value {
    let o = &rec.obs;
    let mut m = Map::new();
    let mut put = |k: &str, v: Value| {
        m.insert(k.to_string(), v);
    };
    put("step", json!(rec.step));
    put("stage", json!(rec.stage.to_string()));
    put("p_l0", json!(rec.p_l0));
    put("box", json!(rec.box_size));
    put("f_wall", json!(o.f_wall));
    put("f_wall_left", json!(o.f_wall_left));
    put("f_wall_right", json!(o.f_wall_right));
    put("f_wall_bottom", json!(o.f_wall_bottom));
    put("f_wall_top", json!(o.f_wall_top));
    put("p_wall", json!(o.p_wall));
    put("f_inflation_net_x", json!(o.f_inflation_net_x));
    put("f_inflation_net_y", json!(o.f_inflation_net_y));
    put("area_fraction", json!(o.area_fraction));
    put("porosity", json!(o.porosity));
    put("area_mean", json!(o.area_mean));
    put("z", json!(o.z));
    put("z_wall", json!(o.z_wall));
    put("n_contacts", json!(o.n_contacts));
    put("f_contact_mean", json!(o.f_contact_mean));
    put("residual", json!(o.residual));
    put("relax_steps", json!(rec.relax_steps));
    put("stop", json!(rec.stop.name()));
    put("energy", o.energy.map(|e| json!(e)).unwrap_or(Value::Null));
    put("energy_elastic", json!(o.energy_elastic));
    put("stretch_max", json!(o.stretch_max));
    Value::Object(m)
}

fn table_header() -> String {
    format!(
        "{:>5} {:>8} {:>9} {:>12} {:>10} {:>7} {:>11} {:>10} {:>9} {:>10}",
        "step",
        "stage",
        "p_l0",
        "f_wall",
        "porosity",
        "z",
        "f_contact",
        "residual",
        "steps",
        "stop"
    )
}

fn table_row(r: &StepRecord) -> String {
    let o = &r.obs;
    format!(
        "{:>5} {:>8} {:>9.3} {:>12.5e} {:>10.6} {:>7.3} {:>11.5e} {:>10.3e} {:>9} {:>10}",
        r.step,
        r.stage.to_string(),
        r.p_l0,
        o.f_wall,
        o.porosity,
        o.z,
        o.f_contact_mean,
        o.residual,
        r.relax_steps,
        r.stop.name()
    )
}

/// Runs the parsed command line.
pub fn run(cli: Cli) -> Result<()> {
    match cli.command {
        Command::Scene { file, format } => scene(&file, format),
    }
}

fn scene(file: &std::path::Path, format: Format) -> Result<()> {
    let sc = Scenario::from_file(file)?;
    for w in sc.warnings() {
        eprintln!("warning: {w}");
    }
    let stdout = std::io::stdout();
    let mut out = stdout.lock();
    if format == Format::Table {
        writeln!(out, "{}", table_header())?;
    }
    let mut io_err: Option<std::io::Error> = None;
    let summary = run_replica(&sc.scene, &sc.protocol, &sc.relax, |rec, _| {
        let line = match format {
            Format::Table => table_row(rec),
            Format::Jsonl => record_json(rec).to_string(),
        };
        if io_err.is_none() {
            if let Err(e) = writeln!(out, "{line}").and_then(|_| out.flush()) {
                io_err = Some(e);
            }
        }
    })
    .with_context(|| format!("scene {}", file.display()))?;
    if let Some(e) = io_err {
        return Err(e).context("writing records");
    }
    eprintln!(
        "stop: {} | records: {} | unconverged: {} | integration steps: {} | point-steps: {}{}",
        summary.stop,
        summary.n_records,
        summary.n_unconverged,
        summary.total_steps,
        summary.point_steps,
        summary
            .bulk_modulus
            .map(|k| format!(" | bulk modulus K = {k:.6}"))
            .unwrap_or_default()
    );
    if summary.stop.is_fatal() {
        bail!(
            "scene {} failed at P*l0 = {}: {}",
            file.display(),
            summary
                .failed_at_p_l0
                .map(|p| p.to_string())
                .unwrap_or_else(|| "?".into()),
            summary.stop
        );
    }
    Ok(())
}
