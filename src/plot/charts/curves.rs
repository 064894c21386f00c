//! `curves`, `curves_<quantity>`: the step observables' ensemble means against P*l0 with the
//! theory lines (MODEL.md section 7).

use super::{Grid, P_AXIS, nan, required};
use crate::io::agg_schema::{AggTable, Curves};
use crate::plot::PlotError;
use crate::plot::figure::{
    Axis, Dash, Figure, Mark, Marker, Output, Panel, Series, THEORY, symmetric,
};
use std::path::{Path, PathBuf};

/// One quantity against P*l0: its mean and SE per row, the scale the plot shows it at, and the
/// prediction beside it.
struct Quantity {
    name: &'static str,
    title: &'static str,
    ylabel: &'static str,
    mean: Vec<f64>,
    se: Vec<f64>,
    scale: f64,
    theory: Option<(Vec<f64>, &'static str)>,
}

fn quantities(c: &Curves) -> [Quantity; 4] {
    [
        Quantity {
            name: "f_wall",
            title: "Wall force",
            ylabel: "F_w / 4, mean normal force per wall (F)",
            mean: c.f_wall_mean.clone(),
            se: nan(&c.f_wall_se),
            scale: 0.25,
            theory: Some((
                c.f_sq_paper.clone(),
                "F_sq, one wall of the square arrangement",
            )),
        },
        Quantity {
            name: "porosity",
            title: "Porosity",
            ylabel: "porosity 1 - tau (1)",
            mean: c.porosity_mean.clone(),
            se: nan(&c.porosity_se),
            scale: 1.0,
            theory: Some((nan(&c.porosity_d_exact), "1 - tau_d, dilute (exact n-gons)")),
        },
        Quantity {
            name: "z",
            title: "Contacts",
            ylabel: "Z (contacts per membrane)",
            mean: c.z_mean.clone(),
            se: nan(&c.z_se),
            scale: 1.0,
            theory: None,
        },
        Quantity {
            name: "f_contact",
            title: "Mean contact force",
            ylabel: "mean contact force (F)",
            mean: c.f_contact_mean_mean.clone(),
            se: nan(&c.f_contact_mean_se),
            scale: 1.0,
            theory: Some((nan(&c.f_a_paper), "F_a, prediction")),
        },
    ]
}

/// The note on the replicas run per grid point.
fn run_note(grid: &Grid) -> String {
    let mut counts: Vec<usize> = grid.points.iter().map(|p| p.planned).collect();
    counts.sort_unstable();
    counts.dedup();
    if counts.len() == 1 {
        format!("{} replicas per grid point", counts[0])
    } else {
        format!(
            "replicas per grid point: {}",
            grid.points
                .iter()
                .map(|p| format!("{}: {}", p.label, p.planned))
                .collect::<Vec<_>>()
                .join(", ")
        )
    }
}

/// The curves figures, one per quantity and one of F_w, porosity and Z together.
pub(super) fn plots(
    dir: &Path,
    grid: &Grid,
    out: &Path,
    o: &Output,
) -> Result<Vec<PathBuf>, PlotError> {
    let f = required(dir, AggTable::Curves)?;
    let (pt, c) = (f.points()?, f.read::<Curves>()?);
    let note = run_note(grid);
    let mut files = Vec::new();
    let mut panels = Vec::new();
    for q in quantities(&c) {
        let (panel, has_theory) = panel(&q, grid, &pt, &c);
        files.extend(
            Figure {
                title: format!("{} against P*l0", q.title),
                panels: vec![Panel {
                    title: String::new(),
                    ..panel.clone()
                }],
                cols: 1,
                notes: [
                    "markers: measured, mean +- SE over replicas".to_string(),
                    note.clone(),
                ]
                .into_iter()
                .chain(has_theory.then(|| "grey lines: theory (MODEL.md section 7)".to_string()))
                .collect(),
            }
            .save(&out.join(format!("curves_{}", q.name)), o)?,
        );
        if q.name != "f_contact" {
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
                note,
                "grey dashed and dotted lines: theory (MODEL.md section 7)".into(),
            ],
        }
        .save(&out.join("curves"), &o.sized((1500, 560)))?,
    );
    Ok(files)
}

/// A prediction's line: the grid point's label, its theory key, the curve.
type TheoryLine = (String, String, Vec<(f64, f64)>);

/// One quantity's panel (and whether it has theory lines): per grid point the means over every
/// replica run (filled) and over fewer (open markers), then one line per distinct prediction.
fn panel(q: &Quantity, grid: &Grid, pt: &[usize], c: &Curves) -> (Panel, bool) {
    let p = &c.p_l0;
    // a mean over fewer replicas than run (unconverged or failed ones left out)
    let fewer = |i: usize| (c.n_replicas[i] as usize) < grid.planned(pt[i]);
    let mut series = Vec::new();
    let mut theory_lines: Vec<TheoryLine> = Vec::new();
    let mut any_fewer = false;
    for (k, g) in grid.points.iter().enumerate() {
        let rows: Vec<usize> = (0..pt.len()).filter(|&i| pt[i] == g.id).collect();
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
                    format!("{}, measured (mean +- SE)", g.label)
                },
                xy: part.iter().map(|&i| (p[i], q.scale * q.mean[i])).collect(),
                err: symmetric(part.iter().map(|&i| {
                    if q.se[i].is_finite() {
                        q.scale * q.se[i]
                    } else {
                        0.0
                    }
                })),
                mark: if open {
                    Mark::Points(Marker::Ring)
                } else {
                    Mark::marker(k)
                },
                color: k,
            });
        }
        if let Some((t, _)) = &q.theory {
            let xy: Vec<(f64, f64)> = rows
                .iter()
                .filter(|&&i| t[i].is_finite() && (q.name != "porosity" || t[i] > 0.0))
                .map(|&i| (p[i], t[i]))
                .collect();
            // one line per distinct curve: the same for points that differ in friction alone
            // where the prediction does not depend on it (F_sq, porosity), one per point where
            // it does (F_a divides by the measured Z)
            if !xy.is_empty() && !theory_lines.iter().any(|(_, _, d)| *d == xy) {
                theory_lines.push((g.label.clone(), g.theory_key.clone(), xy));
            }
        }
    }
    if any_fewer {
        series.push(Series {
            label: "open: mean over fewer replicas than run (agg/curves n_replicas)".into(),
            xy: vec![(f64::NAN, f64::NAN)],
            err: None,
            mark: Mark::Points(Marker::Ring),
            color: THEORY,
        });
    }
    let has_theory = !theory_lines.is_empty();
    let keys: Vec<String> = theory_lines.iter().map(|l| l.1.clone()).collect();
    let tlabel = q.theory.as_ref().map_or("", |t| t.1);
    for (j, (lab, key, xy)) in theory_lines.into_iter().enumerate() {
        // the short key where it names one line, the whole point label where it would not
        let shared = keys.iter().filter(|k| **k == key).count() > 1;
        let key = if shared { lab } else { key };
        series.push(Series {
            label: if key.is_empty() {
                format!("theory: {tlabel}")
            } else {
                format!("theory {key}: {tlabel}")
            },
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
        title: q.title.into(),
        x: Axis::linear(P_AXIS),
        y: Axis::linear(q.ylabel),
        series,
    };
    (panel, has_theory)
}
