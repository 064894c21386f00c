//! `bulk_modulus` (K against E with the prediction E / (2 r0)) and `shear_modulus` (the mean of
//! each replica's own G / K against E), one colour per friction; filled markers use every
//! replica's modulus, open ones fewer (flagged rearranged or nonlinear left out).

use super::{Grid, nan, required};
use crate::io::agg_schema::{AggTable, BulkModulus};
use crate::params::Friction;
use crate::plot::PlotError;
use crate::plot::figure::{Axis, Dash, Figure, Mark, Marker, Output, Series, THEORY, symmetric};
use std::path::{Path, PathBuf};

/// One modulus against E: its mean and SE per row, the replicas behind each and the replicas
/// run (that the filled and open markers tell apart).
struct Modulus<'a> {
    what: &'static str,
    mean: Vec<f64>,
    se: Vec<f64>,
    used: Vec<f64>,
    run: &'a dyn Fn(usize) -> f64,
}

/// Both figures (the shear one where the sweep sheared); none without a compression.
pub(super) fn plots(
    dir: &Path,
    grid: &Grid,
    out: &Path,
    o: &Output,
) -> Result<Vec<PathBuf>, PlotError> {
    let f = required(dir, AggTable::BulkModulus)?;
    if f.is_empty() {
        return Ok(Vec::new());
    }
    let (pt, b) = (f.points()?, f.read::<BulkModulus>()?);
    // each row's friction and E, from the plan
    let params: Vec<(Friction, f64)> = pt
        .iter()
        .map(|&p| {
            grid.get(p).map_or((Friction::High, f64::NAN), |g| {
                (g.job.scene.friction, g.job.scene.eps_l0)
            })
        })
        .collect();
    let k_run = |i: usize| f64::from(b.n_replicas[i] + b.n_flagged[i]);
    let bulk = Modulus {
        what: "K",
        mean: b.k_mean.clone(),
        se: nan(&b.k_se),
        used: b.n_replicas.iter().map(|&n| f64::from(n)).collect(),
        run: &k_run,
    };
    let mut theory: Vec<(f64, f64)> = (0..pt.len())
        .map(|i| (params[i].1, b.k_theory[i]))
        .collect();
    theory.sort_by(|a, b| a.0.total_cmp(&b.0));
    theory.dedup_by(|a, b| a.0.to_bits() == b.0.to_bits());
    let mut files = figure(
        &bulk,
        &params,
        ("prediction K = E / (2 r0)", theory),
        (
            "Bulk modulus against stiffness",
            "K (F / r0)",
            "bulk_modulus",
        ),
        "filled: every replica's modulus used; open: fewer (flagged rearranged or nonlinear left out); bars: SE (none from one replica)",
        out,
        o,
    )?;
    if b.g_mean.iter().any(|g| g.is_finite()) {
        let g_run = |i: usize| k_run(i).max(f64::from(b.g_n_replicas[i] + b.g_n_flagged[i]));
        let shear = Modulus {
            what: "G / K",
            mean: nan(&b.g_over_k),
            se: nan(&b.g_over_k_se),
            used: b.g_over_k_n.iter().map(|&n| f64::from(n)).collect(),
            run: &g_run,
        };
        let mut es: Vec<f64> = params.iter().map(|p| p.1).collect();
        es.sort_by(f64::total_cmp);
        es.dedup_by(|a, b| a.to_bits() == b.to_bits());
        files.extend(figure(
            &shear,
            &params,
            ("free energy: G = 0", es.iter().map(|&e| (e, 0.0)).collect()),
            ("Shear modulus against stiffness", "G / K (1)", "shear_modulus"),
            "per-replica G / K, mean +- SE over the replicas with both moduli used; filled: every replica; open: fewer",
            out,
            o,
        )?);
    }
    Ok(files)
}

/// One modulus figure: per friction the points that used every replica and those that used
/// fewer, the prediction as a dashed line, and a note per point on the replicas used.
fn figure(
    m: &Modulus,
    params: &[(Friction, f64)],
    (tlabel, theory): (&str, Vec<(f64, f64)>),
    (title, ylabel, name): (&str, &str, &str),
    lead: &str,
    out: &Path,
    o: &Output,
) -> Result<Vec<PathBuf>, PlotError> {
    let mut frictions: Vec<Friction> = params.iter().map(|p| p.0).collect();
    frictions.sort_by_key(|f| f.name());
    frictions.dedup();
    let mut series = Vec::new();
    let mut notes = vec![lead.to_string()];
    for (k, f) in frictions.iter().enumerate() {
        let mut rows: Vec<usize> = (0..params.len())
            .filter(|&i| params[i].0 == *f && m.mean[i].is_finite())
            .collect();
        rows.sort_by(|&a, &c| params[a].1.total_cmp(&params[c].1));
        let (all, fewer): (Vec<usize>, Vec<usize>) =
            rows.iter().partition(|&&i| m.used[i] >= (m.run)(i));
        for (part, open) in [(all, false), (fewer, true)] {
            if part.is_empty() {
                continue;
            }
            series.push(Series {
                label: format!(
                    "{}, friction {f}{} (mean +- SE)",
                    m.what,
                    if open { ", fewer replicas" } else { "" }
                ),
                xy: part.iter().map(|&i| (params[i].1, m.mean[i])).collect(),
                err: symmetric(
                    part.iter()
                        .map(|&i| if m.se[i].is_finite() { m.se[i] } else { 0.0 }),
                ),
                mark: Mark::Points(if open { Marker::Ring } else { Marker::Circle }),
                color: k,
            });
        }
        for &i in &rows {
            notes.push(format!(
                "{f}, E = {}: {} from {} of {} replicas",
                params[i].1,
                m.what,
                m.used[i] as i64,
                (m.run)(i) as i64
            ));
        }
    }
    series.push(Series {
        label: tlabel.into(),
        xy: theory,
        err: None,
        mark: Mark::Line(Dash::Dashed),
        color: THEORY,
    });
    Figure::single(
        title,
        Axis::linear("E = eps*l0 (F)"),
        Axis::linear(ylabel),
        series,
    )
    .with_notes(notes)
    .save(&out.join(name), o)
}
