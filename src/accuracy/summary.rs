//! Means over seeds per variant, the README's Markdown table, and the saved study
//! (`accuracy.parquet` and the plot of the F_w error against cost).

use super::{Accuracy, AccuracyRow, Knob};

/// The mean over seeds of one variant (one knob value).
#[derive(Clone, Debug, PartialEq)]
pub struct VariantSummary {
    /// The knob.
    pub knob: Knob,
    /// Its value.
    pub value: f64,
    /// The variant as text.
    pub label: String,
    /// Seeds averaged.
    pub seeds: usize,
    /// Mean relative error of F_w.
    pub err_f_wall: f64,
    /// Mean relative error of the porosity.
    pub err_porosity: f64,
    /// Mean absolute error of Z.
    pub err_z: f64,
    /// Mean relative error of the mean area.
    pub err_area: f64,
    /// Mean relative error of the mean contact force.
    pub err_f_contact: f64,
    /// Mean KS distance of P(f/<f>).
    pub ks_pf: f64,
    /// Mean point-steps.
    pub point_steps: f64,
    /// Mean force evaluations per pressure step.
    pub evals_per_pressure: f64,
    /// Mean wall seconds.
    pub wall_time_s: f64,
    /// The distinct stop reasons, sorted.
    pub stops: Vec<String>,
}

/// Means over seeds per (knob, value), in the order the variants first appear.
pub fn summarise(rows: &[AccuracyRow]) -> Vec<VariantSummary> {
    let mut keys: Vec<(Knob, u64, &str)> = Vec::new();
    for r in rows {
        let k = (r.knob, r.value.to_bits(), r.label.as_str());
        if !keys.iter().any(|x| x.0 == k.0 && x.1 == k.1) {
            keys.push(k);
        }
    }
    keys.into_iter()
        .map(|(knob, vbits, label)| {
            let g: Vec<&AccuracyRow> = rows
                .iter()
                .filter(|r| r.knob == knob && r.value.to_bits() == vbits)
                .collect();
            let m =
                |f: fn(&AccuracyRow) -> f64| g.iter().map(|r| f(r)).sum::<f64>() / g.len() as f64;
            let stops: std::collections::BTreeSet<String> =
                g.iter().map(|r| r.stop.clone()).collect();
            VariantSummary {
                knob,
                value: f64::from_bits(vbits),
                label: label.to_string(),
                seeds: g.len(),
                err_f_wall: m(|r| r.err_f_wall),
                err_porosity: m(|r| r.err_porosity),
                err_z: m(|r| r.err_z),
                err_area: m(|r| r.err_area),
                err_f_contact: m(|r| r.err_f_contact),
                ks_pf: m(|r| r.ks_pf),
                point_steps: m(|r| r.point_steps as f64),
                evals_per_pressure: m(|r| r.evals_per_pressure),
                wall_time_s: m(|r| r.wall_time_s),
                stops: stops.into_iter().collect(),
            }
        })
        .collect()
}

/// The summary as the Markdown table of the README.
pub fn markdown(summary: &[VariantSummary]) -> String {
    let mut s = String::from(
        "| knob | value | err F_w | err porosity | err Z | err area | err f_contact | KS P(f) | point-steps | evals / pressure | wall s | stops |\n|---|---|---|---|---|---|---|---|---|---|---|---|\n",
    );
    for v in summary {
        s.push_str(&format!(
            "| {} | {} | {:.2e} | {:.2e} | {:.3} | {:.2e} | {:.2e} | {:.3} | {:.2e} | {:.0} | {:.2} | {} |\n",
            v.knob,
            v.label,
            v.err_f_wall,
            v.err_porosity,
            v.err_z,
            v.err_area,
            v.err_f_contact,
            v.ks_pf,
            v.point_steps,
            v.evals_per_pressure,
            v.wall_time_s,
            v.stops.join(",")
        ));
    }
    s
}

/// Writes `accuracy.parquet` (every row, with the study's settings as provenance) and the plot
/// of the F_w error against cost (`accuracy.svg`, `accuracy.png`) into `out`; returns the files.
pub fn save(
    out: &std::path::Path,
    rows: &[AccuracyRow],
    provenance: &serde_json::Value,
) -> Result<Vec<std::path::PathBuf>, crate::plot::PlotError> {
    use crate::plot::figure::{Axis, Figure, Mark, Output, Series};
    let mut table = Accuracy::default();
    for r in rows {
        table.push(r.clone());
    }
    let path = out.join("accuracy.parquet");
    crate::io::tables::write_parquet(
        &path,
        &crate::io::schema::plain_batch(&table),
        &provenance.to_string(),
    )?;
    let mut series: std::collections::BTreeMap<String, Vec<(f64, f64)>> = Default::default();
    for v in summarise(rows) {
        if v.err_f_wall > 0.0 && v.err_f_wall.is_finite() && v.point_steps > 0.0 {
            series
                .entry(v.knob.to_string())
                .or_default()
                .push((v.point_steps, v.err_f_wall));
        }
    }
    let fig = Figure::single(
        "Error of F_w against cost (mean over seeds)",
        Axis::log("cost (point-steps)"),
        Axis::log("relative error of F_w (1)"),
        series
            .into_iter()
            .enumerate()
            .map(|(i, (k, mut xy))| {
                xy.sort_by(|a, b| a.0.total_cmp(&b.0));
                Series {
                    label: format!("knob {k}"),
                    xy,
                    err: None,
                    mark: Mark::marker(i),
                    color: i,
                }
            })
            .collect(),
    );
    let mut files = fig.save(&out.join("accuracy"), &Output::default())?;
    files.push(path);
    Ok(files)
}
