//! `softgrain scene`: one scene file run and printed record by record.

use crate::cli::args::{Format, SceneArgs};
use crate::params::Scenario;
use crate::protocol::{StepRecord, run_replica};
use anyhow::{Context, Result, bail};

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

/// `softgrain scene`.
pub fn scene(a: SceneArgs) -> Result<()> {
    let sc = Scenario::from_file(&a.file)?;
    for w in sc.warnings() {
        crate::logln!("warning: {w}");
    }
    if a.format == Format::Table {
        crate::outln!("{}", table_header());
    }
    let summary = run_replica(&sc.scene, &sc.protocol, &sc.relax, |rec, _| {
        let line = match a.format {
            Format::Table => table_row(rec),
            Format::Jsonl => crate::io::tables::record_json(rec).to_string(),
        };
        crate::outln!("{line}");
    })
    .with_context(|| format!("scene {}", a.file.display()))?;
    crate::logln!(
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
            a.file.display(),
            summary
                .failed_at_p_l0
                .map_or_else(|| "?".into(), |p| p.to_string()),
            summary.stop
        );
    }
    Ok(())
}
