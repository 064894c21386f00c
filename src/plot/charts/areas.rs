//! `area_distribution`: the reduced areas N a / L^2 of every grid point at one pressure, with
//! their Gaussian fits.

use super::{Grid, required};
use crate::io::agg_schema::{AggTable, AreaDist, AreaHist};
use crate::plot::PlotError;
use crate::plot::figure::{Axis, Dash, Figure, Mark, Output, Series, poisson_bars};
use std::path::{Path, PathBuf};

/// The figure at the aggregated pressure nearest `at` (default: each point's highest); none
/// where no point has an area distribution.
pub(super) fn plot(
    dir: &Path,
    grid: &Grid,
    at: Option<f64>,
    out: &Path,
    o: &Output,
) -> Result<Vec<PathBuf>, PlotError> {
    let (hf, df) = (
        required(dir, AggTable::AreaHist)?,
        required(dir, AggTable::AreaDist)?,
    );
    let (apt, ah) = (hf.points()?, hf.read::<AreaHist>()?);
    let (dpt, ad) = (df.points()?, df.read::<AreaDist>()?);
    let mut series = Vec::new();
    let mut notes = Vec::new();
    for (k, g) in grid.points.iter().enumerate() {
        let mine: Vec<usize> = (0..dpt.len()).filter(|&i| dpt[i] == g.id).collect();
        let dp = &ad.p_l0;
        // the aggregated pressure nearest the one asked for, or the highest
        let Some(&d) = mine.iter().min_by(|&&a, &&b| match at {
            Some(x) => (dp[a] - x).abs().total_cmp(&(dp[b] - x).abs()),
            None => dp[b].total_cmp(&dp[a]),
        }) else {
            continue;
        };
        let pv = dp[d];
        // empty bins are not drawn (a marker on the zero line would be a measurement)
        let rows: Vec<usize> = (0..apt.len())
            .filter(|&i| apt[i] == g.id && ah.p_l0[i].to_bits() == pv.to_bits() && ah.count[i] > 0)
            .collect();
        let lab = &g.label;
        series.push(Series {
            label: format!("{lab}, P*l0 = {pv}: measured"),
            xy: rows
                .iter()
                .map(|&i| (0.5 * (ah.x_lo[i] + ah.x_hi[i]), ah.density[i]))
                .collect(),
            err: poisson_bars(rows.iter().map(|&i| (ah.density[i], ah.count[i] as f64))),
            mark: Mark::marker(k),
            color: k,
        });
        let (mu, sd) = (ad.gauss_mu[d], ad.gauss_sigma[d]);
        if sd > 0.0 {
            series.push(Series {
                label: format!("{lab}: Gaussian fit"),
                xy: gaussian(mu, sd),
                err: None,
                mark: Mark::Line(Dash::Dashed),
                color: k,
            });
            notes.push(format!(
                "{lab}: mu = {mu:.4}, sigma = {sd:.4}, KS D = {:.3}",
                ad.ks_d[d]
            ));
        }
    }
    if series.is_empty() {
        return Ok(Vec::new());
    }
    let title = match at {
        Some(x) => format!("Reduced areas N a / L^2 near P*l0 = {x}"),
        None => "Reduced areas N a / L^2 at the highest pressure".into(),
    };
    Figure::single(
        title,
        Axis::linear("reduced area N a / L^2 (1)"),
        Axis::linear("probability density (1)"),
        series,
    )
    .with_notes(notes)
    .save(&out.join("area_distribution"), o)
}

/// The normal density of mean `mu` and deviation `sd` over mu +- 4 sd.
fn gaussian(mu: f64, sd: f64) -> Vec<(f64, f64)> {
    (0..=80)
        .map(|s| mu - 4.0 * sd + 8.0 * sd * s as f64 / 80.0)
        .map(|x| {
            (
                x,
                (-(x - mu).powi(2) / (2.0 * sd * sd)).exp()
                    / (sd * (2.0 * std::f64::consts::PI).sqrt()),
            )
        })
        .collect()
}
