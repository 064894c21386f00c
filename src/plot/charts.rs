//! The standard plots of an aggregated dataset (`softgrain plot <DIR>`), read from `agg/`, and
//! the paper's figure types:
//!
//! * `curves`: F_w, porosity and Z against P*l0 in three panels with the theory lines, every
//!   grid point (both frictions) on one figure; `curves_f_wall`, `curves_porosity`, `curves_z`,
//!   `curves_f_contact` one quantity each. F_w is compared per wall: the measured F_w / 4
//!   against the square arrangement's force on one wall, F_sq.
//! * `pf_<point>`: P(f/<f>) on log-linear axes per pressure bin with the fitted exp and
//!   halfnorm tails, the fitted parameters and the verdict beside the plot; `ccdf_<point>`;
//!   `pf_z`: P(f/<f>) at several Z, one panel per grid point, with their fits.
//! * `area_distribution`: reduced areas at a chosen pressure (default: the highest) with the
//!   Gaussian fit.
//! * `bulk_modulus` (K against E with the prediction E/(2 r0)) and `shear_modulus` (G/K).
//! * `open_channels` and `frustration` where the sweep recorded the channel analysis.
//!
//! Axes carry units: F is the force unit (that of E = eps*l0 and of P*l0), r0 the length unit.

use super::PlotError;
use super::figure::{Axis, Dash, Figure, Mark, Output, Panel, Series, THEORY};
use crate::aggregate::columns::{f64s, strings};
use crate::aggregate::fit::{Model, logpdf};
use crate::io::read::read_table;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

/// Options of [`plot_dataset`].
#[derive(Clone, Debug, Default)]
pub struct PlotOptions {
    /// Files, size and DPI.
    pub output: Output,
    /// Where to write (default: `<DIR>/plots`).
    pub out_dir: Option<PathBuf>,
    /// The pressure of the area distribution (the nearest aggregated one; default: each grid
    /// point's highest).
    pub area_p_l0: Option<f64>,
}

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
    let rule = strings(b, "mixed_rule", p)?;
    let mode = strings(b, "mode", p)?;
    let budget = f64s(b, "budget", p)?;
    let mut seen = BTreeMap::new();
    for i in 0..pt.len() {
        seen.entry(pt[i] as u32).or_insert_with(|| {
            let f = if hf[i].is_finite() {
                format!(" {} f={}", rule[i], hf[i])
            } else {
                String::new()
            };
            let m = match mode[i].as_str() {
                "finite" => format!(" budget={}", budget[i]),
                "ramped" => " ramped".into(),
                _ => String::new(),
            };
            format!("{}{f} E={} N={}{m}", fr[i], e[i], n[i])
        });
    }
    // grid points that differ only in keys the label leaves out are told apart by their index
    let mut labels: Vec<(u32, String)> = seen.into_iter().collect();
    let all: Vec<String> = labels.iter().map(|l| l.1.clone()).collect();
    for (id, lab) in &mut labels {
        if all.iter().filter(|l| *l == lab).count() > 1 {
            lab.push_str(&format!(" (point {id})"));
        }
    }
    Ok(labels)
}

const P_AXIS: &str = "P*l0 (F)";

/// A note on the replica counts behind a plot's means: `what: n` when every mean has the same
/// count, `what: lo to hi` otherwise.
fn count_note(what: &str, n: &[f64]) -> String {
    let (lo, hi) = n
        .iter()
        .filter(|v| v.is_finite())
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), &v| {
            (a.min(v), b.max(v))
        });
    if !lo.is_finite() {
        format!("{what}: none")
    } else if lo.to_bits() == hi.to_bits() {
        format!("{what}: {lo}")
    } else {
        format!("{what}: {lo} to {hi}")
    }
}

/// A grid point's label without its friction (theory lines do not depend on it).
fn theory_key(label: &str) -> String {
    label
        .split(' ')
        .filter(|w| w.contains('=') && !w.starts_with("budget="))
        .collect::<Vec<_>>()
        .join(" ")
}

/// Makes every plot into `<dir>/plots/` (or `opts.out_dir`); returns the files written.
pub fn plot_dataset(dir: &Path, opts: &PlotOptions) -> Result<Vec<PathBuf>, PlotError> {
    crate::io::dataset::require_agg(dir)?;
    let out = opts.out_dir.clone().unwrap_or_else(|| dir.join("plots"));
    std::fs::create_dir_all(&out).map_err(|source| crate::io::IoError::Write {
        path: out.clone(),
        source,
    })?;
    let o = &opts.output;
    let mut files = Vec::new();
    // curves
    let (c, cp) = table(dir, "curves")?;
    let labels = point_labels(&c, &cp)?;
    let pt = f64s(&c, "point", &cp)?;
    let p = f64s(&c, "p_l0", &cp)?;
    let col = |n: &str| f64s(&c, n, &cp);
    let n_used = col("n_replicas")?;
    // replicas run per grid point: a mean over fewer (unconverged or failed replicas left out)
    // gets an open marker
    let plan = crate::io::dataset::load_plan(dir)?;
    let mut planned: BTreeMap<u32, f64> = BTreeMap::new();
    for j in &plan.replicas {
        *planned.entry(j.point as u32).or_default() += 1.0;
    }
    let fewer = |i: usize| n_used[i] < planned.get(&(pt[i] as u32)).copied().unwrap_or(0.0);
    let mut counts: Vec<i64> = planned.values().map(|&n| n as i64).collect();
    counts.dedup();
    let run_note = if counts.len() == 1 {
        format!("{} replicas per grid point", counts[0])
    } else {
        format!(
            "replicas per grid point: {}",
            labels
                .iter()
                .map(|(id, lab)| format!("{lab}: {}", planned.get(id).copied().unwrap_or(0.0)))
                .collect::<Vec<_>>()
                .join(", ")
        )
    };
    // (name, panel title, y label, mean, se, scale of the mean, theory, theory label)
    type Curve<'a> = (
        &'a str,
        &'a str,
        &'a str,
        &'a str,
        &'a str,
        f64,
        Option<&'a str>,
        &'a str,
    );
    let curves: [Curve; 4] = [
        (
            "f_wall",
            "Wall force",
            "F_w / 4, mean normal force per wall (F)",
            "f_wall_mean",
            "f_wall_se",
            0.25,
            Some("f_sq_paper"),
            "F_sq, one wall of the square arrangement",
        ),
        (
            "porosity",
            "Porosity",
            "porosity 1 - tau (1)",
            "porosity_mean",
            "porosity_se",
            1.0,
            Some("porosity_d_exact"),
            "1 - tau_d, dilute (exact n-gons)",
        ),
        (
            "z",
            "Contacts",
            "Z (contacts per membrane)",
            "z_mean",
            "z_se",
            1.0,
            None,
            "",
        ),
        (
            "f_contact",
            "Mean contact force",
            "mean contact force (F)",
            "f_contact_mean_mean",
            "f_contact_mean_se",
            1.0,
            Some("f_a_paper"),
            "F_a, prediction",
        ),
    ];
    let mut panels = Vec::new();
    for (name, ptitle, ylabel, mean, se, scale, theory, tlabel) in curves {
        let (m, s) = (col(mean)?, col(se)?);
        let th = match theory {
            Some(t) => Some(col(t)?),
            None => None,
        };
        let mut series = Vec::new();
        // (grid point label, label without friction, curve)
        type TheoryLine = (String, String, Vec<(f64, f64)>);
        let mut theory_lines: Vec<TheoryLine> = Vec::new();
        let mut any_fewer = false;
        for (k, (id, lab)) in labels.iter().enumerate() {
            let rows: Vec<usize> = (0..pt.len()).filter(|&i| pt[i] as u32 == *id).collect();
            let (all, few): (Vec<usize>, Vec<usize>) = rows.iter().partition(|&&i| !fewer(i));
            any_fewer |= !few.is_empty();
            for (part, open) in [(all, false), (few, true)] {
                if part.is_empty() {
                    continue;
                }
                series.push(Series {
                    // one legend entry per point; the open markers share one entry below
                    label: if open {
                        String::new()
                    } else {
                        format!("{lab}, measured (mean +- SE)")
                    },
                    xy: part.iter().map(|&i| (p[i], scale * m[i])).collect(),
                    err: super::figure::symmetric(
                        part.iter()
                            .map(|&i| if s[i].is_finite() { scale * s[i] } else { 0.0 }),
                    ),
                    mark: if open {
                        Mark::Points(super::figure::Marker::Ring)
                    } else {
                        Mark::marker(k)
                    },
                    color: k,
                });
            }
            if let Some(t) = &th {
                let xy: Vec<(f64, f64)> = rows
                    .iter()
                    .filter(|&&i| t[i].is_finite() && (name != "porosity" || t[i] > 0.0))
                    .map(|&i| (p[i], t[i]))
                    .collect();
                // one line per distinct curve: the same for points that differ in friction
                // alone where the prediction does not depend on it (F_sq, porosity), one per
                // point where it does (F_a divides by the measured Z)
                if !xy.is_empty() && !theory_lines.iter().any(|(_, _, d)| *d == xy) {
                    theory_lines.push((lab.clone(), theory_key(lab), xy));
                }
            }
        }
        if any_fewer {
            series.push(Series {
                label: "open: mean over fewer replicas than run (agg/curves n_replicas)".into(),
                xy: vec![(f64::NAN, f64::NAN)],
                err: None,
                mark: Mark::Points(super::figure::Marker::Ring),
                color: THEORY,
            });
        }
        let has_theory = !theory_lines.is_empty();
        let keys: Vec<String> = theory_lines.iter().map(|l| l.1.clone()).collect();
        for (j, (lab, key, xy)) in theory_lines.drain(..).enumerate() {
            // the short key where it names one line, the whole point label where it would not
            let shared = keys.iter().filter(|k| **k == key).count() > 1;
            let key = if shared { lab } else { key };
            series.push(Series {
                label: format!("theory {key}: {tlabel}"),
                xy,
                err: None,
                mark: Mark::Line(if j % 2 == 0 {
                    Dash::Dashed
                } else {
                    Dash::Dotted
                }),
                color: THEORY,
            });
        }
        let panel = Panel {
            title: ptitle.into(),
            x: Axis::linear(P_AXIS),
            y: Axis::linear(ylabel),
            series,
        };
        files.extend(
            Figure {
                title: format!("{ptitle} against P*l0"),
                panels: vec![Panel {
                    title: String::new(),
                    ..panel.clone()
                }],
                cols: 1,
                notes: [
                    "markers: measured, mean +- SE over replicas".to_string(),
                    run_note.clone(),
                ]
                .into_iter()
                .chain(has_theory.then(|| "grey lines: theory (MODEL.md section 7)".to_string()))
                .collect(),
            }
            .save(&out.join(format!("curves_{name}")), o)?,
        );
        if name != "f_contact" {
            panels.push(panel);
        }
    }
    files.extend(
        Figure {
            title: "F_w, porosity and Z against P*l0".into(),
            panels,
            cols: 3,
            notes: vec![
                "markers: measured, mean +- SE over replicas".into(),
                run_note.clone(),
                "grey dashed and dotted lines: theory (MODEL.md section 7)".into(),
            ],
        }
        .save(&out.join("curves"), &o.sized((1500, 560)))?,
    );
    // open channels against P*l0 (where the sweep recorded the analysis)
    let pn = col("pore_n_replicas")?;
    if pn.iter().any(|&n| n > 0.0) {
        files.extend(open_channels(&c, &cp, &labels, &out, o)?);
    }
    files.extend(force_plots(dir, &labels, &out, o)?);
    files.extend(area_plot(dir, &labels, opts.area_p_l0, &out, o)?);
    files.extend(moduli(dir, &out, o)?);
    files.extend(onset_plot(dir, &out, o)?);
    Ok(files)
}

/// `onset`: the Z and P*l0 at which the wall force first reaches each fraction of its final
/// value, against the finite-relaxation budget (log axis), one colour per grid point without
/// its budget and one marker per fraction; the quasi-static points of the same parameters are
/// horizontal dashed lines (the limit of an infinite budget). Only for sweeps with mode finite.
fn onset_plot(dir: &Path, out: &Path, o: &Output) -> Result<Vec<PathBuf>, PlotError> {
    let p = dir.join("agg").join("onset.parquet");
    if !p.exists() {
        return Ok(Vec::new());
    }
    let (t, tp) = table(dir, "onset")?;
    let labels = point_labels(&t, &tp)?;
    let col = |n: &str| f64s(&t, n, &tp);
    let (pt, fr, budget) = (col("point")?, col("fraction")?, col("budget")?);
    let mode = strings(&t, "mode", &tp)?;
    let (zm, zse, pm, pse) = (
        col("z_mean")?,
        col("z_se")?,
        col("p_l0_mean")?,
        col("p_l0_se")?,
    );
    let (on, onone) = (col("n_replicas")?, col("n_none")?);
    let finite: Vec<usize> = (0..pt.len())
        .filter(|&i| mode[i] == "finite" && budget[i].is_finite())
        .collect();
    if finite.is_empty() {
        return Ok(Vec::new());
    }
    let label_of: BTreeMap<u32, &str> = labels.iter().map(|(k, l)| (*k, l.as_str())).collect();
    // a point's family: its label without the budget (quasi-static points keep theirs whole)
    let family = |i: usize| -> String {
        // the point's label without its budget and without the index that tells apart points
        // differing only in keys the label leaves out (max_steps here)
        label_of[&(pt[i] as u32)]
            .split(" (point ")
            .next()
            .unwrap_or("")
            .split(' ')
            .filter(|w| !w.starts_with("budget="))
            .collect::<Vec<_>>()
            .join(" ")
    };
    let mut families: Vec<String> = finite.iter().map(|&i| family(i)).collect();
    families.sort();
    families.dedup();
    let mut fractions: Vec<f64> = finite.iter().map(|&i| fr[i]).collect();
    fractions.sort_by(f64::total_cmp);
    fractions.dedup();
    let (b_lo, b_hi) = finite.iter().fold((f64::INFINITY, 0.0f64), |(lo, hi), &i| {
        (lo.min(budget[i]), hi.max(budget[i]))
    });
    let mut panels = Vec::new();
    for (title, ylabel, mean, se) in [
        ("Z at the onset", "Z (contacts/membrane)", &zm, &zse),
        ("P*l0 at the onset", P_AXIS, &pm, &pse),
    ] {
        let mut series = Vec::new();
        for (c, fam) in families.iter().enumerate() {
            for (m, &f) in fractions.iter().enumerate() {
                let mut rows: Vec<usize> = finite
                    .iter()
                    .copied()
                    .filter(|&i| {
                        fr[i].to_bits() == f.to_bits() && family(i) == *fam && mean[i].is_finite()
                    })
                    .collect();
                rows.sort_by(|&a, &b| budget[a].total_cmp(&budget[b]));
                series.push(Series {
                    label: format!("{fam}: {}% of the final F_w", f * 100.0),
                    xy: rows.iter().map(|&i| (budget[i], mean[i])).collect(),
                    err: super::figure::symmetric(rows.iter().map(|&i| se[i].max(0.0))),
                    mark: Mark::marker(m),
                    color: c,
                });
                // the quasi-static limit of the same parameters
                let limit = (0..pt.len()).find(|&i| {
                    mode[i] == "quasistatic"
                        && fr[i].to_bits() == f.to_bits()
                        && family(i) == *fam
                        && mean[i].is_finite()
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
            count_note("replicas with an onset per point and fraction", &on),
            count_note("replicas without one (no wall force at the end)", &onone),
        ],
    }
    .save(&out.join("onset"), o)
}

fn open_channels(
    c: &arrow_array::RecordBatch,
    cp: &Path,
    labels: &[(u32, String)],
    out: &Path,
    o: &Output,
) -> Result<Vec<PathBuf>, PlotError> {
    let col = |n: &str| f64s(c, n, cp);
    let (pt, p, pn) = (col("point")?, col("p_l0")?, col("pore_n_replicas")?);
    let (span, open) = (col("pore_spanning_replicas")?, col("pore_open_mean")?);
    let (joint, oc) = (col("joint_spanning_replicas")?, col("open_contact_mean")?);
    let mut files = Vec::new();
    let mut series = Vec::new();
    for (k, (id, lab)) in labels.iter().enumerate() {
        let rows: Vec<usize> = (0..pt.len())
            .filter(|&i| pt[i] as u32 == *id && pn[i] > 0.0)
            .collect();
        let pick = |v: &[f64]| -> Vec<(f64, f64)> {
            rows.iter()
                .filter(|&&i| v[i].is_finite())
                .map(|&i| (p[i], v[i]))
                .collect()
        };
        series.push(Series {
            label: format!("{lab}: replicas with a pore path"),
            xy: pick(&span),
            err: None,
            mark: Mark::marker(0),
            color: k,
        });
        series.push(Series {
            label: format!("{lab}: replicas with a path through pores and open contacts"),
            xy: pick(&joint),
            err: None,
            mark: Mark::marker(2),
            color: k,
        });
        series.push(Series {
            label: format!("{lab}: open pore area / box area"),
            xy: pick(&open),
            err: None,
            mark: Mark::Line(Dash::Solid),
            color: k,
        });
        series.push(Series {
            label: format!("{lab}: open contacts / contacts"),
            xy: pick(&oc),
            err: None,
            mark: Mark::Line(Dash::Dotted),
            color: k,
        });
    }
    files.extend(
        Figure::single(
            "Open channels against P*l0",
            Axis::linear(P_AXIS),
            Axis::linear("fraction (1)"),
            series,
        )
        .with_notes(vec![
            "a path joins two opposite walls; open contacts carry less than record.open_force times the mean contact force".into(),
            count_note("replicas analysed per pressure", &pn),
        ])
        .save(&out.join("open_channels"), o)?,
    );
    // frustration: the same at each point's highest pressure against the fraction of
    // frictional membranes (where the sweep has friction mixed), one colour per rule
    let hf = col("high_fraction")?;
    let rule = strings(c, "mixed_rule", cp)?;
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
            let mut mine: Vec<usize> = rows.iter().copied().filter(|&i| rule[i] == *r).collect();
            mine.sort_by(|&a, &b| hf[a].total_cmp(&hf[b]).then(a.cmp(&b)));
            let pick = |v: &[f64]| -> Vec<(f64, f64)> {
                mine.iter()
                    .filter(|&&i| v[i].is_finite())
                    .map(|&i| (hf[i], v[i]))
                    .collect()
            };
            series.push(Series {
                label: format!("rule {r}: open contacts / contacts"),
                xy: pick(&oc),
                err: None,
                mark: Mark::Line(Dash::Solid),
                color: k,
            });
            series.push(Series {
                label: format!("rule {r}: replicas with a path through pores and open contacts"),
                xy: pick(&joint),
                err: None,
                mark: Mark::marker(2),
                color: k,
            });
            series.push(Series {
                label: format!("rule {r}: replicas with a pore path"),
                xy: pick(&span),
                err: None,
                mark: Mark::marker(0),
                color: k,
            });
        }
        files.extend(
            Figure::single(
                format!("Open paths against frustration at P*l0 = {pmax}"),
                Axis::linear(
                    "high_fraction: frictional share of membranes (rule pairs: of pairs) (1)",
                ),
                Axis::linear("fraction (1)"),
                series,
            )
            .save(&out.join("frustration"), o)?,
        );
    }
    Ok(files)
}

/// The force distributions: P(f) with fits and verdicts per pressure bin, CCDFs, and P(f) at
/// several Z.
fn force_plots(
    dir: &Path,
    labels: &[(u32, String)],
    out: &Path,
    o: &Output,
) -> Result<Vec<PathBuf>, PlotError> {
    let mut files = Vec::new();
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
    let hcount = f64s(&h, "count", &hp)?;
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
    let (vz, vlo, vhi) = (
        f64s(&t, "vuong_r_norm", &tp)?,
        f64s(&t, "vuong_norm_lo", &tp)?,
        f64s(&t, "vuong_norm_hi", &tp)?,
    );
    let (vs, verdict) = (
        strings(&t, "vs_model", &tp)?,
        strings(&t, "cluster_verdict", &tp)?,
    );
    // the fit row of (point, kind, bin, model) at the fixed cut f_min = 1
    let fit_row = |id: u32, kind: &str, b: u32, m: &str| {
        (0..tpt.len()).find(|&i| {
            tpt[i] as u32 == id
                && tkind[i] == kind
                && tnorm[i] == "mean"
                && tbin[i] as u32 == b
                && tmodel[i] == m
                && trule[i] == "fixed"
                && (tfmin[i] - crate::aggregate::HEADLINE_F_MIN).abs() < 1e-12
        })
    };
    let num = |v: f64| {
        if v.is_finite() {
            format!("{v:.3}")
        } else {
            "-".into()
        }
    };
    // one group: its data, fitted tails and a note with the parameters and the verdict
    let group = |id: u32, kind: &str, b: u32, k: usize, bl: &str, legend_fits: bool| {
        let rows: Vec<usize> = (0..hpt.len())
            .filter(|&i| {
                hpt[i] as u32 == id
                    && hkind[i] == kind
                    && hnorm[i] == "mean"
                    && hscale[i] == "lin"
                    && hbin[i] as u32 == b
            })
            .collect();
        if rows.is_empty() {
            return None;
        }
        let n_all = hn[rows[0]];
        let filled: Vec<usize> = rows.iter().copied().filter(|&i| hden[i] > 0.0).collect();
        let mut series = vec![Series {
            label: format!("{bl}: measured"),
            xy: filled
                .iter()
                .map(|&i| (0.5 * (hlo[i] + hhi[i]), hden[i]))
                .collect(),
            // the bin's count is Poisson: its exact one-sigma interval, asymmetric when small
            err: super::figure::poisson_bars(filled.iter().map(|&i| (hden[i], hcount[i]))),
            mark: Mark::marker(k),
            color: k,
        }];
        let ccdf = Series {
            label: bl.to_string(),
            xy: rows
                .iter()
                .filter(|&&i| hccdf[i] > 0.0)
                .map(|&i| (hlo[i], hccdf[i]))
                .collect(),
            err: None,
            mark: Mark::Line(Dash::Solid),
            color: k,
        };
        let mut note = format!("{bl}, {} contacts:", n_all as i64);
        for (m, dash) in [(Model::EXP, Dash::Dashed), (Model::HALFNORM, Dash::Dotted)] {
            let Some(r) = fit_row(id, kind, b, m.name()) else {
                continue;
            };
            if tstatus[r] != "ok" {
                note.push_str(&format!(" {} {};", m.name(), tstatus[r]));
                continue;
            }
            let xmax = rows.iter().map(|&i| hhi[i]).fold(1.0, f64::max);
            // the fitted tail density times the tail fraction, so that it sits on P(f)
            let frac = tn[r] / n_all;
            let xy: Vec<(f64, f64)> = (0..=60)
                .map(|s| 1.0 + (xmax - 1.0) * s as f64 / 60.0)
                .map(|x| (x, frac * logpdf(m, 1.0, [tp1[r], tp2[r]], x).exp()))
                .collect();
            series.push(Series {
                label: if legend_fits {
                    format!("{bl}: {} fit above f/<f> = 1", m.name())
                } else {
                    String::new()
                },
                xy,
                err: None,
                mark: Mark::Line(dash),
                color: k,
            });
            note.push_str(&format!(
                " {} {} {},",
                m.name(),
                m.0.param_names()[0],
                num(tp1[r])
            ));
        }
        if let Some(r) = fit_row(id, kind, b, Model::EXP.name())
            && !vs[r].is_empty()
        {
            note.push_str(&format!(
                " exp vs {}: z in [{}, {}] -> {} (pooled z {})",
                vs[r],
                num(vlo[r]),
                num(vhi[r]),
                if verdict[r].is_empty() {
                    "no verdict"
                } else {
                    verdict[r].as_str()
                },
                num(vz[r]),
            ));
        }
        if let Some(r) = fit_row(id, kind, b, Model::CEXP.name())
            && tstatus[r] == "ok"
        {
            note.push_str(&format!("; cexp beta {}", num(tp2[r])));
        }
        Some((series, ccdf, note))
    };
    let bins_of = |id: u32, kind: &str| {
        let mut v: Vec<(u32, f64, f64)> = (0..hpt.len())
            .filter(|&i| hpt[i] as u32 == id && hkind[i] == kind)
            .map(|i| (hbin[i] as u32, blo[i], bhi[i]))
            .collect();
        v.sort_by_key(|a| a.0);
        v.dedup_by(|a, b| a.0 == b.0);
        v
    };
    let mut z_panels: Vec<Panel> = Vec::new();
    // every Z bin with an ok exp fit at some point, in increasing Z: its colour and its place
    // in the legend
    let mut z_bins: Vec<(f64, f64)> = Vec::new();
    for (id, _) in labels {
        for (b, lo, hi) in bins_of(*id, "z") {
            if fit_row(*id, "z", b, Model::EXP.name()).is_some_and(|r| tstatus[r] == "ok") {
                z_bins.push((lo, hi));
            }
        }
    }
    z_bins.sort_by(|a, b| a.0.total_cmp(&b.0));
    z_bins.dedup_by(|a, b| a.0.to_bits() == b.0.to_bits());
    for (id, lab) in labels {
        let (mut pf, mut cc, mut notes) = (Vec::new(), Vec::new(), Vec::new());
        for (k, (b, lo, hi)) in bins_of(*id, "p_l0").into_iter().enumerate() {
            let bl = format!("P*l0 in [{lo:.1}, {hi:.1})");
            if let Some((s, c, n)) = group(*id, "p_l0", b, k, &bl, true) {
                pf.extend(s);
                cc.push(c);
                notes.push(n);
            }
        }
        if !pf.is_empty() {
            let slug = lab.replace(' ', "_").replace('=', "");
            files.extend(
                Figure::single(
                    format!("P(f/<f>), {lab}"),
                    Axis::linear("f / <f> (1)"),
                    Axis::log("P(f/<f>) (1)"),
                    pf,
                )
                .with_notes(
                    std::iter::once(
                        "fits at f/<f> >= 1; verdict by replica clusters: the 95% interval of Vuong's z bootstrapped over replicas (z < 0 favours halfnorm); the pooled z takes contacts as independent; bars: Poisson one-sigma intervals of the bin counts".to_string(),
                    )
                    .chain(notes)
                    .collect(),
                )
                .save(&out.join(format!("pf_{slug}")), o)?,
            );
            files.extend(
                Figure::single(
                    format!("CCDF of f/<f>, {lab}"),
                    Axis::linear("f / <f> (1)"),
                    Axis::log("P(F >= f) (1)"),
                    cc,
                )
                .save(&out.join(format!("ccdf_{slug}")), o)?,
            );
        }
        let mut zs = Vec::new();
        for (b, lo, hi) in bins_of(*id, "z") {
            // the Z bins with enough contacts for an ok exp fit, coloured alike in every panel
            let fitted =
                fit_row(*id, "z", b, Model::EXP.name()).is_some_and(|r| tstatus[r] == "ok");
            if !fitted {
                continue;
            }
            let k = z_bins
                .iter()
                .position(|e| e.0.to_bits() == lo.to_bits())
                .unwrap_or(0);
            let bl = format!("Z in [{lo:.2}, {hi:.2})");
            if let Some((s, _, _)) = group(*id, "z", b, k, &bl, false) {
                zs.extend(s);
            }
        }
        if !zs.is_empty() {
            z_panels.push(Panel {
                title: lab.clone(),
                x: Axis::linear("f / <f> (1)"),
                y: Axis::log("P(f/<f>) (1)"),
                series: zs,
            });
        }
    }
    if !z_panels.is_empty() {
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
        z_panels[0].series.splice(0..0, order);
        // the fits' styles, once in the legend (each drawn in the colour of its Z bin)
        for (name, dash) in [("exp", Dash::Dashed), ("halfnorm", Dash::Dotted)] {
            let last = z_panels.len() - 1;
            z_panels[last].series.push(Series {
                label: format!("{name} fit above f/<f> = 1 (colour of its Z bin)"),
                xy: vec![(f64::NAN, f64::NAN)],
                err: None,
                mark: Mark::Line(dash),
                color: THEORY,
            });
        }
        let cols = z_panels.len().min(2);
        let rows = z_panels.len().div_ceil(cols);
        files.extend(
            Figure {
                title: "P(f/<f>) at several Z, with the fitted tails".into(),
                panels: z_panels,
                cols,
                notes: vec![
                    "Z bins with an ok exp fit at f/<f> >= 1; parameters and verdicts: agg/tail_fits (bin_kind z)".into(),
                ],
            }
            .save(
                &out.join("pf_z"),
                &o.sized((1500, (440 * rows as u32).max(560))),
            )?,
        );
    }
    Ok(files)
}

fn area_plot(
    dir: &Path,
    labels: &[(u32, String)],
    at: Option<f64>,
    out: &Path,
    o: &Output,
) -> Result<Vec<PathBuf>, PlotError> {
    let (ah, ahp) = table(dir, "area_hist")?;
    let (ad, adp) = table(dir, "area_dist")?;
    let (apt, ap, alo, ahi, aden) = (
        f64s(&ah, "point", &ahp)?,
        f64s(&ah, "p_l0", &ahp)?,
        f64s(&ah, "x_lo", &ahp)?,
        f64s(&ah, "x_hi", &ahp)?,
        f64s(&ah, "density", &ahp)?,
    );
    let acount = f64s(&ah, "count", &ahp)?;
    let (dpt, dp, dmu, dsd, dks) = (
        f64s(&ad, "point", &adp)?,
        f64s(&ad, "p_l0", &adp)?,
        f64s(&ad, "gauss_mu", &adp)?,
        f64s(&ad, "gauss_sigma", &adp)?,
        f64s(&ad, "ks_d", &adp)?,
    );
    let mut series = Vec::new();
    let mut notes = Vec::new();
    for (k, (id, lab)) in labels.iter().enumerate() {
        let mine: Vec<usize> = (0..dpt.len()).filter(|&i| dpt[i] as u32 == *id).collect();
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
            .filter(|&i| apt[i] as u32 == *id && ap[i].to_bits() == pv.to_bits() && acount[i] > 0.0)
            .collect();
        series.push(Series {
            label: format!("{lab}, P*l0 = {pv}: measured"),
            xy: rows
                .iter()
                .map(|&i| (0.5 * (alo[i] + ahi[i]), aden[i]))
                .collect(),
            err: super::figure::poisson_bars(rows.iter().map(|&i| (aden[i], acount[i]))),
            mark: Mark::marker(k),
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
                label: format!("{lab}: Gaussian fit"),
                xy,
                err: None,
                mark: Mark::Line(Dash::Dashed),
                color: k,
            });
            notes.push(format!(
                "{lab}: mu = {mu:.4}, sigma = {sd:.4}, KS D = {:.3}",
                dks[d]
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

fn moduli(dir: &Path, out: &Path, o: &Output) -> Result<Vec<PathBuf>, PlotError> {
    use super::figure::{Marker, symmetric};
    let mut files = Vec::new();
    let (b, bp) = table(dir, "bulk_modulus")?;
    if b.num_rows() == 0 {
        return Ok(files);
    }
    let (be, bk, bse, bth) = (
        f64s(&b, "eps_l0", &bp)?,
        f64s(&b, "k_mean", &bp)?,
        f64s(&b, "k_se", &bp)?,
        f64s(&b, "k_theory", &bp)?,
    );
    let (kn, kflag) = (f64s(&b, "n_replicas", &bp)?, f64s(&b, "n_flagged", &bp)?);
    let fr = strings(&b, "friction", &bp)?;
    let mut series = Vec::new();
    let mut notes = vec![
        "filled: every replica's modulus used; open: fewer (flagged rearranged or nonlinear left out); bars: SE (none from one replica)".to_string(),
    ];
    let mut fs: Vec<String> = fr.clone();
    fs.sort();
    fs.dedup();
    let se = |v: &[f64], i: usize| if v[i].is_finite() { v[i] } else { 0.0 };
    // one series of points that used every replica, one of points that used fewer
    let split = |rows: &[usize], n: &[f64], run: &dyn Fn(usize) -> f64| {
        let (all, fewer): (Vec<usize>, Vec<usize>) = rows.iter().partition(|&&i| n[i] >= run(i));
        [(all, false), (fewer, true)]
    };
    for (k, f) in fs.iter().enumerate() {
        let mut rows: Vec<usize> = (0..be.len())
            .filter(|&i| &fr[i] == f && bk[i].is_finite())
            .collect();
        rows.sort_by(|&a, &c| be[a].total_cmp(&be[c]));
        for (part, open) in split(&rows, &kn, &|i| kn[i] + kflag[i]) {
            if part.is_empty() {
                continue;
            }
            series.push(Series {
                label: format!(
                    "K, friction {f}{} (mean +- SE)",
                    if open { ", fewer replicas" } else { "" }
                ),
                xy: part.iter().map(|&i| (be[i], bk[i])).collect(),
                err: symmetric(part.iter().map(|&i| se(&bse, i))),
                mark: Mark::Points(if open { Marker::Ring } else { Marker::Circle }),
                color: k,
            });
        }
        for &i in &rows {
            notes.push(format!(
                "{f}, E = {}: K from {} of {} replicas",
                be[i],
                kn[i] as i64,
                (kn[i] + kflag[i]) as i64
            ));
        }
    }
    let mut th: Vec<(f64, f64)> = (0..be.len()).map(|i| (be[i], bth[i])).collect();
    th.sort_by(|a, b| a.0.total_cmp(&b.0));
    th.dedup_by(|a, b| a.0.to_bits() == b.0.to_bits());
    series.push(Series {
        label: "prediction K = E / (2 r0)".into(),
        xy: th,
        err: None,
        mark: Mark::Line(Dash::Dashed),
        color: THEORY,
    });
    files.extend(
        Figure::single(
            "Bulk modulus against stiffness",
            Axis::linear("E = eps*l0 (F)"),
            Axis::linear("K (F / r0)"),
            series,
        )
        .with_notes(notes)
        .save(&out.join("bulk_modulus"), o)?,
    );
    // shear modulus relative to K, against E (where the sweep sheared): the mean of each
    // replica's own G / K over the replicas with both moduli
    let bg = f64s(&b, "g_mean", &bp)?;
    let (gk, gkse, gkn, gn, gflag) = (
        f64s(&b, "g_over_k", &bp)?,
        f64s(&b, "g_over_k_se", &bp)?,
        f64s(&b, "g_over_k_n", &bp)?,
        f64s(&b, "g_n_replicas", &bp)?,
        f64s(&b, "g_n_flagged", &bp)?,
    );
    if bg.iter().any(|g| g.is_finite()) {
        let mut series = Vec::new();
        let mut notes = vec![
            "per-replica G / K, mean +- SE over the replicas with both moduli used; filled: every replica; open: fewer".to_string(),
        ];
        for (k, f) in fs.iter().enumerate() {
            let mut rows: Vec<usize> = (0..be.len())
                .filter(|&i| &fr[i] == f && gk[i].is_finite())
                .collect();
            rows.sort_by(|&a, &c| be[a].total_cmp(&be[c]));
            let run = |i: usize| (kn[i] + kflag[i]).max(gn[i] + gflag[i]);
            for (part, open) in split(&rows, &gkn, &run) {
                if part.is_empty() {
                    continue;
                }
                series.push(Series {
                    label: format!(
                        "G / K, friction {f}{} (mean +- SE)",
                        if open { ", fewer replicas" } else { "" }
                    ),
                    xy: part.iter().map(|&i| (be[i], gk[i])).collect(),
                    err: symmetric(part.iter().map(|&i| se(&gkse, i))),
                    mark: Mark::Points(if open { Marker::Ring } else { Marker::Circle }),
                    color: k,
                });
            }
            for &i in &rows {
                notes.push(format!(
                    "{f}, E = {}: G / K from {} of {} replicas",
                    be[i],
                    gkn[i] as i64,
                    run(i) as i64
                ));
            }
        }
        let mut es: Vec<f64> = be.clone();
        es.sort_by(f64::total_cmp);
        es.dedup_by(|a, b| a.to_bits() == b.to_bits());
        series.push(Series {
            label: "free energy: G = 0".into(),
            xy: es.iter().map(|&e| (e, 0.0)).collect(),
            err: None,
            mark: Mark::Line(Dash::Dashed),
            color: THEORY,
        });
        files.extend(
            Figure::single(
                "Shear modulus against stiffness",
                Axis::linear("E = eps*l0 (F)"),
                Axis::linear("G / K (1)"),
                series,
            )
            .with_notes(notes)
            .save(&out.join("shear_modulus"), o)?,
        );
    }
    Ok(files)
}
