//! `onset`: the Z and P*l0 at which the wall force first reaches each fraction of its final
//! value, against the finite-relaxation budget (log axis), one colour per grid point without
//! its budget and one marker per fraction; the quasi-static points of the same parameters are
//! horizontal dashed lines (the limit of an infinite budget). Only for sweeps with mode finite.

use super::{Grid, P_AXIS, count_note, counts, nan};
use crate::io::agg_schema::{AggTable, Onset};
use crate::io::read::AggFile;
use crate::params::Mode;
use crate::plot::PlotError;
use crate::plot::figure::{Axis, Dash, Figure, Mark, Output, Panel, Series, symmetric};
use std::path::{Path, PathBuf};

/// Each row's grid point: its family (label without the budget), mode and budget.
struct Row {
    family: String,
    mode: Mode,
    budget: f64,
}

/// The figure, or none where the sweep has no finite-relaxation point.
pub(super) fn plot(
    dir: &Path,
    grid: &Grid,
    out: &Path,
    o: &Output,
) -> Result<Vec<PathBuf>, PlotError> {
    let Some(f) = AggFile::open(dir, AggTable::Onset)? else {
        return Ok(Vec::new());
    };
    let t = f.read::<Onset>()?;
    let rows: Vec<Option<Row>> = f
        .points()?
        .into_iter()
        .map(|p| {
            grid.get(p).map(|g| Row {
                family: g.family.clone(),
                mode: g.job.protocol.mode,
                budget: g.job.protocol.budget.map_or(f64::NAN, |b| b as f64),
            })
        })
        .collect();
    let finite: Vec<usize> = (0..rows.len())
        .filter(|&i| {
            rows[i]
                .as_ref()
                .is_some_and(|r| r.mode == Mode::Finite && r.budget.is_finite())
        })
        .collect();
    if finite.is_empty() {
        return Ok(Vec::new());
    }
    let row = |i: usize| rows[i].as_ref().expect("finite rows have a grid point");
    let mut families: Vec<String> = finite.iter().map(|&i| row(i).family.clone()).collect();
    families.sort();
    families.dedup();
    let mut fractions: Vec<f64> = finite.iter().map(|&i| t.fraction[i]).collect();
    fractions.sort_by(f64::total_cmp);
    fractions.dedup();
    let (b_lo, b_hi) = finite.iter().fold((f64::INFINITY, 0.0f64), |(lo, hi), &i| {
        (lo.min(row(i).budget), hi.max(row(i).budget))
    });
    let mut panels = Vec::new();
    for (title, ylabel, mean, se) in [
        (
            "Z at the onset",
            "Z (contacts/membrane)",
            nan(&t.z_mean),
            nan(&t.z_se),
        ),
        (
            "P*l0 at the onset",
            P_AXIS,
            nan(&t.p_l0_mean),
            nan(&t.p_l0_se),
        ),
    ] {
        let mut series = Vec::new();
        for (c, fam) in families.iter().enumerate() {
            for (m, &fr) in fractions.iter().enumerate() {
                let same = |i: usize| {
                    t.fraction[i].to_bits() == fr.to_bits()
                        && rows[i].as_ref().is_some_and(|r| r.family == *fam)
                        && mean[i].is_finite()
                };
                let mut mine: Vec<usize> = finite.iter().copied().filter(|&i| same(i)).collect();
                mine.sort_by(|&a, &b| row(a).budget.total_cmp(&row(b).budget));
                series.push(Series {
                    label: format!("{fam}: {}% of the final F_w", fr * 100.0),
                    xy: mine.iter().map(|&i| (row(i).budget, mean[i])).collect(),
                    err: symmetric(mine.iter().map(|&i| se[i].max(0.0))),
                    mark: Mark::marker(m),
                    color: c,
                });
                // the quasi-static limit of the same parameters
                let limit = (0..rows.len()).find(|&i| {
                    same(i)
                        && rows[i]
                            .as_ref()
                            .is_some_and(|r| r.mode == Mode::Quasistatic)
                });
                if let Some(i) = limit {
                    series.push(Series {
                        label: format!("{fam}: quasi-static limit"),
                        xy: vec![(b_lo, mean[i]), (b_hi, mean[i])],
                        err: None,
                        mark: Mark::Line(Dash::Dashed),
                        color: c,
                    });
                }
            }
        }
        panels.push(Panel {
            title: title.into(),
            x: Axis::log("budget (steps per pressure)"),
            y: Axis::linear(ylabel),
            series,
        });
    }
    Figure {
        title: "Onset of wall force against the relaxation budget".into(),
        panels,
        cols: 2,
        notes: vec![
            "markers: mean +- SE over replicas of the first crossing of each fraction of the final wall force".into(),
            "dashed: the quasi-static points (relaxed at every pressure)".into(),
            count_note("replicas with an onset per point and fraction", &counts(&t.n_replicas)),
            count_note("replicas without one (no wall force at the end)", &counts(&t.n_none)),
        ],
    }
    .save(&out.join("onset"), o)
}
