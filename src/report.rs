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

use crate::io::DataTable;
use crate::io::dataset::{Dataset, load_plan, status};
use crate::io::schema::{Replicas, Table};
use crate::io::store::Verify;
use crate::plot::PlotError;
use crate::plot::charts::{PlotOptions, plot_dataset};
use crate::plot::figure::Output;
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

/// HTML-escapes text.
pub fn esc(s: &str) -> String {
    let mut o = String::with_capacity(s.len());
    for c in s.chars() {
        match c {
            '&' => o.push_str("&amp;"),
            '<' => o.push_str("&lt;"),
            '>' => o.push_str("&gt;"),
            '"' => o.push_str("&quot;"),
            '\'' => o.push_str("&#39;"),
            c => o.push(c),
        }
    }
    o
}

/// Markdown (CommonMark with pipe tables, as the data dictionary is written) as HTML, by
/// pulldown-cmark. Raw HTML in the text is escaped, not passed through.
pub fn markdown_to_html(md: &str) -> String {
    use pulldown_cmark::{Event, Options, Parser, html};
    let parser = Parser::new_ext(md, Options::ENABLE_TABLES).map(|e| match e {
        Event::Html(t) | Event::InlineHtml(t) => Event::Text(t),
        e => e,
    });
    let mut out = String::new();
    html::push_html(&mut out, parser);
    out
}

/// An SVG file's document, ready to inline (the XML declaration dropped).
fn inline_svg(path: &Path) -> Option<String> {
    let text = std::fs::read_to_string(path).ok()?;
    let start = text.find("<svg")?;
    Some(text[start..].trim_end().to_string())
}

fn figure(out: &mut String, svg: &str, caption: &str, command: &str) {
    figure_in(out, "", svg, caption, command)
}

fn figure_in(out: &mut String, class: &str, svg: &str, caption: &str, command: &str) {
    let class = if class.is_empty() {
        String::new()
    } else {
        format!(" class=\"{class}\"")
    };
    let _ = write!(
        out,
        "<figure{class}>\n{svg}\n<figcaption>{}<br><code>{}</code></figcaption>\n</figure>\n",
        esc(caption),
        esc(command)
    );
}

const STYLE: &str = "body{font-family:sans-serif;max-width:1560px;margin:1em auto;padding:0 1em;color:#222}\
h1{font-size:1.6em}h2{border-bottom:1px solid #ccc;margin-top:1.6em}\
table{border-collapse:collapse;margin:.5em 0;font-size:.9em}\
td,th{border:1px solid #ccc;padding:2px 6px;text-align:left;vertical-align:top}\
th{background:#f2f2f2}figure{margin:1em 0}figure svg{max-width:100%;height:auto}\
figcaption{font-size:.9em;color:#444}.missing{color:#a33}code{font-size:.95em}\
.ok{color:#262}.bad{color:#a33}figure.half{display:inline-block;width:49%;vertical-align:top;margin:.5em 0}";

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
    summary(&mut h, dir, &st)?;
    // the sweep and its provenance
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
    // replicas by status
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
    // figures: the standard plots as SVG into a scratch directory, inlined, then removed
    h.push_str("<h2>Packings at the highest pressure</h2>\n");
    packings(&mut h, dir, &plan)?;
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
                    &mut h,
                    &s,
                    "F_w per wall, porosity and Z against P*l0, with the theory lines.",
                    &cmd("curves"),
                );
            }
            if let Some(s) = svg("curves_f_contact") {
                figure(
                    &mut h,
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
                    figure(&mut h, &s, &format!("{extra}."), &cmd(extra));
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
                        &mut h,
                        &x,
                        "P(f/<f>) per pressure bin with the fitted exp and halfnorm tails, parameters and verdicts.",
                        &cmd(s),
                    );
                }
            }
            if let Some(s) = svg("pf_z") {
                figure(
                    &mut h,
                    &s,
                    "P(f/<f>) at several Z with the fitted tails.",
                    &cmd("pf_z"),
                );
            }
            h.push_str("<h2>Areas</h2>\n");
            if let Some(s) = svg("area_distribution") {
                figure(
                    &mut h,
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
        verdicts(&mut h, dir)?;
    }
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

/// The tail-fit verdicts per grid point and pressure bin at f_min = 1 (normalisation f/<f>).
/// The headline rows of `tail_fits`: P*l0 bins, forces over the packing's mean, the fixed cut
/// f/<f> >= 1 (the cut the verdict table and the summary report).
fn headline(kind: &str, norm: &str, rule: &str, f_min: f64) -> bool {
    kind == "p_l0"
        && norm == "mean"
        && rule == "fixed"
        && (f_min - crate::aggregate::HEADLINE_F_MIN).abs() < 1e-12
}

/// The first screen: what ran, what failed, and per friction and pressure bin which tail the
/// grid points prefer, how many agree, and what the replica-cluster intervals say.
fn summary(
    h: &mut String,
    dir: &Path,
    st: &crate::io::dataset::StatusReport,
) -> Result<(), ReportError> {
    use crate::aggregate::columns::{f64s, strings};
    h.push_str("<section id=\"summary\">\n<h2>Summary</h2>\n");
    let _ = writeln!(
        h,
        "<p>{} replicas planned: <strong>{} done</strong>, <span class=\"{}\">{} failed</span>, {} pending, <span class=\"{}\">{} damaged</span>{}.</p>",
        st.planned,
        st.done,
        if st.failed > 0 { "bad" } else { "ok" },
        st.failed,
        st.pending,
        if st.damaged.is_empty() { "ok" } else { "bad" },
        st.damaged.len(),
        if st.failed > 0 {
            " (stop reasons under Replicas)"
        } else {
            ""
        }
    );
    let p = dir.join("agg").join("tail_fits.parquet");
    if !p.exists() {
        h.push_str("<p class=\"missing\">Not aggregated: no tail fits yet (<code>softgrain results DIR</code>).</p>\n</section>\n");
        return Ok(());
    }
    let t = crate::io::read::read_table(&p)?;
    let (kind, norm, rule, fmin, model) = (
        strings(&t, "bin_kind", &p)?,
        strings(&t, "normalisation", &p)?,
        strings(&t, "f_min_rule", &p)?,
        f64s(&t, "f_min", &p)?,
        strings(&t, "model", &p)?,
    );
    let (fr, bin, lo, hi) = (
        strings(&t, "friction", &p)?,
        f64s(&t, "bin_index", &p)?,
        f64s(&t, "bin_lo", &p)?,
        f64s(&t, "bin_hi", &p)?,
    );
    let (verdict, pooled, vs, status) = (
        strings(&t, "cluster_verdict", &p)?,
        strings(&t, "verdict", &p)?,
        strings(&t, "vs_model", &p)?,
        strings(&t, "status", &p)?,
    );
    let (favour, n_llr) = (f64s(&t, "rep_llr_favour", &p)?, f64s(&t, "rep_llr_n", &p)?);
    // (friction, bin) -> rows of exp against its partner
    let mut groups: std::collections::BTreeMap<(String, i64), Vec<usize>> = Default::default();
    for i in 0..kind.len() {
        if headline(&kind[i], &norm[i], &rule[i], fmin[i]) && model[i] == "exp" {
            groups
                .entry((fr[i].clone(), bin[i] as i64))
                .or_default()
                .push(i);
        }
    }
    if groups.is_empty() {
        h.push_str("<p>No tail fits at f/&lt;f&gt; &ge; 1 over P*l0 bins.</p>\n</section>\n");
        return Ok(());
    }
    h.push_str("<p>Contact-force tails f/&lt;f&gt; &ge; 1, exp against halfnorm, per grid point by replica clusters: a point prefers a tail when the 95% interval of Vuong's statistic, bootstrapped over whole replicas, excludes 0 (replicas, not contacts, are independent). <em>Replicas</em> counts the replicas whose own log-likelihood ratio favours the preferred tail. The pooled test takes every contact as independent and is shown for comparison only.</p>\n<table>\n<tr><th>friction</th><th>P*l0 bin</th><th>grid points</th><th>preferred tail (replica clusters)</th><th>points agreeing</th><th>replicas</th><th>pooled test (contacts as independent)</th></tr>\n");
    for ((f, _), rows) in &groups {
        let lo_p = rows.iter().map(|&i| lo[i]).fold(f64::INFINITY, f64::min);
        let hi_p = rows
            .iter()
            .map(|&i| hi[i])
            .fold(f64::NEG_INFINITY, f64::max);
        let mut count: std::collections::BTreeMap<&str, usize> = Default::default();
        for &i in rows {
            let v = if status[i] != "ok" || verdict[i].is_empty() {
                "no verdict"
            } else {
                verdict[i].as_str()
            };
            *count.entry(v).or_default() += 1;
        }
        let (best, n_best) = count
            .iter()
            .filter(|(v, _)| **v != "no verdict")
            .max_by(|a, b| a.1.cmp(b.1).then(b.0.cmp(a.0)))
            .map_or(("no verdict", 0), |(v, n)| (*v, *n));
        let tie = count
            .iter()
            .filter(|(v, n)| **v != "no verdict" && **n == n_best)
            .count()
            > 1;
        let best = if tie { "split" } else { best };
        let partner = rows.first().map_or("halfnorm", |&i| vs[i].as_str());
        // replicas whose own ratio favours the preferred tail (exp rows count those for exp)
        let (mut k_for, mut k_all) = (0i64, 0i64);
        for &i in rows {
            if favour[i].is_finite() && n_llr[i].is_finite() {
                k_all += n_llr[i] as i64;
                k_for += if best == partner {
                    (n_llr[i] - favour[i]) as i64
                } else {
                    favour[i] as i64
                };
            }
        }
        let replicas = if k_all == 0 || !(best == partner || best == "exp") {
            "-".to_string()
        } else {
            format!("{k_for} of {k_all}")
        };
        let mut pooled_count: std::collections::BTreeMap<&str, usize> = Default::default();
        for &i in rows {
            if status[i] == "ok" && !pooled[i].is_empty() {
                *pooled_count.entry(pooled[i].as_str()).or_default() += 1;
            }
        }
        let pooled_text = pooled_count
            .iter()
            .map(|(v, n)| format!("{v} at {n}"))
            .collect::<Vec<_>>()
            .join(", ");
        let _ = writeln!(
            h,
            "<tr><td>{}</td><td>[{:.1}, {:.1})</td><td>{}</td><td><strong>{}</strong></td><td>{} of {}</td><td>{}</td><td>{}</td></tr>",
            esc(f),
            lo_p,
            hi_p,
            rows.len(),
            esc(best),
            if best == "split" { 0 } else { n_best },
            rows.len(),
            esc(&replicas),
            esc(if pooled_text.is_empty() {
                "-"
            } else {
                &pooled_text
            })
        );
    }
    h.push_str("</table>\n<p>Per grid point in the verdict table below.</p>\n</section>\n");
    Ok(())
}

fn verdicts(h: &mut String, dir: &Path) -> Result<(), ReportError> {
    use crate::aggregate::columns::{f64s, strings};
    let p = dir.join("agg").join("tail_fits.parquet");
    if !p.exists() {
        return Ok(());
    }
    let t = crate::io::read::read_table(&p)?;
    let (pt, kind, norm, bin) = (
        f64s(&t, "point", &p)?,
        strings(&t, "bin_kind", &p)?,
        strings(&t, "normalisation", &p)?,
        f64s(&t, "bin_index", &p)?,
    );
    let (lo, hi, model, rule, fmin) = (
        f64s(&t, "bin_lo", &p)?,
        f64s(&t, "bin_hi", &p)?,
        strings(&t, "model", &p)?,
        strings(&t, "f_min_rule", &p)?,
        f64s(&t, "f_min", &p)?,
    );
    let (fr, e) = (strings(&t, "friction", &p)?, f64s(&t, "eps_l0", &p)?);
    let n_boot = f64s(&t, "n_boot", &p)?;
    let (favour, n_llr, pooled) = (
        f64s(&t, "rep_llr_favour", &p)?,
        f64s(&t, "rep_llr_n", &p)?,
        strings(&t, "verdict", &p)?,
    );
    let (vs, z, zlo, zhi, verdict, gof, status, n, p2) = (
        strings(&t, "vs_model", &p)?,
        f64s(&t, "vuong_r_norm", &p)?,
        f64s(&t, "vuong_norm_lo", &p)?,
        f64s(&t, "vuong_norm_hi", &p)?,
        strings(&t, "cluster_verdict", &p)?,
        f64s(&t, "gof_p", &p)?,
        strings(&t, "status", &p)?,
        f64s(&t, "n_tail", &p)?,
        f64s(&t, "p2", &p)?,
    );
    let num = |v: f64| {
        if v.is_finite() {
            format!("{v:.3}")
        } else {
            "-".into()
        }
    };
    h.push_str("<h2 id=\"verdicts\">Tail-fit verdicts</h2>\n<p>f/&lt;f&gt; &ge; 1, per grid point and P*l0 bin: the better of exp and halfnorm by replica clusters (the 95% interval of Vuong's statistic, bootstrapped over whole replicas, excludes 0; z &lt; 0 favours halfnorm), the replicas whose own log-likelihood ratio favours exp, the pooled statistic and its verdict (every contact taken as independent: for comparison only), the exp fit's goodness-of-fit p, and cexp's beta. <em>inconclusive</em> where the data do not decide.</p>\n<table>\n<tr><th>point</th><th>friction</th><th>E</th><th>P*l0 bin</th><th>tail contacts</th><th>exp vs</th><th>95% cluster interval of z</th><th>verdict</th><th>replicas for exp</th><th>pooled z</th><th>pooled verdict</th><th>exp GoF p</th><th>cexp beta</th><th>status</th></tr>\n");
    let fixed = |i: usize| headline(&kind[i], &norm[i], &rule[i], fmin[i]);
    let mut rows: Vec<usize> = (0..pt.len())
        .filter(|&i| fixed(i) && model[i] == "exp")
        .collect();
    rows.sort_by(|&a, &b| pt[a].total_cmp(&pt[b]).then(bin[a].total_cmp(&bin[b])));
    for i in rows {
        let cexp = (0..pt.len()).find(|&j| {
            fixed(j)
                && model[j] == "cexp"
                && pt[j].to_bits() == pt[i].to_bits()
                && bin[j].to_bits() == bin[i].to_bits()
        });
        let class = if verdict[i] == "inconclusive" || verdict[i].is_empty() {
            ""
        } else {
            " class=\"ok\""
        };
        let _ = writeln!(
            h,
            "<tr><td>{}</td><td>{}</td><td>{}</td><td>[{:.1}, {:.1})</td><td>{}</td><td>{}</td><td>[{}, {}]</td><td{class}>{}</td><td>{}</td><td>{}</td><td>{}</td><td>{}</td><td>{}</td><td>{}</td></tr>",
            pt[i] as i64,
            esc(&fr[i]),
            e[i],
            lo[i],
            hi[i],
            n[i] as i64,
            esc(&vs[i]),
            num(zlo[i]),
            num(zhi[i]),
            esc(if verdict[i].is_empty() {
                "-"
            } else {
                &verdict[i]
            }),
            if favour[i].is_finite() && n_llr[i] > 0.0 {
                format!("{} of {}", favour[i] as i64, n_llr[i] as i64)
            } else {
                "-".into()
            },
            num(z[i]),
            esc(if pooled[i].is_empty() {
                "-"
            } else {
                &pooled[i]
            }),
            esc(&crate::aggregate::fit::gof_p_text(
                Some(gof[i]),
                n_boot[i] as i64
            )),
            cexp.map_or("-".into(), |j| if status[j] == "ok" {
                num(p2[j])
            } else {
                esc(&status[j])
            }),
            esc(&status[i]),
        );
    }
    h.push_str("</table>\n");
    Ok(())
}
