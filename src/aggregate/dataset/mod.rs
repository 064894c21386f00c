//! `softgrain aggregate`: from a dataset directory to `<dir>/agg/*.parquet`.
//!
//! Reads the plan (`_plan.json`) and, replica by replica in plan order, the `steps`, `membranes`
//! and `contacts` part files of replicas with status `done`; it never reruns a simulation. Only
//! inflation records whose relaxation converged (or ramp records) enter the statistics;
//! unconverged ones are counted. Contacts are reduced on the fly to 24 bytes each (two
//! normalised forces, a pressure bin, a Z bin and the replica), so memory grows with the number
//! of contacts, never with the size of the files. Groups are processed in sorted order with
//! generators seeded from the master seed and the group key: aggregating twice, or aggregating a
//! sharded run, writes identical files.
//!
//! Files: [`read`] (one replica's contribution), [`tables`] (one grid point's tables).

mod read;
mod tables;

use read::*;
use tables::*;

use crate::aggregate::fit::{FitSpec, ValidFitSpec};
use crate::io::agg_schema::AggTable;
use crate::io::dataset::Dataset;
use crate::io::store::{ReplicaState, Verify};
use crate::io::tables::encode;
use crate::io::{DataTable, IoError, StagedDir, write_atomic};
use crate::progress::Meter;
use crate::progress::Progress;
use crate::sweep::ReplicaJob;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::time::Duration;

/// Options of `aggregate`.
#[derive(Clone, Debug)]
pub struct AggregateOptions {
    /// Tail-fit settings.
    pub fit: FitSpec,
    /// Number of equal-width P*l0 bins per grid point (over the recorded pressures > 0).
    pub p_bins: usize,
    /// Width of the Z bins.
    pub z_bin_width: f64,
    /// Linear histogram bin width (in units of the force scale).
    pub hist_width: f64,
    /// Logarithmic histogram bins per decade.
    pub hist_per_decade: usize,
    /// Leave damaged replicas out (counted) instead of refusing to aggregate.
    pub skip_damaged: bool,
    /// Aggregate while a writer runs (the replicas committed when it starts); refused by
    /// default.
    pub allow_partial: bool,
    /// Use bulk and shear moduli flagged `rearranged` or `nonlinear` too (left out and counted by
    /// default).
    pub include_flagged_k: bool,
    /// Use inflation records that ran out of `relax.max_steps` too (left out and counted by
    /// default).
    pub include_unconverged: bool,
    /// The fractions of the final wall force of `agg/onset` (`None`: the sweep's
    /// `record.onset`).
    pub onset: Option<Vec<f64>>,
    /// Where the tables go (`None`: `<dir>/agg/`); the directory is replaced as a whole.
    pub out: Option<std::path::PathBuf>,
    /// Progress display.
    pub progress: Progress,
    /// Seconds between progress log lines when not on a terminal.
    pub log_interval: Duration,
}

impl Default for AggregateOptions {
    fn default() -> Self {
        AggregateOptions {
            fit: FitSpec::default(),
            p_bins: 4,
            z_bin_width: 0.5,
            hist_width: 0.1,
            hist_per_decade: 10,
            skip_damaged: false,
            allow_partial: false,
            include_flagged_k: false,
            include_unconverged: false,
            onset: None,
            out: None,
            progress: Progress::Quiet,
            log_interval: Duration::from_secs(30),
        }
    }
}

/// What `aggregate` wrote.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct AggregateReport {
    /// Replicas read.
    pub replicas: usize,
    /// Replicas skipped (failed or missing).
    pub skipped: usize,
    /// Contacts read.
    pub contacts: u64,
    /// Contacts dropped as zero-force (below the relaxation tolerance).
    pub zero_contacts: u64,
    /// Inflation records that ran out of `relax.max_steps` (left out, or used with
    /// `include_unconverged`).
    pub unconverged_records: u64,
    /// Damaged replicas left out (with `skip_damaged`).
    pub damaged: usize,
    /// Files written.
    pub files: Vec<PathBuf>,
}

/// Progress units of one replica's share of the fits.
const PROGRESS_PER_REPLICA: u64 = 1000;

/// Aggregates the dataset in `dir` into `dir/agg/`.
///
/// Replicas are read commit by commit; a grid point is folded and fitted as soon as its last
/// finished replica has been read, and its samples are dropped then, so memory holds the grid
/// points in flight (one or two when replicas were written in plan order, as the runner
/// schedules them), not the dataset. The tables are written into a new directory that replaces
/// `agg/` as a whole ([`StagedDir`]): a failed or interrupted aggregate leaves the old `agg/`
/// (or none). A plan none of whose replicas has data is an error.
pub fn aggregate(dir: &Path, opts: &AggregateOptions) -> Result<AggregateReport, IoError> {
    refuse_while_writing(dir, opts)?;
    let ds = Dataset::open(dir, Verify::Quick)?;
    let plan = &ds.plan;
    let spec: ValidFitSpec = opts.fit.clone().check().map_err(|e| IoError::Format {
        path: dir.to_path_buf(),
        message: e.to_string(),
    })?;
    let onset: &[f64] = opts.onset.as_deref().unwrap_or(&plan.record.onset);
    if let Err(m) = crate::params::registry::check_fractions(onset) {
        return Err(IoError::Format {
            path: dir.to_path_buf(),
            message: format!("onset fractions: {m}"),
        });
    }
    let mut job_of_point: BTreeMap<usize, &ReplicaJob> = BTreeMap::new();
    for job in &plan.replicas {
        job_of_point.entry(job.point).or_insert(job);
    }
    // finished replicas per grid point: when all of a point's are read, it is complete
    let mut expect: BTreeMap<usize, usize> = BTreeMap::new();
    for job in &plan.replicas {
        if ds.state(job).status() == Some("done") {
            *expect.entry(job.point).or_default() += 1;
        }
    }
    require_data(dir, &ds, expect.values().sum())?;
    let meter = Meter::new(
        "aggregate",
        PROGRESS_PER_REPLICA * expect.values().sum::<usize>() as u64,
        opts.progress,
        opts.log_interval,
    );
    let fold = Fold {
        dir,
        ds: &ds,
        opts,
        onset,
        spec: &spec,
        job_of_point: &job_of_point,
        meter: &meter,
    };
    let mut report = AggregateReport::default();
    let done = fold.points(&expect, &mut report)?;
    meter.finish();
    if report.replicas == 0 {
        return Err(IoError::Format {
            path: dir.to_path_buf(),
            message: format!(
                "no replica of sweep '{}' could be read ({} damaged and skipped); `softgrain status` names them",
                plan.name, report.damaged
            ),
        });
    }
    fold.write(&done, &mut report)?;
    Ok(report)
}

/// Refuses while a writer holds the dataset (unless `allow_partial`).
fn refuse_while_writing(dir: &Path, opts: &AggregateOptions) -> Result<(), IoError> {
    let writers = crate::io::store::live_writers(dir);
    if writers.is_empty() || opts.allow_partial {
        return Ok(());
    }
    Err(IoError::Format {
        path: dir.to_path_buf(),
        message: format!(
            "a writer is running ({}): wait for it, or pass --allow-partial to aggregate the replicas committed so far",
            writers
                .iter()
                .map(|w| format!("{} pid {} on {}", w.writer, w.pid, w.host))
                .collect::<Vec<_>>()
                .join(", ")
        ),
    })
}

/// A plan none of whose replicas has data (none finished, none damaged) is an error that
/// counts the replicas by state.
fn require_data(dir: &Path, ds: &Dataset, finished: usize) -> Result<(), IoError> {
    let plan = &ds.plan;
    let n_damaged = plan
        .replicas
        .iter()
        .filter(|j| matches!(ds.state(j), ReplicaState::Damaged { .. }))
        .count();
    // (damaged replicas are named by the reading)
    if finished > 0 || n_damaged > 0 {
        return Ok(());
    }
    let mut by: BTreeMap<String, usize> = BTreeMap::new();
    for job in &plan.replicas {
        *by.entry(ds.state(job).status().unwrap_or("pending").to_string())
            .or_default() += 1;
    }
    let counts: Vec<String> = by.iter().map(|(k, n)| format!("{n} {k}")).collect();
    Err(IoError::Format {
        path: dir.to_path_buf(),
        message: format!(
            "no replica of sweep '{}' has data here ({} planned: {}); `softgrain run` writes them, `softgrain status` shows what is there",
            plan.name,
            plan.replicas.len(),
            counts.join(", ")
        ),
    })
}

/// One aggregation: the dataset, its options and the fit specification.
struct Fold<'a> {
    dir: &'a Path,
    ds: &'a Dataset,
    opts: &'a AggregateOptions,
    onset: &'a [f64],
    spec: &'a ValidFitSpec,
    job_of_point: &'a BTreeMap<usize, &'a ReplicaJob>,
    meter: &'a Meter,
}

impl Fold<'_> {
    /// The tables of a grid point from its contributions.
    fn tables(&self, point: usize, cs: BTreeMap<usize, Contribution>) -> PointTables {
        point_tables(
            point,
            cs,
            self.job_of_point,
            self.opts,
            self.spec,
            self.ds.plan.master_seed,
            self.meter,
        )
    }

    /// Reads the finished replicas commit by commit and folds each grid point as soon as its
    /// last one (of `expect`) is read; counts into `report`.
    fn points(
        &self,
        expect: &BTreeMap<usize, usize>,
        report: &mut AggregateReport,
    ) -> Result<BTreeMap<usize, PointTables>, IoError> {
        let ds = self.ds;
        let mut pending: BTreeMap<usize, BTreeMap<usize, Contribution>> = BTreeMap::new();
        let mut done: BTreeMap<usize, PointTables> = BTreeMap::new();
        let tables = [
            DataTable::Replicas,
            DataTable::Steps,
            DataTable::Membranes,
            DataTable::Contacts,
        ];
        let mut used = std::collections::BTreeSet::new();
        let mut totals = (0u64, 0u64, 0u64);
        report.damaged = ds.for_each(&tables, self.opts.skip_damaged, |job, batches| {
            if ds.state(job).status() != Some("done") {
                return Ok(());
            }
            let c = contribution(self.dir, job, batches, self.opts, self.onset)?;
            used.insert(job.index);
            totals.0 += c.unconverged_at.len() as u64;
            totals.1 += c.contacts;
            totals.2 += c.zero_contacts;
            let mine = pending.entry(job.point).or_default();
            mine.insert(job.index, c);
            if mine.len() == expect[&job.point] {
                let cs = pending.remove(&job.point).expect("just inserted");
                done.insert(job.point, self.tables(job.point, cs));
            }
            Ok(())
        })?;
        // points with replicas left out (damaged and skipped) complete here
        for (pt, cs) in std::mem::take(&mut pending) {
            done.insert(pt, self.tables(pt, cs));
        }
        report.replicas = used.len();
        report.skipped = ds.plan.replicas.len() - used.len();
        (
            report.unconverged_records,
            report.contacts,
            report.zero_contacts,
        ) = totals;
        Ok(done)
    }

    /// Writes every aggregate table and the checksums into a new `agg/` that replaces the old
    /// one as a whole.
    fn write(
        &self,
        done: &BTreeMap<usize, PointTables>,
        report: &mut AggregateReport,
    ) -> Result<(), IoError> {
        let (dir, opts, plan) = (self.dir, self.opts, &self.ds.plan);
        let prov = crate::io::provenance(serde_json::json!({
            "aggregate_of": plan.name,
            "plan_hash": plan.hash,
            "fit": opts.fit.provenance(),
            "p_bins": opts.p_bins, "z_bin_width": opts.z_bin_width,
            "include_unconverged": opts.include_unconverged, "onset": self.onset, "unconverged_records": report.unconverged_records,
            "replicas_used": report.replicas, "contacts": report.contacts, "zero_contacts_dropped": report.zero_contacts,
        }))
        .to_string();
        let agg = opts.out.clone().unwrap_or_else(|| dir.join("agg"));
        let staged = StagedDir::new(&agg)?;
        let concat = |t: AggTable| {
            let e = self.tables(usize::MAX, BTreeMap::new());
            let parts: Vec<&arrow_array::RecordBatch> = done.values().map(|p| p.batch(t)).collect();
            arrow_select::concat::concat_batches(&e.batch(t).schema(), parts)
                .expect("every grid point's table has the same schema")
        };
        let mut sums = crate::io::dataset::AggSums {
            files: BTreeMap::new(),
        };
        for t in AggTable::ALL {
            let p = agg.join(t.path(dir).file_name().expect("a file name"));
            let name = p.file_name().expect("a file name");
            let bytes = encode(&concat(t), &prov, &p)?;
            write_atomic(&staged.path().join(name), &bytes)?;
            sums.files.insert(
                name.to_string_lossy().to_string(),
                (bytes.len() as u64, crate::io::store::hash::sha256(&bytes)),
            );
            report.files.push(p);
        }
        write_atomic(
            &staged.path().join(crate::io::dataset::AGG_CHECKSUMS),
            &crate::io::store::seal::seal_json(&sums),
        )?;
        staged.commit()?;
        if opts.out.is_none() {
            crate::io::dataset::refresh_agg_schema(dir)?;
        }
        Ok(())
    }
}
