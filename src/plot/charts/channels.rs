//! `open_channels` (pore paths and open contacts against P*l0) and `frustration` (the same at
//! each point's highest pressure against the frictional share), where the sweep recorded the
//! channel analysis (`record.channels`).

use super::{Grid, P_AXIS, count_note, counts, nan, required};
use crate::io::agg_schema::{AggTable, Curves};
use crate::params::MixedRule;
use crate::plot::PlotError;
use crate::plot::figure::{Axis, Dash, Figure, Mark, Output, Series};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

/// The channel columns of `agg/curves`, as plot values.
struct Paths {
    pt: Vec<usize>,
    p: Vec<f64>,
    analysed: Vec<f64>,
    spanning: Vec<f64>,
    open: Vec<f64>,
    joint: Vec<f64>,
    open_contacts: Vec<f64>,
}

/// Both figures, or none where no replica was analysed.
pub(super) fn plots(
    dir: &Path,
    grid: &Grid,
    out: &Path,
    o: &Output,
) -> Result<Vec<PathBuf>, PlotError> {
    let f = required(dir, AggTable::Curves)?;
    let c = f.read::<Curves>()?;
    let d = Paths {
        pt: f.points()?,
        p: c.p_l0.clone(),
        analysed: counts(&c.pore_n_replicas),
        spanning: nan(&c.pore_spanning_replicas),
        open: nan(&c.pore_open_mean),
        joint: nan(&c.joint_spanning_replicas),
        open_contacts: nan(&c.open_contact_mean),
    };
    if !d.analysed.iter().any(|&n| n > 0.0) {
        return Ok(Vec::new());
    }
    let mut files = open_channels(&d, grid, out, o)?;
    files.extend(frustration(&d, grid, out, o)?);
    Ok(files)
}

fn open_channels(
    d: &Paths,
    grid: &Grid,
    out: &Path,
    o: &Output,
) -> Result<Vec<PathBuf>, PlotError> {
    let mut series = Vec::new();
    for (k, g) in grid.points.iter().enumerate() {
        let rows: Vec<usize> = (0..d.pt.len())
            .filter(|&i| d.pt[i] == g.id && d.analysed[i] > 0.0)
            .collect();
        let pick = |v: &[f64]| -> Vec<(f64, f64)> {
            rows.iter()
                .filter(|&&i| v[i].is_finite())
                .map(|&i| (d.p[i], v[i]))
                .collect()
        };
        let lab = &g.label;
        for (what, v, mark) in [
            ("replicas with a pore path", &d.spanning, Mark::marker(0)),
            (
                "replicas with a path through pores and open contacts",
                &d.joint,
                Mark::marker(2),
            ),
            (
                "open pore area / box area",
                &d.open,
                Mark::Line(Dash::Solid),
            ),
            (
                "open contacts / contacts",
                &d.open_contacts,
                Mark::Line(Dash::Dotted),
            ),
        ] {
            series.push(Series {
                label: format!("{lab}: {what}"),
                xy: pick(v),
                err: None,
                mark,
                color: k,
            });
        }
    }
    Figure::single(
        "Open channels against P*l0",
        Axis::linear(P_AXIS),
        Axis::linear("fraction (1)"),
        series,
    )
    .with_notes(vec![
        "a path joins two opposite walls; open contacts carry less than record.open_force times the mean contact force".into(),
        count_note("replicas analysed per pressure", &d.analysed),
    ])
    .save(&out.join("open_channels"), o)
}

/// The channel measures at each mixed point's highest analysed pressure against its frictional
/// share, one colour per mixing rule (where the sweep has at least two mixed points).
fn frustration(d: &Paths, grid: &Grid, out: &Path, o: &Output) -> Result<Vec<PathBuf>, PlotError> {
    let mix = |i: usize| -> Option<(f64, MixedRule)> {
        let s = &grid.get(d.pt[i])?.job.scene;
        Some((s.high_fraction?, s.mixed_rule))
    };
    let mut last: BTreeMap<usize, usize> = BTreeMap::new();
    for i in (0..d.pt.len()).filter(|&i| d.analysed[i] > 0.0 && mix(i).is_some()) {
        let e = last.entry(d.pt[i]).or_insert(i);
        if d.p[i] > d.p[*e] {
            *e = i;
        }
    }
    if last.len() < 2 {
        return Ok(Vec::new());
    }
    let rows: Vec<(usize, f64, MixedRule)> = last
        .into_values()
        .filter_map(|i| mix(i).map(|(f, r)| (i, f, r)))
        .collect();
    let pmax = rows
        .iter()
        .map(|r| d.p[r.0])
        .fold(f64::NEG_INFINITY, f64::max);
    let mut rules: Vec<MixedRule> = rows.iter().map(|r| r.2).collect();
    rules.sort_unstable();
    rules.dedup();
    let mut series = Vec::new();
    for (k, rule) in rules.iter().enumerate() {
        let mut mine: Vec<(usize, f64)> = rows
            .iter()
            .filter(|r| r.2 == *rule)
            .map(|r| (r.0, r.1))
            .collect();
        mine.sort_by(|a, b| a.1.total_cmp(&b.1).then(a.0.cmp(&b.0)));
        let pick = |v: &[f64]| -> Vec<(f64, f64)> {
            mine.iter()
                .filter(|&&(i, _)| v[i].is_finite())
                .map(|&(i, f)| (f, v[i]))
                .collect()
        };
        for (what, v, mark) in [
            (
                "open contacts / contacts",
                &d.open_contacts,
                Mark::Line(Dash::Solid),
            ),
            (
                "replicas with a path through pores and open contacts",
                &d.joint,
                Mark::marker(2),
            ),
            ("replicas with a pore path", &d.spanning, Mark::marker(0)),
        ] {
            series.push(Series {
                label: format!("rule {rule}: {what}"),
                xy: pick(v),
                err: None,
                mark,
                color: k,
            });
        }
    }
    Figure::single(
        format!("Open paths against frustration at P*l0 = {pmax}"),
        Axis::linear("high_fraction: frictional share of membranes (rule pairs: of pairs) (1)"),
        Axis::linear("fraction (1)"),
        series,
    )
    .save(&out.join("frustration"), o)
}
