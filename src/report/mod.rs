//! The morning report of a dataset (`softgrain report DIR`): one self-contained HTML page,
//! `DIR/report.html`, with every figure inline as SVG, no script, no external resource.
//!
//! It reads only the dataset's files (plan, replica tables, snapshots, `agg/`), never
//! simulates, and is byte-identical for the same dataset (no clock, sorted content). What is
//! missing (not aggregated, no snapshots, replicas not run) is said in the page, not an error.
//! Sections: the sweep and its provenance; replicas by status with the failures' messages,
//! wall time and throughput; the figures (packings at the highest pressure with force chains,
//! the curves with theory, P(f/<f>) with the fitted tails, areas); the tail-fit verdicts per
//! grid point and pressure bin; the data dictionary; the commands that remake each figure.

mod html;
mod tails;

use crate::io::DataTable;
use crate::io::dataset::{Dataset, load_plan, status};
use crate::io::schema::{Replicas, Table};
use crate::io::store::Verify;
use crate::plot::PlotError;
use crate::plot::charts::{PlotOptions, plot_dataset};
use crate::plot::figure::Output;
use html::{STYLE, figure, figure_in, inline_svg};
pub use html::{esc, markdown_to_html};
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

/// Why a report cannot be written.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum ReportError {
    /// The dataset cannot be read (not a dataset, damaged plan).
    #[error(transparent)]
    Io(#[from] crate::io::IoError),
    /// A figure cannot be drawn.
    #[error(transparent)]
    Plot(#[from] PlotError),
}

/// Writes `dir/report.html` (atomically) and returns its path.
pub fn report(dir: &Path) -> Result<PathBuf, ReportError> {
    let html = render(dir)?;
    let path = dir.join("report.html");
    crate::io::store::write_output(&path, html.as_bytes())?;
    Ok(path)
}

/// The report of `dir` as HTML text (deterministic).
pub fn render(dir: &Path) -> Result<String, ReportError> {
    crate::io::dataset::require_agg(dir)?;
    let plan = load_plan(dir)?;
    let st = status(dir, Verify::Quick)?;
    let d = dir.display().to_string();
    let mut h = String::new();
    let _ = write!(
        h,
        "<!DOCTYPE html>\n<html lang=\"en\">\n<head>\n<meta charset=\"utf-8\">\n<title>softgrain report: {}</title>\n<style>{STYLE}</style>\n</head>\n<body>\n<h1>Sweep <code>{}</code></h1>\n",
        esc(&plan.name),
        esc(&plan.name)
    );
    if !plan.description.is_empty() {
        let _ = writeln!(h, "<p>{}</p>", esc(&plan.description));
    }
    tails::summary(&mut h, dir, &plan, &st)?;
    provenance(&mut h, dir, &plan);
    replicas(&mut h, dir, &plan, &st)?;
    figures(&mut h, dir, &plan)?;
    // data dictionary and commands
    h.push_str("<h2>Data dictionary</h2>\n");
    h.push_str(&markdown_to_html(&crate::io::schema::markdown_dictionary()));
    let _ = write!(
        h,
        "<h2>Commands</h2>\n<table>\n<tr><td>status</td><td><code>softgrain status {d}</code></td></tr>\n<tr><td>aggregate</td><td><code>softgrain aggregate {d}</code></td></tr>\n<tr><td>every figure</td><td><code>softgrain plot {d}</code></td></tr>\n<tr><td>a packing</td><td><code>softgrain render {d} --replica ID --p-l0 P</code></td></tr>\n<tr><td>this report</td><td><code>softgrain report {d}</code></td></tr>\n</table>\n</body>\n</html>\n",
        d = esc(&d)
    );
    Ok(h)
}

/// The sweep and its provenance: hashes, versions, the grid and its axes.
fn provenance(h: &mut String, dir: &Path, plan: &crate::sweep::Plan) {
    let schema: serde_json::Value = std::fs::read_to_string(dir.join("_schema.json"))
        .ok()
        .and_then(|t| serde_json::from_str(&t).ok())
        .unwrap_or(serde_json::Value::Null);
    let get = |k: &str| {
        schema
            .get(k)
            .map(|v| v.to_string().trim_matches('"').to_string())
            .unwrap_or_else(|| "unknown".into())
    };
    h.push_str("<table>\n");
    for (k, v) in [
        ("plan hash", plan.hash.clone()),
        ("physics version", plan.physics_version.to_string()),
        ("written by softgrain", get("engine_version")),
        ("commit of the writer", get("git_commit")),
        (
            "report made by",
            format!(
                "softgrain {} ({})",
                env!("CARGO_PKG_VERSION"),
                env!("SOFTGRAIN_GIT_COMMIT")
            ),
        ),
        ("master seed", plan.master_seed.to_string()),
        (
            "grid",
            format!(
                "{} points x {} seeds = {} replicas",
                plan.n_points,
                plan.seeds_per_point,
                plan.replicas.len()
            ),
        ),
    ] {
        let _ = writeln!(h, "<tr><th>{}</th><td>{}</td></tr>", esc(k), esc(&v));
    }
    h.push_str("</table>\n");
    if plan.axes.is_empty() {
        h.push_str("<p>No axes: every replica has the same parameters.</p>\n");
    } else {
        h.push_str("<table>\n<tr><th>axis</th><th>values</th></tr>\n");
        for a in &plan.axes {
            let vals: Vec<String> = a.values.iter().map(|v| v.join(", ")).collect();
            let _ = writeln!(
                h,
                "<tr><td><code>{}</code></td><td>{}</td></tr>",
                esc(&a.keys.join(" + ")),
                esc(&vals.join(" | "))
            );
        }
        h.push_str("</table>\n");
    }
}

/// Replicas by status, the failures' stop reasons and messages, damaged and pending ones.
fn replicas(
    h: &mut String,
    dir: &Path,
    plan: &crate::sweep::Plan,
    st: &crate::io::dataset::StatusReport,
) -> Result<(), ReportError> {
    h.push_str("<h2>Replicas</h2>\n<table>\n<tr><th>planned</th><th>done</th><th>failed</th><th>pending</th><th>damaged</th></tr>\n");
    let _ = writeln!(
        h,
        "<tr><td>{}</td><td class=\"ok\">{}</td><td class=\"{}\">{}</td><td>{}</td><td class=\"{}\">{}</td></tr>\n</table>",
        st.planned,
        st.done,
        if st.failed > 0 { "bad" } else { "ok" },
        st.failed,
        st.pending,
        if st.damaged.is_empty() { "ok" } else { "bad" },
        st.damaged.len()
    );
    let ds = Dataset::open(dir, Verify::Quick)?;
    let (mut wall, mut psteps, mut n_rep) = (0.0, 0i64, 0usize);
    let mut fails: Vec<(usize, String, String, String)> = Vec::new();
    for job in &plan.replicas {
        let Ok(Some(r)) = ds.read::<Replicas>(job, DataTable::Replicas) else {
            continue;
        };
        for i in 0..r.len() {
            wall += r.wall_time_s[i];
            psteps += r.point_steps[i];
            n_rep += 1;
            let stop = r.stop[i].0.as_str();
            if !crate::relax::StopReason::DATA_NAMES.contains(&stop) {
                fails.push((
                    job.index,
                    job.id.clone(),
                    stop.to_string(),
                    r.stop_message[i].clone(),
                ));
            }
        }
    }
    if n_rep > 0 {
        let _ = writeln!(
            h,
            "<p>{n_rep} replicas written: {:.1} s of replica time, {:.3e} point-steps ({:.3e} per second of replica time).</p>",
            wall,
            psteps as f64,
            if wall > 0.0 {
                psteps as f64 / wall
            } else {
                0.0
            }
        );
    }
    if !fails.is_empty() {
        h.push_str("<table>\n<tr><th>replica</th><th>id</th><th>stop</th><th>message</th></tr>\n");
        for (i, id, stop, msg) in &fails {
            let _ = writeln!(
                h,
                "<tr><td>{i}</td><td><code>{}</code></td><td class=\"bad\">{}</td><td>{}</td></tr>",
                esc(id),
                esc(stop),
                esc(msg)
            );
        }
        h.push_str("</table>\n");
    }
    if !st.damaged.is_empty() {
        h.push_str("<p class=\"missing\">Damaged replicas (rerun <code>softgrain run</code> to redo them):</p>\n<ul>\n");
        for (id, f, why) in &st.damaged {
            let _ = writeln!(
                h,
                "<li><code>{}</code>: {} ({})</li>",
                esc(id),
                esc(why),
                esc(&f.display().to_string())
            );
        }
        h.push_str("</ul>\n");
    }
    if st.pending > 0 {
        let _ = writeln!(
            h,
            "<p class=\"missing\">{} replicas not run yet: <code>softgrain run</code> on the sweep file resumes.</p>",
            st.pending
        );
    }
    Ok(())
}

/// The figures: packings, then the standard plots as SVG drawn into a scratch directory,
/// inlined and removed again, then the verdict table.
fn figures(h: &mut String, dir: &Path, plan: &crate::sweep::Plan) -> Result<(), ReportError> {
    let d = dir.display().to_string();
    // figures: the standard plots as SVG into a scratch directory, inlined, then removed
    h.push_str("<h2>Packings at the highest pressure</h2>\n");
    packings(h, dir, plan)?;
    let aggregated = dir.join("agg").join("curves.parquet").exists();
    if !aggregated {
        let _ = writeln!(
            h,
            "<p class=\"missing\">Not aggregated: run <code>softgrain aggregate {}</code>, then the report again, for the curves, force distributions, fits and areas.</p>",
            esc(&d)
        );
    } else {
        let scratch = scratch_dir(dir);
        let opts = PlotOptions {
            output: Output {
                svg: true,
                png: false,
                pdf: false,
                ..Output::default()
            },
            out_dir: Some(scratch.clone()),
            area_p_l0: None,
        };
        let made = plot_dataset(dir, &opts);
        let svg = |name: &str| inline_svg(&scratch.join(format!("{name}.svg")));
        let cmd = |only: &str| format!("softgrain plot {d} --only {only}");
        if let Ok(files) = &made {
            h.push_str("<h2>Against pressure</h2>\n");
            if let Some(s) = svg("curves") {
                figure(
                    h,
                    &s,
                    "F_w per wall, porosity and Z against P*l0, with the theory lines.",
                    &cmd("curves"),
                );
            }
            if let Some(s) = svg("curves_f_contact") {
                figure(
                    h,
                    &s,
                    "Mean contact force against P*l0, with the prediction F_a.",
                    &cmd("curves_f_contact"),
                );
            }
            for extra in [
                "open_channels",
                "frustration",
                "bulk_modulus",
                "shear_modulus",
                "onset",
            ] {
                if let Some(s) = svg(extra) {
                    figure(h, &s, &format!("{extra}."), &cmd(extra));
                }
            }
            h.push_str("<h2>Force distributions</h2>\n");
            let mut stems: Vec<String> = files
                .iter()
                .filter(|f| f.extension().is_some_and(|e| e == "svg"))
                .filter_map(|f| f.file_stem().map(|s| s.to_string_lossy().to_string()))
                .filter(|s| s.starts_with("pf_") && s != "pf_z")
                .collect();
            stems.sort();
            for s in &stems {
                if let Some(x) = svg(s) {
                    figure(
                        h,
                        &x,
                        "P(f/<f>) per pressure bin with the fitted exp and halfnorm tails, parameters and verdicts.",
                        &cmd(s),
                    );
                }
            }
            if let Some(s) = svg("pf_z") {
                figure(
                    h,
                    &s,
                    "P(f/<f>) at several Z with the fitted tails.",
                    &cmd("pf_z"),
                );
            }
            h.push_str("<h2>Areas</h2>\n");
            if let Some(s) = svg("area_distribution") {
                figure(
                    h,
                    &s,
                    "Reduced areas at the highest pressure with their Gaussian fits.",
                    &cmd("area_distribution"),
                );
            }
        }
        let _ = std::fs::remove_dir_all(&scratch);
        if let Err(e) = made {
            let _ = writeln!(
                h,
                "<p class=\"missing\">The figures could not be made: {}</p>",
                esc(&e.to_string())
            );
        }
        tails::verdicts(h, dir, plan)?;
    }
    Ok(())
}

/// A scratch directory for the figures, inside the dataset (removed again).
fn scratch_dir(dir: &Path) -> PathBuf {
    dir.join(format!(".report-{}.tmp", std::process::id()))
}

/// One packing per grid point at its highest recorded pressure (the first replica with
/// snapshots), or why there is none.
fn packings(h: &mut String, dir: &Path, plan: &crate::sweep::Plan) -> Result<(), ReportError> {
    use crate::plot::render::{Packings, Scales, Shade, load_frames, pick};
    let mut seen = std::collections::BTreeSet::new();
    let mut any = false;
    for job in plan.replicas.iter().filter(|j| j.snapshots) {
        if !seen.insert(job.point) {
            continue;
        }
        let Ok((id, label, frames)) = load_frames(dir, Some(&job.id)) else {
            continue;
        };
        let Ok(f) = pick(&frames, None, None) else {
            continue;
        };
        let pic = Packings {
            frames: vec![f],
            label: label.clone(),
            shade: Shade::Contacts,
            scales: Scales::of(std::iter::once(f)),
            cols: 1,
        };
        let mut svg = String::new();
        {
            use crate::plot::figure::Drawing;
            use plotters::prelude::*;
            crate::plot::register_font();
            let root = SVGBackend::with_string(&mut svg, (900, 780)).into_drawing_area();
            pic.draw_on(&root, 1.0).map_err(|m| PlotError::Draw {
                path: dir.to_path_buf(),
                message: m,
            })?;
            root.present().map_err(|e| PlotError::Draw {
                path: dir.to_path_buf(),
                message: e.to_string(),
            })?;
        }
        let start = svg.find("<svg").unwrap_or(0);
        figure_in(
            h,
            "half",
            &svg[start..],
            &format!("Grid point {}: {label}, replica {id}.", job.point),
            &format!(
                "softgrain render {} --replica {} --color contacts",
                dir.display(),
                &id[..id.len().min(8)]
            ),
        );
        any = true;
    }
    if !any {
        h.push_str("<p class=\"missing\">No snapshots: the sweep did not record them, or their replicas have not run. Set <code>[record] snapshots_every</code> (and <code>snapshot_seeds</code>) in the sweep file.</p>\n");
    }
    Ok(())
}
