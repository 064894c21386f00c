//! The results of a dataset in one step: the aggregate tables (`agg/`), the standard plots
//! (`plots/`) and the report (`report.html`). `softgrain run` ends with it and the Slurm final
//! job runs it (`softgrain results DIR`).
//!
//! It is resumable: what it made is recorded in `_results.json` (sealed) with a fingerprint of
//! its inputs (the plan, which replicas are finished and how, the build). When nothing changed
//! and every file it made is still there and intact, it does nothing and says so.

use crate::aggregate::{AggregateOptions, AggregateReport};
use crate::io::IoError;
use crate::io::dataset::Dataset;
use crate::io::store::{self, Verify};
use crate::plot::charts::{PlotOptions, plot_dataset};
use crate::plot::figure::Output;
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

/// The record of what was made, in the dataset directory.
pub const RESULTS_FILE: &str = "_results.json";

/// Why results cannot be made.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum ResultsError {
    /// The dataset cannot be read or aggregated, or a file cannot be written.
    #[error(transparent)]
    Io(#[from] IoError),
    /// A figure cannot be drawn.
    #[error(transparent)]
    Plot(#[from] crate::plot::PlotError),
    /// The report cannot be written.
    #[error(transparent)]
    Report(#[from] crate::report::ReportError),
}

/// What [`results`] did.
#[derive(Debug)]
pub struct ResultsReport {
    /// The report's path.
    pub report: PathBuf,
    /// Nothing changed since the last results: nothing was redone.
    pub up_to_date: bool,
    /// The aggregation, when it ran.
    pub aggregate: Option<AggregateReport>,
    /// Plot files written (0 when up to date).
    pub plots: Vec<PathBuf>,
}

/// The sealed record of the last results.
#[derive(Serialize, Deserialize, PartialEq, Eq, Debug)]
struct Made {
    /// Fingerprint of the inputs ([`fingerprint`]).
    fingerprint: String,
    /// Files made, relative to the dataset directory.
    files: Vec<String>,
}

/// A fingerprint of what the results depend on: the plan, the finished replicas with their
/// status (a finished replica's rows never change: replicas are deterministic and a rerun
/// writes the same records), the aggregation options and the build.
fn fingerprint(dir: &Path, opts: &AggregateOptions) -> Result<String, IoError> {
    let ds = Dataset::open(dir, Verify::Quick)?;
    let mut text = format!(
        "plan {}\nbuild {} {}\nfit {:?}\np_bins {} z_bin_width {} hist {} {} flagged_k {} unconverged {} onset {:?}\n",
        ds.plan.hash,
        env!("CARGO_PKG_VERSION"),
        crate::io::git_commit(),
        opts.fit,
        opts.p_bins,
        opts.z_bin_width,
        opts.hist_width,
        opts.hist_per_decade,
        opts.include_flagged_k,
        opts.include_unconverged,
        opts.onset,
    );
    for job in &ds.plan.replicas {
        let s = ds.state(job).status().unwrap_or("pending");
        text.push_str(&format!("{} {s}\n", job.id));
    }
    Ok(store::hash::sha256(text.as_bytes()))
}

/// The last results' record, when it is intact and every file it names is there (and `agg/`
/// passes its checksums).
fn last_made(dir: &Path) -> Option<Made> {
    let bytes = std::fs::read(dir.join(RESULTS_FILE)).ok()?;
    let body = store::seal::unseal(&bytes).ok()?;
    let made: Made = serde_json::from_slice(body).ok()?;
    let all_there = made
        .files
        .iter()
        .all(|f| std::fs::symlink_metadata(dir.join(f)).is_ok_and(|m| m.is_file() && m.len() > 0));
    (all_there && crate::io::dataset::check_agg(dir).is_empty() && dir.join("agg").is_dir())
        .then_some(made)
}

/// Aggregates `dir`, draws the standard plots (SVG and PNG into `dir/plots/`) and writes
/// `dir/report.html`, unless the last results were made from the same inputs and are intact.
/// `force` makes them again regardless.
pub fn results(
    dir: &Path,
    opts: &AggregateOptions,
    force: bool,
) -> Result<ResultsReport, ResultsError> {
    let fp = fingerprint(dir, opts)?;
    let report_path = dir.join("report.html");
    if !force && last_made(dir).is_some_and(|made| made.fingerprint == fp) {
        return Ok(ResultsReport {
            report: report_path,
            up_to_date: true,
            aggregate: None,
            plots: Vec::new(),
        });
    }
    let agg = crate::aggregate::aggregate(dir, opts)?;
    let plots = plot_dataset(
        dir,
        &PlotOptions {
            output: Output::default(),
            out_dir: None,
            area_p_l0: None,
        },
    )?;
    let report = crate::report::report(dir)?;
    let rel = |p: &Path| -> String {
        p.strip_prefix(dir)
            .unwrap_or(p)
            .to_string_lossy()
            .into_owned()
    };
    let mut files: Vec<String> = plots.iter().map(|p| rel(p)).collect();
    files.push(rel(&report));
    // a writer that committed replicas meanwhile changed the inputs: the record says what the
    // results were made from, so that the next call makes them again
    let made = Made {
        fingerprint: fp,
        files,
    };
    store::fsx::write_file(
        &dir.join(RESULTS_FILE),
        &store::seal::seal_json(&made),
        false,
    )?;
    Ok(ResultsReport {
        report,
        up_to_date: false,
        aggregate: Some(agg),
        plots,
    })
}
