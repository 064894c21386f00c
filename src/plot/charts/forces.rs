//! The force distributions: `pf_<point>` (P(f/<f>) per pressure bin with the fitted tails and
//! the verdicts), `ccdf_<point>`, and `pf_z` (P(f/<f>) at several Z, one panel per grid point).

use super::{Grid, GridPoint, required};
use crate::aggregate::fit::{FitStatus, Model, logpdf};
use crate::aggregate::{HEADLINE_F_MIN, cuts_of, headline_cut};
use crate::io::agg_schema::{
    AggTable, BinKind, CutRule, FitGroups, ForceHist, HistScale, Normalisation, TailFits,
};
use crate::plot::PlotError;
use crate::plot::figure::{Axis, Dash, Figure, Mark, Output, Panel, Series, THEORY, poisson_bars};
use std::path::{Path, PathBuf};

/// `agg/force_hist` and `agg/tail_fits` with the grid point and force group of every row.
struct Forces {
    hpt: Vec<usize>,
    hg: FitGroups,
    h: ForceHist,
    tpt: Vec<usize>,
    tg: FitGroups,
    t: TailFits,
    /// The cut the figures quote (the dataset's own, [`crate::aggregate::headline_cut`]).
    cut: f64,
}

/// What one force group contributes to a figure: its measured P(f) and fitted tails, its CCDF,
/// and a note with the fitted parameters and the verdict.
struct GroupPlot {
    series: Vec<Series>,
    ccdf: Series,
    note: String,
}

fn num(v: Option<f64>) -> String {
    match v {
        Some(v) if v.is_finite() => format!("{v:.3}"),
        _ => "-".into(),
    }
}

impl Forces {
    fn read(dir: &Path) -> Result<Forces, PlotError> {
        let h = required(dir, AggTable::ForceHist)?;
        let t = required(dir, AggTable::TailFits)?;
        Ok(Forces {
            hpt: h.points()?,
            hg: h.read()?,
            h: h.read()?,
            tpt: t.points()?,
            tg: t.read()?,
            t: t.read()?,
            cut: headline_cut(&cuts_of(&t)).unwrap_or(HEADLINE_F_MIN),
        })
    }

    /// The fit row of (point, kind, bin, model) at the quoted cut, forces over their packing's
    /// mean.
    fn fit_row(&self, id: usize, kind: BinKind, b: i32, m: Model) -> Option<usize> {
        let (g, t) = (&self.tg, &self.t);
        (0..self.tpt.len()).find(|&i| {
            self.tpt[i] == id
                && g.bin_kind[i] == kind
                && g.normalisation[i] == Normalisation::Mean
                && g.bin_index[i] == b
                && t.model[i].as_str() == m.name()
                && t.f_min_rule[i] == CutRule::Fixed
                && (t.f_min[i] - self.cut).abs() < 1e-12
        })
    }

    /// Whether the exp fit of a group is ok (the groups `pf_z` shows).
    fn exp_ok(&self, id: usize, kind: BinKind, b: i32) -> bool {
        self.fit_row(id, kind, b, Model::EXP)
            .is_some_and(|r| self.t.status[r] == FitStatus::Ok)
    }

    /// The bins of a point and kind: (index, lower, upper edge), in order.
    fn bins_of(&self, id: usize, kind: BinKind) -> Vec<(i32, f64, f64)> {
        let g = &self.hg;
        let mut v: Vec<(i32, f64, f64)> = (0..self.hpt.len())
            .filter(|&i| self.hpt[i] == id && g.bin_kind[i] == kind)
            .map(|i| (g.bin_index[i], g.bin_lo[i], g.bin_hi[i]))
            .collect();
        v.sort_by_key(|a| a.0);
        v.dedup_by(|a, b| a.0 == b.0);
        v
    }

    /// One group in colour `k`, labelled `bl` (the fit lines in the legend when `legend_fits`);
    /// `None` where the group has no histogram.
    fn group(
        &self,
        id: usize,
        kind: BinKind,
        b: i32,
        k: usize,
        bl: &str,
        legend_fits: bool,
    ) -> Option<GroupPlot> {
        let (g, h) = (&self.hg, &self.h);
        let rows: Vec<usize> = (0..self.hpt.len())
            .filter(|&i| {
                self.hpt[i] == id
                    && g.bin_kind[i] == kind
                    && g.normalisation[i] == Normalisation::Mean
                    && h.scale[i] == HistScale::Lin
                    && g.bin_index[i] == b
            })
            .collect();
        let n_all = g.n_samples[*rows.first()?] as f64;
        let filled: Vec<usize> = rows
            .iter()
            .copied()
            .filter(|&i| h.density[i] > 0.0)
            .collect();
        let mut series = vec![Series {
            label: format!("{bl}: measured"),
            xy: filled
                .iter()
                .map(|&i| (0.5 * (h.x_lo[i] + h.x_hi[i]), h.density[i]))
                .collect(),
            // the bin's count is Poisson: its exact one-sigma interval, asymmetric when small
            err: poisson_bars(filled.iter().map(|&i| (h.density[i], h.count[i] as f64))),
            mark: Mark::marker(k),
            color: k,
        }];
        let ccdf = Series {
            label: bl.to_string(),
            xy: rows
                .iter()
                .filter(|&&i| h.ccdf[i] > 0.0)
                .map(|&i| (h.x_lo[i], h.ccdf[i]))
                .collect(),
            err: None,
            mark: Mark::Line(Dash::Solid),
            color: k,
        };
        let xmax = rows.iter().map(|&i| h.x_hi[i]).fold(self.cut, f64::max);
        let mut note = format!("{bl}, {} contacts:", n_all as i64);
        for (m, dash) in [(Model::EXP, Dash::Dashed), (Model::HALFNORM, Dash::Dotted)] {
            let Some(r) = self.fit_row(id, kind, b, m) else {
                continue;
            };
            if self.t.status[r] != FitStatus::Ok {
                note.push_str(&format!(" {} {};", m.name(), self.t.status[r]));
                continue;
            }
            series.push(Series {
                label: if legend_fits {
                    format!("{bl}: {} fit above f/<f> = {}", m.name(), self.cut)
                } else {
                    String::new()
                },
                xy: self.tail_curve(r, m, n_all, xmax),
                err: None,
                mark: Mark::Line(dash),
                color: k,
            });
            note.push_str(&format!(
                " {} {} {},",
                m.name(),
                m.0.param_names()[0],
                num(self.t.p1[r])
            ));
        }
        self.verdict_note(id, kind, b, &mut note);
        Some(GroupPlot { series, ccdf, note })
    }

    /// The fitted tail density of row `r` times the tail fraction, so that it sits on P(f).
    fn tail_curve(&self, r: usize, m: Model, n_all: f64, xmax: f64) -> Vec<(f64, f64)> {
        let t = &self.t;
        let frac = t.n_tail[r] as f64 / n_all;
        let theta = [t.p1[r].unwrap_or(f64::NAN), t.p2[r].unwrap_or(f64::NAN)];
        (0..=60)
            .map(|s| self.cut + (xmax - self.cut) * s as f64 / 60.0)
            .map(|x| (x, frac * logpdf(m, self.cut, theta, x).exp()))
            .collect()
    }

    /// The verdict of a group (the cluster interval of Vuong's z, the pooled z) and cexp's
    /// beta, appended to its note.
    fn verdict_note(&self, id: usize, kind: BinKind, b: i32, note: &mut String) {
        let t = &self.t;
        if let Some(r) = self.fit_row(id, kind, b, Model::EXP)
            && !t.vs_model[r].as_str().is_empty()
        {
            note.push_str(&format!(
                " exp vs {}: z in [{}, {}] -> {} (pooled z {})",
                t.vs_model[r],
                num(t.vuong_norm_lo[r]),
                num(t.vuong_norm_hi[r]),
                t.cluster_verdict[r]
                    .as_ref()
                    .map_or("no verdict", |v| v.as_str()),
                num(t.vuong_r_norm[r]),
            ));
        }
        if let Some(r) = self.fit_row(id, kind, b, Model::CEXP)
            && t.status[r] == FitStatus::Ok
        {
            note.push_str(&format!("; cexp beta {}", num(t.p2[r])));
        }
    }
}

/// Every force figure of the dataset.
pub(super) fn plots(
    dir: &Path,
    grid: &Grid,
    out: &Path,
    o: &Output,
) -> Result<Vec<PathBuf>, PlotError> {
    let f = Forces::read(dir)?;
    let mut files = Vec::new();
    for g in &grid.points {
        files.extend(pressure_figures(&f, g, out, o)?);
    }
    files.extend(z_figure(&f, grid, out, o)?);
    Ok(files)
}

/// `pf_<point>` and `ccdf_<point>`: one curve per pressure bin.
fn pressure_figures(
    f: &Forces,
    g: &GridPoint,
    out: &Path,
    o: &Output,
) -> Result<Vec<PathBuf>, PlotError> {
    let (mut pf, mut cc, mut notes) = (Vec::new(), Vec::new(), Vec::new());
    for (k, (b, lo, hi)) in f.bins_of(g.id, BinKind::Pressure).into_iter().enumerate() {
        let bl = format!("P*l0 in [{lo:.1}, {hi:.1})");
        if let Some(gp) = f.group(g.id, BinKind::Pressure, b, k, &bl, true) {
            pf.extend(gp.series);
            cc.push(gp.ccdf);
            notes.push(gp.note);
        }
    }
    if pf.is_empty() {
        return Ok(Vec::new());
    }
    let lab = &g.label;
    let slug = lab.replace(' ', "_").replace('=', "");
    let mut files = Figure::single(
        format!("P(f/<f>), {lab}"),
        Axis::linear("f / <f> (1)"),
        Axis::log("P(f/<f>) (1)"),
        pf,
    )
    .with_notes(
        std::iter::once(format!(
            "fits at f/<f> >= {}; verdict by replica clusters: the 95% interval of Vuong's z bootstrapped over replicas (z < 0 favours halfnorm); the pooled z takes contacts as independent; bars: Poisson one-sigma intervals of the bin counts",
            f.cut
        ))
        .chain(notes)
        .collect(),
    )
    .save(&out.join(format!("pf_{slug}")), o)?;
    files.extend(
        Figure::single(
            format!("CCDF of f/<f>, {lab}"),
            Axis::linear("f / <f> (1)"),
            Axis::log("P(F >= f) (1)"),
            cc,
        )
        .save(&out.join(format!("ccdf_{slug}")), o)?,
    );
    Ok(files)
}

/// `pf_z`: the Z bins with an ok exp fit, one panel per grid point, each bin coloured alike in
/// every panel and the legend in increasing Z.
fn z_figure(f: &Forces, grid: &Grid, out: &Path, o: &Output) -> Result<Vec<PathBuf>, PlotError> {
    let mut z_bins: Vec<(f64, f64)> = Vec::new();
    for g in &grid.points {
        for (b, lo, hi) in f.bins_of(g.id, BinKind::Z) {
            if f.exp_ok(g.id, BinKind::Z, b) {
                z_bins.push((lo, hi));
            }
        }
    }
    z_bins.sort_by(|a, b| a.0.total_cmp(&b.0));
    z_bins.dedup_by(|a, b| a.0.to_bits() == b.0.to_bits());
    let mut panels: Vec<Panel> = Vec::new();
    for g in &grid.points {
        let mut zs = Vec::new();
        for (b, lo, hi) in f.bins_of(g.id, BinKind::Z) {
            if !f.exp_ok(g.id, BinKind::Z, b) {
                continue;
            }
            let k = z_bins
                .iter()
                .position(|e| e.0.to_bits() == lo.to_bits())
                .unwrap_or(0);
            let bl = format!("Z in [{lo:.2}, {hi:.2})");
            if let Some(gp) = f.group(g.id, BinKind::Z, b, k, &bl, false) {
                zs.extend(gp.series);
            }
        }
        if !zs.is_empty() {
            panels.push(Panel {
                title: g.label.clone(),
                x: Axis::linear("f / <f> (1)"),
                y: Axis::log("P(f/<f>) (1)"),
                series: zs,
            });
        }
    }
    if panels.is_empty() {
        return Ok(Vec::new());
    }
    // the legend in increasing Z, whichever panel shows a bin first
    let order: Vec<Series> = z_bins
        .iter()
        .enumerate()
        .map(|(k, (lo, hi))| Series {
            label: format!("Z in [{lo:.2}, {hi:.2}): measured"),
            xy: vec![(f64::NAN, f64::NAN)],
            err: None,
            mark: Mark::marker(k),
            color: k,
        })
        .collect();
    panels[0].series.splice(0..0, order);
    // the fits' styles, once in the legend (each drawn in the colour of its Z bin)
    for (m, dash) in [(Model::EXP, Dash::Dashed), (Model::HALFNORM, Dash::Dotted)] {
        let last = panels.len() - 1;
        panels[last].series.push(Series {
            label: format!(
                "{} fit above f/<f> = {} (colour of its Z bin)",
                m.name(),
                f.cut
            ),
            xy: vec![(f64::NAN, f64::NAN)],
            err: None,
            mark: Mark::Line(dash),
            color: THEORY,
        });
    }
    let cols = panels.len().min(2);
    let rows = panels.len().div_ceil(cols);
    Figure {
        title: "P(f/<f>) at several Z, with the fitted tails".into(),
        panels,
        cols,
        notes: vec![
            format!("Z bins with an ok exp fit at f/<f> >= {}; parameters and verdicts: agg/tail_fits (bin_kind z)", f.cut),
        ],
    }
    .save(
        &out.join("pf_z"),
        &o.sized((1500, (440 * rows as u32).max(560))),
    )
}
