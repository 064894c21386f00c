//! The standard plots of an aggregated dataset (`softgrain plot <DIR>`), read from `agg/`:
//! F_w, porosity and Z against P*l0 with the theory lines; P(f) on log-linear axes with the
//! fitted exp and halfnorm tails drawn over it, per grid point and pressure bin; CCDFs; the area
//! distribution at the highest pressure with its Gaussian fit; K against E beside E/(2 r0).

use super::PlotError;
use super::figure::{Figure, Mark, Series};
use crate::aggregate::columns::{f64s, strings};
use crate::aggregate::fit::{Model, logpdf};
use crate::io::read::read_table;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

fn table(dir: &Path, name: &str) -> Result<(arrow_array::RecordBatch, PathBuf), PlotError> {
    let p = dir.join("agg").join(format!("{name}.parquet"));
    if !p.exists() {
        return Err(PlotError::Missing(format!(
            "{} is missing: run `softgrain aggregate {}` first",
            p.display(),
            dir.display()
        )));
    }
    Ok((read_table(&p)?, p))
}

fn point_labels(b: &arrow_array::RecordBatch, p: &Path) -> Result<Vec<(u32, String)>, PlotError> {
    let pt = f64s(b, "point", p)?;
    let fr = strings(b, "friction", p)?;
    let e = f64s(b, "eps_l0", p)?;
    let n = f64s(b, "n_membranes", p)?;
    let hf = f64s(b, "high_fraction", p)?;
    let mut seen = BTreeMap::new();
    for i in 0..pt.len() {
        seen.entry(pt[i] as u32).or_insert_with(|| {
            let f = if hf[i].is_finite() {
                format!(" f={}", hf[i])
            } else {
                String::new()
            };
            format!("{}{f} E={} N={}", fr[i], e[i], n[i])
        });
    }
    Ok(seen.into_iter().collect())
}

/// Makes every plot into `<dir>/plots/`; returns the files written.
pub fn plot_dataset(dir: &Path) -> Result<Vec<PathBuf>, PlotError> {
    let out = dir.join("plots");
    std::fs::create_dir_all(&out).map_err(|source| crate::io::IoError::Write {
        path: out.clone(),
        source,
    })?;
    let mut files = Vec::new();
    let size = (900, 640);
    // curves
    let (c, cp) = table(dir, "curves")?;
    let labels = point_labels(&c, &cp)?;
    let pt = f64s(&c, "point", &cp)?;
    let p = f64s(&c, "p_l0", &cp)?;
    let col = |n: &str| f64s(&c, n, &cp);
    for (name, ylabel, mean, se, theory, tlabel) in [
        (
            "f_wall",
            "F_w (force, units of E)",
            "f_wall_mean",
            "f_wall_se",
            Some("f_sq_paper"),
            "F_sq (square arrangement)",
        ),
        (
            "porosity",
            "porosity 1 - tau",
            "porosity_mean",
            "porosity_se",
            Some("porosity_d_exact"),
            "1 - tau_d (dilute, exact n-gons)",
        ),
        ("z", "Z (contacts per membrane)", "z_mean", "z_se", None, ""),
        (
            "f_contact",
            "mean contact force (units of E)",
            "f_contact_mean_mean",
            "f_contact_mean_se",
            Some("f_a_paper"),
            "F_a (prediction)",
        ),
    ] {
        let (m, s) = (col(mean)?, col(se)?);
        let th = match theory {
            Some(t) => Some(col(t)?),
            None => None,
        };
        let mut series = Vec::new();
        for (k, (id, lab)) in labels.iter().enumerate() {
            let rows: Vec<usize> = (0..pt.len()).filter(|&i| pt[i] as u32 == *id).collect();
            series.push(Series {
                label: lab.clone(),
                xy: rows.iter().map(|&i| (p[i], m[i])).collect(),
                err: Some(
                    rows.iter()
                        .map(|&i| if s[i].is_finite() { s[i] } else { 0.0 })
                        .collect(),
                ),
                mark: Mark::Points,
                color: k,
            });
            if let Some(t) = &th {
                let xy: Vec<(f64, f64)> = rows
                    .iter()
                    .filter(|&&i| t[i].is_finite() && (name != "porosity" || t[i] > 0.0))
                    .map(|&i| (p[i], t[i]))
                    .collect();
                if !xy.is_empty() {
                    series.push(Series {
                        label: format!("{tlabel}, {lab}"),
                        xy,
                        err: None,
                        mark: Mark::Dashed,
                        color: k,
                    });
                }
            }
        }
        let fig = Figure {
            title: format!("{name} against P*l0 (mean +- SE over replicas)"),
            x_label: "P*l0 (force, units of E)".into(),
            y_label: ylabel.into(),
            log_y: false,
            series,
        };
        files.extend(fig.save(&out.join(format!("curves_{name}")), size)?);
    }
    // open channels against P*l0 (where the sweep recorded the analysis)
    let pn = col("pore_n_replicas")?;
    if pn.iter().any(|&n| n > 0.0) {
        let (span, open) = (col("pore_spanning_replicas")?, col("pore_open_mean")?);
        let joint = col("joint_spanning_replicas")?;
        let mut series = Vec::new();
        for (k, (id, lab)) in labels.iter().enumerate() {
            let rows: Vec<usize> = (0..pt.len())
                .filter(|&i| pt[i] as u32 == *id && pn[i] > 0.0)
                .collect();
            series.push(Series {
                label: format!("replicas with a spanning open path, {lab}"),
                xy: rows.iter().map(|&i| (p[i], span[i])).collect(),
                err: None,
                mark: Mark::Points,
                color: k,
            });
            series.push(Series {
                label: format!("... through pores and open contacts, {lab}"),
                xy: rows.iter().map(|&i| (p[i], joint[i])).collect(),
                err: None,
                mark: Mark::Dashed,
                color: k,
            });
            series.push(Series {
                label: format!("open pore fraction, {lab}"),
                xy: rows.iter().map(|&i| (p[i], open[i])).collect(),
                err: None,
                mark: Mark::Line,
                color: k,
            });
        }
        let fig = Figure {
            title: "Open channels against P*l0".into(),
            x_label: "P*l0 (force, units of E)".into(),
            y_label: "fraction".into(),
            log_y: false,
            series,
        };
        files.extend(fig.save(&out.join("open_channels"), size)?);
        // frustration: the same at each point's highest pressure against the fraction of
        // frictional membranes (where the sweep has friction mixed), one colour per rule
        let hf = col("high_fraction")?;
        let rule = strings(&c, "mixed_rule", &cp)?;
        let oc = col("open_contact_mean")?;
        let mut last: BTreeMap<u32, usize> = BTreeMap::new();
        for i in (0..pt.len()).filter(|&i| pn[i] > 0.0 && hf[i].is_finite()) {
            let e = last.entry(pt[i] as u32).or_insert(i);
            if p[i] > p[*e] {
                *e = i;
            }
        }
        if last.len() >= 2 {
            let rows: Vec<usize> = last.into_values().collect();
            let pmax = rows.iter().map(|&i| p[i]).fold(f64::NEG_INFINITY, f64::max);
            let mut rules: Vec<&str> = rows.iter().map(|&i| rule[i].as_str()).collect();
            rules.sort_unstable();
            rules.dedup();
            let mut series = Vec::new();
            for (k, r) in rules.iter().enumerate() {
                let mut mine: Vec<usize> =
                    rows.iter().copied().filter(|&i| rule[i] == *r).collect();
                mine.sort_by(|&a, &b| hf[a].total_cmp(&hf[b]).then(a.cmp(&b)));
                let pick = |v: &[f64]| -> Vec<(f64, f64)> {
                    mine.iter()
                        .filter(|&&i| v[i].is_finite())
                        .map(|&i| (hf[i], v[i]))
                        .collect()
                };
                series.push(Series {
                    label: format!("open contacts (mean fraction), rule {r}"),
                    xy: pick(&oc),
                    err: None,
                    mark: Mark::Line,
                    color: k,
                });
                series.push(Series {
                    label: format!("replicas spanning through pores and open contacts, rule {r}"),
                    xy: pick(&joint),
                    err: None,
                    mark: Mark::Points,
                    color: k,
                });
                series.push(Series {
                    label: format!("replicas spanning through pores, rule {r}"),
                    xy: pick(&span),
                    err: None,
                    mark: Mark::Dashed,
                    color: k,
                });
            }
            let fig = Figure {
                title: format!("Open paths against frustration at P*l0 = {pmax}"),
                x_label: "high_fraction (frictional membranes / N; rule pairs: pairs)".into(),
                y_label: "fraction".into(),
                log_y: false,
                series,
            };
            files.extend(fig.save(&out.join("frustration"), size)?);
        }
    }
    // P(f) and CCDF with the fitted tails, normalisation f/<f>, pressure bins
    let (h, hp) = table(dir, "force_hist")?;
    let (t, tp) = table(dir, "tail_fits")?;
    let hpt = f64s(&h, "point", &hp)?;
    let hkind = strings(&h, "bin_kind", &hp)?;
    let hnorm = strings(&h, "normalisation", &hp)?;
    let hscale = strings(&h, "scale", &hp)?;
    let hbin = f64s(&h, "bin_index", &hp)?;
    let (hlo, hhi, hden, hccdf, hn) = (
        f64s(&h, "x_lo", &hp)?,
        f64s(&h, "x_hi", &hp)?,
        f64s(&h, "density", &hp)?,
        f64s(&h, "ccdf", &hp)?,
        f64s(&h, "n_samples", &hp)?,
    );
    let (blo, bhi) = (f64s(&h, "bin_lo", &hp)?, f64s(&h, "bin_hi", &hp)?);
    let tpt = f64s(&t, "point", &tp)?;
    let tkind = strings(&t, "bin_kind", &tp)?;
    let tnorm = strings(&t, "normalisation", &tp)?;
    let tbin = f64s(&t, "bin_index", &tp)?;
    let tmodel = strings(&t, "model", &tp)?;
    let (tfmin, trule, tstatus) = (
        f64s(&t, "f_min", &tp)?,
        strings(&t, "f_min_rule", &tp)?,
        strings(&t, "status", &tp)?,
    );
    let (tp1, tp2, tn) = (
        f64s(&t, "p1", &tp)?,
        f64s(&t, "p2", &tp)?,
        f64s(&t, "n_tail", &tp)?,
    );
    for (id, lab) in &labels {
        let mut pf = Vec::new();
        let mut cc = Vec::new();
        let bins: Vec<u32> = {
            let mut v: Vec<u32> = (0..hpt.len())
                .filter(|&i| hpt[i] as u32 == *id && hkind[i] == "p_l0")
                .map(|i| hbin[i] as u32)
                .collect();
            v.sort();
            v.dedup();
            v
        };
        for (k, b) in bins.iter().enumerate() {
            let rows: Vec<usize> = (0..hpt.len())
                .filter(|&i| {
                    hpt[i] as u32 == *id
                        && hkind[i] == "p_l0"
                        && hnorm[i] == "mean"
                        && hscale[i] == "lin"
                        && hbin[i] as u32 == *b
                })
                .collect();
            if rows.is_empty() {
                continue;
            }
            let bl = format!("P*l0 in [{:.1}, {:.1})", blo[rows[0]], bhi[rows[0]]);
            let n_all = hn[rows[0]];
            pf.push(Series {
                label: bl.clone(),
                xy: rows
                    .iter()
                    .filter(|&&i| hden[i] > 0.0)
                    .map(|&i| (0.5 * (hlo[i] + hhi[i]), hden[i]))
                    .collect(),
                err: None,
                mark: Mark::Points,
                color: k,
            });
            cc.push(Series {
                label: bl.clone(),
                xy: rows
                    .iter()
                    .filter(|&&i| hccdf[i] > 0.0)
                    .map(|&i| (hlo[i], hccdf[i]))
                    .collect(),
                err: None,
                mark: Mark::Line,
                color: k,
            });
            // fitted tails at f_min = 1, scaled by the tail fraction so they sit on P(f)
            for (m, style) in [(Model::EXP, Mark::Dashed), (Model::HALFNORM, Mark::Line)] {
                let r = (0..tpt.len()).find(|&i| {
                    tpt[i] as u32 == *id
                        && tkind[i] == "p_l0"
                        && tnorm[i] == "mean"
                        && tbin[i] as u32 == *b
                        && tmodel[i] == m.name()
                        && trule[i] == "fixed"
                        && (tfmin[i] - 1.0).abs() < 1e-12
                        && tstatus[i] == "ok"
                });
                if let Some(r) = r {
                    let xmax = rows.iter().map(|&i| hhi[i]).fold(1.0, f64::max);
                    let frac = tn[r] / n_all;
                    let xy: Vec<(f64, f64)> = (0..=60)
                        .map(|s| 1.0 + (xmax - 1.0) * s as f64 / 60.0)
                        .map(|x| (x, frac * logpdf(m, 1.0, [tp1[r], tp2[r]], x).exp()))
                        .collect();
                    pf.push(Series {
                        label: format!("{} fit (f_min = 1), {bl}", m.name()),
                        xy,
                        err: None,
                        mark: style,
                        color: k,
                    });
                }
            }
        }
        if pf.is_empty() {
            continue;
        }
        let slug = lab.replace(' ', "_").replace('=', "");
        files.extend(
            Figure {
                title: format!("P(f/<f>), {lab}"),
                x_label: "f / <f>".into(),
                y_label: "P(f/<f>)".into(),
                log_y: true,
                series: pf,
            }
            .save(&out.join(format!("pf_{slug}")), size)?,
        );
        files.extend(
            Figure {
                title: format!("CCDF of f/<f>, {lab}"),
                x_label: "f / <f>".into(),
                y_label: "P(F >= f)".into(),
                log_y: true,
                series: cc,
            }
            .save(&out.join(format!("ccdf_{slug}")), size)?,
        );
    }
    // area distribution at the highest pressure, with its Gaussian fit
    let (ah, ahp) = table(dir, "area_hist")?;
    let (ad, adp) = table(dir, "area_dist")?;
    let (apt, ap, alo, ahi, aden) = (
        f64s(&ah, "point", &ahp)?,
        f64s(&ah, "p_l0", &ahp)?,
        f64s(&ah, "x_lo", &ahp)?,
        f64s(&ah, "x_hi", &ahp)?,
        f64s(&ah, "density", &ahp)?,
    );
    let (dpt, dp, dmu, dsd, dks) = (
        f64s(&ad, "point", &adp)?,
        f64s(&ad, "p_l0", &adp)?,
        f64s(&ad, "gauss_mu", &adp)?,
        f64s(&ad, "gauss_sigma", &adp)?,
        f64s(&ad, "ks_d", &adp)?,
    );
    let mut series = Vec::new();
    for (k, (id, lab)) in labels.iter().enumerate() {
        let pmax = (0..dpt.len())
            .filter(|&i| dpt[i] as u32 == *id)
            .map(|i| dp[i])
            .fold(f64::NEG_INFINITY, f64::max);
        let rows: Vec<usize> = (0..apt.len())
            .filter(|&i| apt[i] as u32 == *id && ap[i].to_bits() == pmax.to_bits())
            .collect();
        if let Some(d) =
            (0..dpt.len()).find(|&i| dpt[i] as u32 == *id && dp[i].to_bits() == pmax.to_bits())
        {
            series.push(Series {
                label: format!("{lab}, P*l0 = {pmax}"),
                xy: rows
                    .iter()
                    .map(|&i| (0.5 * (alo[i] + ahi[i]), aden[i]))
                    .collect(),
                err: None,
                mark: Mark::Points,
                color: k,
            });
            let (mu, sd) = (dmu[d], dsd[d]);
            if sd > 0.0 {
                let xy = (0..=80)
                    .map(|s| mu - 4.0 * sd + 8.0 * sd * s as f64 / 80.0)
                    .map(|x| {
                        (
                            x,
                            (-(x - mu).powi(2) / (2.0 * sd * sd)).exp()
                                / (sd * (2.0 * std::f64::consts::PI).sqrt()),
                        )
                    })
                    .collect();
                series.push(Series {
                    label: format!("Gaussian fit (KS D = {:.3})", dks[d]),
                    xy,
                    err: None,
                    mark: Mark::Line,
                    color: k,
                });
            }
        }
    }
    if !series.is_empty() {
        files.extend(
            Figure {
                title: "Reduced areas N a / L^2 at the highest pressure".into(),
                x_label: "N a / L^2".into(),
                y_label: "density".into(),
                log_y: false,
                series,
            }
            .save(&out.join("area_distribution"), size)?,
        );
    }
    // bulk modulus against E
    let (b, bp) = table(dir, "bulk_modulus")?;
    if b.num_rows() > 0 {
        let (be, bk, bse, bth) = (
            f64s(&b, "eps_l0", &bp)?,
            f64s(&b, "k_mean", &bp)?,
            f64s(&b, "k_se", &bp)?,
            f64s(&b, "k_theory", &bp)?,
        );
        let fr = strings(&b, "friction", &bp)?;
        let mut series = Vec::new();
        let mut fs: Vec<String> = fr.clone();
        fs.sort();
        fs.dedup();
        for (k, f) in fs.iter().enumerate() {
            let rows: Vec<usize> = (0..be.len()).filter(|&i| &fr[i] == f).collect();
            series.push(Series {
                label: format!("K, friction {f}"),
                xy: rows.iter().map(|&i| (be[i], bk[i])).collect(),
                err: Some(
                    rows.iter()
                        .map(|&i| if bse[i].is_finite() { bse[i] } else { 0.0 })
                        .collect(),
                ),
                mark: Mark::Points,
                color: k,
            });
        }
        let mut th: Vec<(f64, f64)> = (0..be.len()).map(|i| (be[i], bth[i])).collect();
        th.sort_by(|a, b| a.0.total_cmp(&b.0));
        th.dedup_by(|a, b| a.0.to_bits() == b.0.to_bits());
        series.push(Series {
            label: "E / (2 r0)".into(),
            xy: th,
            err: None,
            mark: Mark::Line,
            color: 7,
        });
        files.extend(
            Figure {
                title: "Bulk modulus against stiffness".into(),
                x_label: "E = eps*l0 (force)".into(),
                y_label: "K (force / r0)".into(),
                log_y: false,
                series,
            }
            .save(&out.join("bulk_modulus"), size)?,
        );
        // shear modulus relative to K, against E (where the sweep sheared)
        let (bg, bgse) = (f64s(&b, "g_mean", &bp)?, f64s(&b, "g_se", &bp)?);
        if bg.iter().any(|g| g.is_finite()) {
            let mut series = Vec::new();
            for (k, f) in fs.iter().enumerate() {
                let rows: Vec<usize> = (0..be.len())
                    .filter(|&i| &fr[i] == f && bg[i].is_finite() && bk[i].is_finite())
                    .collect();
                series.push(Series {
                    label: format!("G / K, friction {f}"),
                    xy: rows.iter().map(|&i| (be[i], bg[i] / bk[i])).collect(),
                    err: Some(
                        rows.iter()
                            .map(|&i| {
                                if bgse[i].is_finite() {
                                    bgse[i] / bk[i]
                                } else {
                                    0.0
                                }
                            })
                            .collect(),
                    ),
                    mark: Mark::Points,
                    color: k,
                });
            }
            let mut es: Vec<f64> = be.clone();
            es.sort_by(f64::total_cmp);
            es.dedup_by(|a, b| a.to_bits() == b.to_bits());
            series.push(Series {
                label: "free energy: G = 0".into(),
                xy: es.iter().map(|&e| (e, 0.0)).collect(),
                err: None,
                mark: Mark::Line,
                color: 7,
            });
            files.extend(
                Figure {
                    title: "Shear modulus against stiffness".into(),
                    x_label: "E = eps*l0 (force)".into(),
                    y_label: "G / K".into(),
                    log_y: false,
                    series,
                }
                .save(&out.join("shear_modulus"), size)?,
            );
        }
    }
    Ok(files)
}
