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

use super::fit::{FitSpec, ValidFitSpec, gaussian_fit};
use crate::io::agg_schema::{
    AggTable, AreaDist, AreaDistRow, AreaHist, AreaHistRow, BulkModulus, BulkModulusRow, Curves,
    CurvesRow, FitGroups, FitGroupsRow, ForceHist, ForceHistRow, Onset, OnsetRow, TailFits,
    TailFitsRow,
};
use crate::io::agg_schema::{BinKind, HistScale, Normalisation as Norm};
use crate::io::dataset::Dataset;
use crate::io::schema::{Contacts, Membranes, Replicas, Steps, Table, part, point_batch};
use crate::io::store::{ReplicaState, Verify};
use crate::io::tables::encode;
use crate::io::{DataTable, IoError, StagedDir, write_atomic};
use crate::progress::Meter;
use crate::progress::Progress;
use crate::protocol::Stage;
use crate::sweep::ReplicaJob;
use crate::sweep::seed::sha256_hex;
use crate::theory;
use rayon::prelude::*;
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

/// One contact reduced to what the statistics need.
#[derive(Clone, Copy, Debug)]
struct Sample {
    /// f / <f> of its packing.
    by_mean: f64,
    /// f / F_a, F_a averaged over the contact's two membranes.
    by_fa: f64,
    p_bin: u16,
    z_bin: u16,
    /// Plan index of its replica (the bootstrap's cluster).
    replica: u32,
}

/// The step observables that the curves average, of one replica at one pressure.
#[derive(Clone, Copy, Debug)]
struct CurveSample {
    f_wall: f64,
    porosity: f64,
    z: f64,
    f_contact_mean: f64,
    area_mean: f64,
    p_wall: f64,
    /// Largest point force of the record.
    residual: f64,
    /// Fraction of its (non-zero) contacts carrying less than their mean force, where the
    /// contacts were recorded.
    weak: Option<f64>,
    /// Open-channel analysis, where the sweep recorded it.
    pore: Option<PoreSample>,
}

/// The open-channel analysis of one replica at one pressure.
#[derive(Clone, Copy, Debug)]
struct PoreSample {
    /// Open pore fraction.
    open: f64,
    /// The pore space joins two opposite walls.
    spans: bool,
    /// The joint view (pores and open contacts) joins two opposite walls.
    joint_spans: bool,
    /// Fraction of open contacts (none without contacts).
    open_contacts: Option<f64>,
}

/// Everything collected for one grid point.
#[derive(Default)]
struct PointAcc {
    samples: Vec<Sample>,
    /// P*l0 (bits) -> one sample per replica.
    curves: BTreeMap<u64, Vec<CurveSample>>,
    /// P*l0 (bits) -> reduced areas of every membrane of every replica.
    areas: BTreeMap<u64, Vec<f64>>,
    /// Bulk moduli of the replicas that have a trusted one (flag `ok`), or every one with
    /// `include_flagged_k`.
    bulk: Vec<f64>,
    /// Bulk moduli left out for their flag.
    bulk_flagged: usize,
    /// Shear moduli, as `bulk`.
    shear: Vec<f64>,
    /// Shear moduli left out for their flag.
    shear_flagged: usize,
    /// G/K of each replica whose K and G are both used.
    g_over_k: Vec<f64>,
    /// The residuals of the records that gave force samples.
    residuals: Vec<RecordResidual>,
    /// P*l0 (bits) -> inflation records there that ran out of `relax.max_steps`.
    unconverged: BTreeMap<u64, u32>,
    /// Onset fraction (bits) -> each replica's onset, or none.
    onsets: BTreeMap<u64, Vec<Option<crate::observables::Onset>>>,
}

/// How far from balance one record that gave force samples was, and which bins it fed.
#[derive(Clone, Copy, Debug)]
struct RecordResidual {
    p_bin: u16,
    z_bin: u16,
    /// Largest point force.
    residual: f64,
    /// The same over the relaxation's force scale max(P*l0, 1e-3 E).
    relative: f64,
}

/// Mean and largest residual (absolute and relative) of a set of records.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
struct ResidualStats {
    mean: f64,
    max: f64,
    rel_max: f64,
}

impl ResidualStats {
    fn of<'a>(rs: impl Iterator<Item = &'a RecordResidual>) -> ResidualStats {
        let (mut n, mut sum, mut max, mut rel_max) = (0usize, 0.0, 0.0f64, 0.0f64);
        for r in rs {
            n += 1;
            sum += r.residual;
            max = max.max(r.residual);
            rel_max = rel_max.max(r.relative);
        }
        ResidualStats {
            mean: if n > 0 { sum / n as f64 } else { f64::NAN },
            max,
            rel_max,
        }
    }
}

impl Norm {
    fn of(self, s: &Sample) -> f64 {
        match self {
            Norm::Mean => s.by_mean,
            Norm::Fa => s.by_fa,
        }
    }
}

/// One force group: the normalised forces of one bin of one grid point.
struct Group {
    point: usize,
    kind: BinKind,
    bin: u16,
    norm: Norm,
    lo: f64,
    hi: f64,
    xs: Vec<f64>,
    /// The replica of each sample.
    clusters: Vec<u32>,
    /// How far from balance the group's records were.
    residual: ResidualStats,
}

impl Group {
    /// The seed of every draw of this group: a hash of the master seed and the group key.
    fn seed(&self, master: u64) -> u64 {
        let key = format!(
            "{master}/{}/{}/{}/{}",
            self.point,
            self.kind.name(),
            self.bin,
            self.norm.name()
        );
        u64::from_str_radix(&sha256_hex(key.as_bytes())[..16], 16).expect("hex")
    }

    fn row(&self) -> FitGroupsRow {
        FitGroupsRow {
            bin_kind: self.kind,
            bin_index: i32::from(self.bin),
            bin_lo: self.lo,
            bin_hi: self.hi,
            normalisation: self.norm,
            n_samples: self.xs.len() as i64,
            residual_mean: self.residual.mean,
            residual_max: self.residual.max,
            residual_rel_max: self.residual.rel_max,
        }
    }
}

fn p_bin_edges(job: &ReplicaJob, k: usize) -> Vec<f64> {
    let ps: Vec<f64> = job
        .protocol
        .schedule
        .iter()
        .cloned()
        .filter(|p| *p > 0.0)
        .collect();
    let (lo, hi) = match (ps.first(), ps.last()) {
        (Some(a), Some(b)) => (*a, *b),
        _ => (0.0, 1.0),
    };
    if hi <= lo {
        return vec![lo, lo + 1.0];
    }
    (0..=k)
        .map(|i| lo + (hi - lo) * i as f64 / k as f64)
        .collect()
}

fn bin_of(edges: &[f64], x: f64) -> u16 {
    let k = edges.len() - 1;
    (0..k).find(|&i| x < edges[i + 1]).unwrap_or(k - 1) as u16
}

/// What one replica contributes to its grid point (folded in plan order, so that the result
/// does not depend on how the replicas are laid out in files).
#[derive(Default)]
struct Contribution {
    samples: Vec<Sample>,
    curves: Vec<(u64, CurveSample)>,
    areas: Vec<(u64, f64)>,
    bulk: Option<f64>,
    /// Its bulk modulus flag is `ok`.
    bulk_trusted: bool,
    shear: Option<f64>,
    /// Its shear modulus flag is `ok`.
    shear_trusted: bool,
    /// P*l0 (bits) of each inflation record that ran out of `relax.max_steps`.
    unconverged_at: Vec<u64>,
    residuals: Vec<RecordResidual>,
    /// (fraction, onset) of the replica.
    onsets: Vec<(f64, Option<crate::observables::Onset>)>,
    contacts: u64,
    zero_contacts: u64,
}

/// The agg tables of one grid point (or of none: the empty tables).
struct PointTables {
    curves: arrow_array::RecordBatch,
    hist: arrow_array::RecordBatch,
    fits: arrow_array::RecordBatch,
    area_dist: arrow_array::RecordBatch,
    area_hist: arrow_array::RecordBatch,
    bulk: arrow_array::RecordBatch,
    onset: arrow_array::RecordBatch,
}

/// Folds the contributions of one grid point's replicas (in plan order) and computes its rows.
fn point_tables(
    pt: usize,
    contributions: BTreeMap<usize, Contribution>,
    jobs: &BTreeMap<usize, &ReplicaJob>,
    opts: &AggregateOptions,
    spec: &ValidFitSpec,
    master_seed: u64,
    meter: &Meter,
) -> PointTables {
    let mut acc = PointAcc::default();
    let weight = PROGRESS_PER_REPLICA * contributions.len() as u64;
    for (_, c) in contributions {
        acc.samples.extend(c.samples);
        for (p, v) in c.curves {
            acc.curves.entry(p).or_default().push(v);
        }
        for (p, a) in c.areas {
            acc.areas.entry(p).or_default().push(a);
        }
        acc.residuals.extend(c.residuals);
        for p in c.unconverged_at {
            *acc.unconverged.entry(p).or_default() += 1;
        }
        for (f, o) in c.onsets {
            acc.onsets.entry(f.to_bits()).or_default().push(o);
        }
        if let Some(k) = c.bulk {
            if !c.bulk_trusted {
                acc.bulk_flagged += 1;
            }
            if c.bulk_trusted || opts.include_flagged_k {
                acc.bulk.push(k);
            }
        }
        if let Some(g) = c.shear {
            if !c.shear_trusted {
                acc.shear_flagged += 1;
            }
            if c.shear_trusted || opts.include_flagged_k {
                acc.shear.push(g);
            }
        }
        // G/K per replica, where the replica's K and G are both used
        if let (Some(k), Some(g)) = (c.bulk, c.shear)
            && (c.bulk_trusted || opts.include_flagged_k)
            && (c.shear_trusted || opts.include_flagged_k)
            && k != 0.0
        {
            acc.g_over_k.push(g / k);
        }
    }
    let one = if jobs.contains_key(&pt) {
        BTreeMap::from([(pt, acc)])
    } else {
        BTreeMap::new()
    };
    let (hist, fits) = force_tables(master_seed, &one, jobs, opts, spec, meter, weight);
    let (area_dist, area_hist) = area_tables(&one, jobs);
    PointTables {
        curves: curves_table(&one, jobs),
        hist,
        fits,
        area_dist,
        area_hist,
        bulk: bulk_table(&one, jobs),
        onset: onset_table(&one, jobs),
    }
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
    let writers = crate::io::store::live_writers(dir);
    if !writers.is_empty() && !opts.allow_partial {
        return Err(IoError::Format {
            path: dir.to_path_buf(),
            message: format!(
                "a writer is running ({}): wait for it, or pass --allow-partial to aggregate the replicas committed so far",
                writers
                    .iter()
                    .map(|w| format!("{} pid {} on {}", w.writer, w.pid, w.host))
                    .collect::<Vec<_>>()
                    .join(", ")
            ),
        });
    }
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
    let mut report = AggregateReport::default();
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
    let finished: usize = expect.values().sum();
    let n_damaged = plan
        .replicas
        .iter()
        .filter(|j| matches!(ds.state(j), ReplicaState::Damaged { .. }))
        .count();
    // (damaged replicas are named by the reading below)
    if finished == 0 && n_damaged == 0 {
        let mut by: BTreeMap<String, usize> = BTreeMap::new();
        for job in &plan.replicas {
            *by.entry(ds.state(job).status().unwrap_or("pending").to_string())
                .or_default() += 1;
        }
        let counts: Vec<String> = by.iter().map(|(k, n)| format!("{n} {k}")).collect();
        return Err(IoError::Format {
            path: dir.to_path_buf(),
            message: format!(
                "no replica of sweep '{}' has data here ({} planned: {}); `softgrain run` writes them, `softgrain status` shows what is there",
                plan.name,
                plan.replicas.len(),
                counts.join(", ")
            ),
        });
    }
    let meter = Meter::new(
        "aggregate",
        PROGRESS_PER_REPLICA * finished as u64,
        opts.progress,
        opts.log_interval,
    );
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
    report.damaged = ds.for_each(&tables, opts.skip_damaged, |job, batches| {
        if ds.state(job).status() != Some("done") {
            return Ok(());
        }
        let c = contribution(dir, job, batches, opts, onset)?;
        used.insert(job.index);
        totals.0 += c.unconverged_at.len() as u64;
        totals.1 += c.contacts;
        totals.2 += c.zero_contacts;
        let mine = pending.entry(job.point).or_default();
        mine.insert(job.index, c);
        if mine.len() == expect[&job.point] {
            let cs = pending.remove(&job.point).expect("just inserted");
            let t = point_tables(
                job.point,
                cs,
                &job_of_point,
                opts,
                &spec,
                plan.master_seed,
                &meter,
            );
            done.insert(job.point, t);
        }
        Ok(())
    })?;
    // points with replicas left out (damaged and skipped) complete here
    for (pt, cs) in std::mem::take(&mut pending) {
        let t = point_tables(pt, cs, &job_of_point, opts, &spec, plan.master_seed, &meter);
        done.insert(pt, t);
    }
    meter.finish();
    report.replicas = used.len();
    report.skipped = plan.replicas.len() - used.len();
    (
        report.unconverged_records,
        report.contacts,
        report.zero_contacts,
    ) = totals;
    if report.replicas == 0 {
        return Err(IoError::Format {
            path: dir.to_path_buf(),
            message: format!(
                "no replica of sweep '{}' could be read ({} damaged and skipped); `softgrain status` names them",
                plan.name, report.damaged
            ),
        });
    }
    let empty = || {
        point_tables(
            usize::MAX,
            BTreeMap::new(),
            &job_of_point,
            opts,
            &spec,
            plan.master_seed,
            &meter,
        )
    };
    let prov = crate::io::provenance(serde_json::json!({
        "aggregate_of": plan.name,
        "plan_hash": plan.hash,
        "fit": opts.fit.provenance(),
        "p_bins": opts.p_bins, "z_bin_width": opts.z_bin_width,
        "include_unconverged": opts.include_unconverged, "onset": onset, "unconverged_records": report.unconverged_records,
        "replicas_used": report.replicas, "contacts": report.contacts, "zero_contacts_dropped": report.zero_contacts,
    }))
    .to_string();
    let agg = opts.out.clone().unwrap_or_else(|| dir.join("agg"));
    let staged = StagedDir::new(&agg)?;
    let concat = |f: fn(&PointTables) -> &arrow_array::RecordBatch| {
        let e = empty();
        let parts: Vec<&arrow_array::RecordBatch> = done.values().map(f).collect();
        arrow_select::concat::concat_batches(&f(&e).schema(), parts)
            .expect("every grid point's table has the same schema")
    };
    let mut sums = crate::io::dataset::AggSums {
        files: BTreeMap::new(),
    };
    let mut write = |t: AggTable, b: arrow_array::RecordBatch| -> Result<(), IoError> {
        let p = agg.join(t.path(dir).file_name().expect("a file name"));
        let name = p.file_name().expect("a file name");
        let tmp = staged.path().join(name);
        let bytes = encode(&b, &prov, &p)?;
        write_atomic(&tmp, &bytes)?;
        sums.files.insert(
            name.to_string_lossy().to_string(),
            (bytes.len() as u64, crate::io::store::hash::sha256(&bytes)),
        );
        report.files.push(p);
        Ok(())
    };
    write(AggTable::Curves, concat(|t| &t.curves))?;
    write(AggTable::ForceHist, concat(|t| &t.hist))?;
    write(AggTable::TailFits, concat(|t| &t.fits))?;
    write(AggTable::AreaDist, concat(|t| &t.area_dist))?;
    write(AggTable::AreaHist, concat(|t| &t.area_hist))?;
    write(AggTable::BulkModulus, concat(|t| &t.bulk))?;
    write(AggTable::Onset, concat(|t| &t.onset))?;
    write_atomic(
        &staged.path().join(crate::io::dataset::AGG_CHECKSUMS),
        &crate::io::store::seal::seal_json(&sums),
    )?;
    staged.commit()?;
    if opts.out.is_none() {
        crate::io::dataset::refresh_agg_schema(dir)?;
    }
    Ok(report)
}

/// A record that enters the statistics.
#[derive(Clone, Copy)]
struct Usable {
    p_l0: f64,
    z: f64,
    residual: f64,
    /// Its sample in the contribution's curves.
    curve: usize,
}

fn table<T: Table>(
    dir: &Path,
    batches: &BTreeMap<DataTable, arrow_array::RecordBatch>,
    t: DataTable,
) -> Result<Option<T>, IoError> {
    batches
        .get(&t)
        .map(|b| T::from_batch(b, &dir.join("data").join(t.name())))
        .transpose()
}

fn contribution(
    dir: &Path,
    job: &ReplicaJob,
    batches: &BTreeMap<DataTable, arrow_array::RecordBatch>,
    opts: &AggregateOptions,
    onset: &[f64],
) -> Result<Contribution, IoError> {
    let mut out = Contribution::default();
    let missing = |t: DataTable| IoError::Format {
        path: dir.join("data").join(t.name()),
        message: format!("replica {} has no {t} rows", job.id),
    };
    let st: Steps =
        table(dir, batches, DataTable::Steps)?.ok_or_else(|| missing(DataTable::Steps))?;
    // usable records: inflation, data of their protocol (relaxed, ramped or finite), and with
    // `include_unconverged` those that ran out of relax.max_steps
    let mut usable: BTreeMap<i32, Usable> = BTreeMap::new();
    for i in 0..st.len() {
        if st.stage[i] != Stage::Inflate {
            continue;
        }
        let stop = st.stop[i].as_str();
        if stop == crate::relax::StopReason::MaxSteps.name() {
            out.unconverged_at.push(st.p_l0[i].to_bits());
            if !opts.include_unconverged {
                continue;
            }
        } else if !crate::relax::StopReason::DATA_NAMES.contains(&stop) {
            continue;
        }
        let p_l0 = st.p_l0[i];
        usable.insert(
            st.step[i],
            Usable {
                p_l0,
                z: st.z[i],
                residual: st.residual[i],
                curve: out.curves.len(),
            },
        );
        out.curves.push((
            p_l0.to_bits(),
            CurveSample {
                f_wall: st.f_wall[i],
                porosity: st.porosity[i],
                z: st.z[i],
                f_contact_mean: st.f_contact_mean[i],
                area_mean: st.area_mean[i],
                p_wall: st.p_wall[i],
                residual: st.residual[i],
                weak: None,
                pore: st.pore_open_fraction[i].map(|open| {
                    let spans = |c: &Option<crate::io::schema::Cat>| {
                        c.as_ref().is_some_and(|s| s.0.as_str() != "none")
                    };
                    PoreSample {
                        open,
                        spans: spans(&st.pore_spans[i]),
                        joint_spans: spans(&st.joint_spans[i]),
                        open_contacts: st.open_contact_fraction[i],
                    }
                }),
            },
        ));
    }
    let reps: Replicas =
        table(dir, batches, DataTable::Replicas)?.ok_or_else(|| missing(DataTable::Replicas))?;
    out.bulk = reps
        .bulk_modulus
        .first()
        .copied()
        .flatten()
        .filter(|k| k.is_finite());
    out.bulk_trusted = reps
        .bulk_flag
        .first()
        .cloned()
        .flatten()
        .is_some_and(|f| f == crate::protocol::BulkFlag::Ok);
    out.shear = reps
        .shear_modulus
        .first()
        .copied()
        .flatten()
        .filter(|g| g.is_finite());
    out.shear_trusted = reps
        .shear_flag
        .first()
        .cloned()
        .flatten()
        .is_some_and(|f| f == crate::protocol::BulkFlag::Ok);
    // the onsets, from every inflation record as the runner computes them for the replicas
    // table (so that other fractions need no rerun, and older datasets have them too)
    let curve: Vec<(f64, f64, f64)> = (0..st.len())
        .filter(|&i| st.stage[i] == Stage::Inflate)
        .map(|i| (st.p_l0[i], st.f_wall[i], st.z[i]))
        .collect();
    out.onsets = crate::observables::wall_force_onsets(&curve, onset);
    // F_a per (step, membrane), areas per pressure
    let mut fa: BTreeMap<(i32, i32), f64> = BTreeMap::new();
    if let Some(m) = table::<Membranes>(dir, batches, DataTable::Membranes)? {
        for i in 0..m.len() {
            if let Some(u) = usable.get(&m.step[i]) {
                fa.insert((m.step[i], m.membrane[i]), m.f_a[i].unwrap_or(f64::NAN));
                out.areas.push((u.p_l0.to_bits(), m.reduced_area[i]));
            }
        }
    }
    let Some(c) = table::<Contacts>(dir, batches, DataTable::Contacts)? else {
        return Ok(out);
    };
    let edges = p_bin_edges(job, opts.p_bins);
    // contacts of one record are contiguous: normalise by that packing's mean force
    let mut i0 = 0;
    while i0 < c.len() {
        let s = c.step[i0];
        let i1 = (i0..c.len()).find(|&k| c.step[k] != s).unwrap_or(c.len());
        if let Some(u) = usable.get(&s) {
            let zero = job.relax.tol * u.p_l0.max(1e-3 * job.scene.eps_l0);
            let live: Vec<usize> = (i0..i1).filter(|&k| c.f[k] > zero).collect();
            out.contacts += (i1 - i0) as u64;
            out.zero_contacts += ((i1 - i0) - live.len()) as u64;
            if !live.is_empty() {
                let mean = live.iter().map(|&k| c.f[k]).sum::<f64>() / live.len() as f64;
                let weak = live.iter().filter(|&&k| c.f[k] < mean).count();
                out.curves[u.curve].1.weak = Some(weak as f64 / live.len() as f64);
                let p_bin = bin_of(&edges, u.p_l0);
                let z_bin = (u.z / opts.z_bin_width).floor().max(0.0) as u16;
                out.residuals.push(RecordResidual {
                    p_bin,
                    z_bin,
                    residual: u.residual,
                    relative: u.residual / u.p_l0.max(1e-3 * job.scene.eps_l0),
                });
                for &k in &live {
                    let fai = fa.get(&(s, c.i[k])).copied().unwrap_or(f64::NAN);
                    let faj = fa.get(&(s, c.j[k])).copied().unwrap_or(f64::NAN);
                    out.samples.push(Sample {
                        by_mean: c.f[k] / mean,
                        by_fa: c.f[k] / (0.5 * (fai + faj)),
                        p_bin,
                        z_bin,
                        replica: job.index as u32,
                    });
                }
            }
        }
        i0 = i1;
    }
    Ok(out)
}

/// Mean and standard error (`None` below two values).
fn mean_se(v: &[f64]) -> (f64, Option<f64>) {
    let n = v.len() as f64;
    let m = v.iter().sum::<f64>() / n;
    if v.len() < 2 {
        return (m, None);
    }
    let var = v.iter().map(|x| (x - m).powi(2)).sum::<f64>() / (n - 1.0);
    (m, Some((var / n).sqrt()))
}

fn curves_table(
    points: &BTreeMap<usize, PointAcc>,
    jobs: &BTreeMap<usize, &ReplicaJob>,
) -> arrow_array::RecordBatch {
    let mut t = Curves::default();
    let mut js = Vec::new();
    for (pt, acc) in points {
        let j = jobs[pt];
        let s = &j.scene;
        for (p, v) in &acc.curves {
            let p = f64::from_bits(*p);
            let ms = |f: fn(&CurveSample) -> f64| mean_se(&v.iter().map(f).collect::<Vec<_>>());
            let (f_wall, porosity, z) = (ms(|c| c.f_wall), ms(|c| c.porosity), ms(|c| c.z));
            let (f_contact, area, p_wall) = (
                ms(|c| c.f_contact_mean),
                ms(|c| c.area_mean),
                ms(|c| c.p_wall),
            );
            let (tau_e, tau_p) = (
                theory::tau_dilute_exact(s, p),
                theory::tau_dilute_paper(s, p),
            );
            let pores: Vec<PoreSample> = v.iter().filter_map(|c| c.pore).collect();
            let pore_open = (!pores.is_empty())
                .then(|| mean_se(&pores.iter().map(|x| x.open).collect::<Vec<_>>()));
            let share = |f: fn(&PoreSample) -> bool| {
                (!pores.is_empty())
                    .then(|| pores.iter().filter(|x| f(x)).count() as f64 / pores.len() as f64)
            };
            let oc: Vec<f64> = pores.iter().filter_map(|x| x.open_contacts).collect();
            let open_contacts = (!oc.is_empty()).then(|| mean_se(&oc));
            let residual_max = v.iter().map(|c| c.residual).fold(0.0, f64::max);
            let weak: Vec<f64> = v.iter().filter_map(|c| c.weak).collect();
            let weak = (!weak.is_empty()).then(|| mean_se(&weak));
            t.push(CurvesRow {
                weak_fraction_mean: weak.map(|m| m.0),
                weak_fraction_se: weak.and_then(|m| m.1),
                n_unconverged: acc.unconverged.get(&p.to_bits()).copied().unwrap_or(0) as i32,
                residual_mean: ms(|c| c.residual).0,
                residual_max,
                pore_n_replicas: pores.len() as i32,
                pore_open_mean: pore_open.map(|m| m.0),
                pore_open_se: pore_open.and_then(|m| m.1),
                pore_spanning_replicas: share(|x| x.spans),
                joint_spanning_replicas: share(|x| x.joint_spans),
                open_contact_mean: open_contacts.map(|m| m.0),
                open_contact_se: open_contacts.and_then(|m| m.1),
                p_l0: p,
                n_replicas: v.len() as i32,
                f_wall_mean: f_wall.0,
                f_wall_se: f_wall.1,
                porosity_mean: porosity.0,
                porosity_se: porosity.1,
                z_mean: z.0,
                z_se: z.1,
                f_contact_mean_mean: f_contact.0,
                f_contact_mean_se: f_contact.1,
                area_mean_mean: area.0,
                area_mean_se: area.1,
                p_wall_mean: p_wall.0,
                p_wall_se: p_wall.1,
                // theory beside the measurements (MODEL.md section 7)
                tau_d_exact: tau_e,
                tau_d_paper: tau_p,
                porosity_d_exact: tau_e.map(|t| 1.0 - t),
                porosity_d_paper: tau_p.map(|t| 1.0 - t),
                r_e_exact: theory::equilibrium_radius(s, p),
                r_e_paper: theory::equilibrium_radius_paper(s, p),
                p_tau_exact: theory::p_tau_exact(s),
                p_tau_paper: theory::p_tau_paper(s),
                p_q_exact: theory::p_q_exact(s),
                f_sq_paper: theory::wall_force_square(s, p, theory::p_q_exact(s)),
                f_a_paper: theory::mean_contact_force(
                    s,
                    p,
                    (area.0 / std::f64::consts::PI).sqrt(),
                    z.0,
                ),
            });
            js.push(j);
        }
    }
    point_batch(&js, &[part(&t)])
}

/// One histogram of a sample (all finite, > 0).
struct Hist {
    scale: HistScale,
    lo: Vec<f64>,
    hi: Vec<f64>,
    count: Vec<u64>,
    density: Vec<f64>,
    ccdf: Vec<f64>,
}

/// Linear and logarithmic histograms of `xs` (all finite, > 0): count, density (integrates to 1
/// over the bins) and CCDF at each bin's lower edge.
fn histograms(xs: &[f64], width: f64, per_decade: usize) -> [Hist; 2] {
    let mut s = xs.to_vec();
    s.sort_by(f64::total_cmp);
    let n = s.len() as f64;
    let max = *s.last().unwrap_or(&1.0);
    let min = *s.first().unwrap_or(&1.0);
    let lin_edges: Vec<f64> = (0..=((max / width).floor() as usize + 1))
        .map(|i| i as f64 * width)
        .collect();
    let d0 = min.max(1e-300).log10().floor();
    let d1 = max.max(1e-300).log10().ceil().max(d0 + 1.0);
    let nb = ((d1 - d0) as usize) * per_decade;
    let log_edges: Vec<f64> = (0..=nb)
        .map(|i| 10f64.powf(d0 + i as f64 / per_decade as f64))
        .collect();
    let mk = |scale: HistScale, e: &[f64]| {
        let mut h = Hist {
            scale,
            lo: Vec::new(),
            hi: Vec::new(),
            count: Vec::new(),
            density: Vec::new(),
            ccdf: Vec::new(),
        };
        let mut k = 0usize;
        for w in e.windows(2) {
            let start = k;
            while k < s.len() && s[k] < w[1] {
                k += 1;
            }
            let c = (k - start) as u64;
            h.lo.push(w[0]);
            h.hi.push(w[1]);
            h.count.push(c);
            h.density.push(c as f64 / (n * (w[1] - w[0])));
            h.ccdf.push((s.len() - start) as f64 / n);
        }
        h
    };
    [
        mk(HistScale::Lin, &lin_edges),
        mk(HistScale::Log, &log_edges),
    ]
}

/// The force groups of every grid point: point x {P*l0 bin, Z bin} x {mean, fa}, in sorted order.
fn groups(
    points: &BTreeMap<usize, PointAcc>,
    jobs: &BTreeMap<usize, &ReplicaJob>,
    opts: &AggregateOptions,
) -> Vec<Group> {
    let mut out = Vec::new();
    for (pt, acc) in points {
        let edges = p_bin_edges(jobs[pt], opts.p_bins);
        let mut by: BTreeMap<(BinKind, u16), Vec<&Sample>> = BTreeMap::new();
        for s in &acc.samples {
            by.entry((BinKind::Pressure, s.p_bin)).or_default().push(s);
            by.entry((BinKind::Z, s.z_bin)).or_default().push(s);
        }
        for ((kind, bin), ss) in by {
            let (lo, hi) = match kind {
                BinKind::Pressure => (edges[bin as usize], edges[bin as usize + 1]),
                BinKind::Z => (
                    f64::from(bin) * opts.z_bin_width,
                    (f64::from(bin) + 1.0) * opts.z_bin_width,
                ),
            };
            let residual = ResidualStats::of(acc.residuals.iter().filter(|r| match kind {
                BinKind::Pressure => r.p_bin == bin,
                BinKind::Z => r.z_bin == bin,
            }));
            for &norm in Norm::ALL {
                let (xs, clusters): (Vec<f64>, Vec<u32>) = ss
                    .iter()
                    .map(|s| (norm.of(s), s.replica))
                    .filter(|(x, _)| x.is_finite() && *x > 0.0)
                    .unzip();
                if !xs.is_empty() {
                    out.push(Group {
                        point: *pt,
                        kind,
                        bin,
                        norm,
                        lo,
                        hi,
                        xs,
                        clusters,
                        residual,
                    });
                }
            }
        }
    }
    out
}

fn force_tables(
    master_seed: u64,
    points: &BTreeMap<usize, PointAcc>,
    jobs: &BTreeMap<usize, &ReplicaJob>,
    opts: &AggregateOptions,
    spec: &ValidFitSpec,
    meter: &Meter,
    weight: u64,
) -> (arrow_array::RecordBatch, arrow_array::RecordBatch) {
    let groups = groups(points, jobs, opts);
    // progress: the points' share split over their groups by sample count
    let n_all: usize = groups.iter().map(|g| g.xs.len()).sum();
    let results: Vec<([Hist; 2], Vec<TailFitsRow>)> = groups
        .par_iter()
        .map(|g| {
            let r = (
                histograms(&g.xs, opts.hist_width, opts.hist_per_decade),
                spec.fit(&g.xs, &g.clusters, g.seed(master_seed)),
            );
            meter.inc(weight * g.xs.len() as u64 / n_all.max(1) as u64);
            r
        })
        .collect();
    let (mut hist, mut hist_groups, mut hist_jobs) =
        (ForceHist::default(), FitGroups::default(), Vec::new());
    let (mut fits, mut fit_groups, mut fit_jobs) =
        (TailFits::default(), FitGroups::default(), Vec::new());
    for (g, (h, f)) in groups.iter().zip(&results) {
        for hh in h {
            for b in 0..hh.lo.len() {
                hist.push(ForceHistRow {
                    scale: hh.scale,
                    bin: b as i32,
                    x_lo: hh.lo[b],
                    x_hi: hh.hi[b],
                    count: hh.count[b] as i64,
                    density: hh.density[b],
                    ccdf: hh.ccdf[b],
                });
                hist_groups.push(g.row());
                hist_jobs.push(jobs[&g.point]);
            }
        }
        for r in f {
            fits.push(r.clone());
            fit_groups.push(g.row());
            fit_jobs.push(jobs[&g.point]);
        }
    }
    (
        point_batch(&hist_jobs, &[part(&hist_groups), part(&hist)]),
        point_batch(&fit_jobs, &[part(&fit_groups), part(&fits)]),
    )
}

fn area_tables(
    points: &BTreeMap<usize, PointAcc>,
    jobs: &BTreeMap<usize, &ReplicaJob>,
) -> (arrow_array::RecordBatch, arrow_array::RecordBatch) {
    let (mut dist, mut dist_jobs) = (AreaDist::default(), Vec::new());
    let (mut hist, mut hist_jobs) = (AreaHist::default(), Vec::new());
    for (pt, acc) in points {
        for (p, v) in &acc.areas {
            let p = f64::from_bits(*p);
            let (mu, sigma, ks_d) = gaussian_fit(v);
            dist.push(AreaDistRow {
                p_l0: p,
                n: v.len() as i64,
                reduced_area_mean: mu,
                reduced_area_sd: sigma,
                gauss_mu: mu,
                gauss_sigma: sigma,
                ks_d,
            });
            dist_jobs.push(jobs[pt]);
            let h = &histograms(v, (sigma / 4.0).max(1e-6), 10)[0];
            for b in 0..h.lo.len() {
                if h.count[b] > 0 || (h.lo[b] >= mu - 5.0 * sigma && h.hi[b] <= mu + 5.0 * sigma) {
                    hist.push(AreaHistRow {
                        p_l0: p,
                        x_lo: h.lo[b],
                        x_hi: h.hi[b],
                        count: h.count[b] as i64,
                        density: h.density[b],
                    });
                    hist_jobs.push(jobs[pt]);
                }
            }
        }
    }
    (
        point_batch(&dist_jobs, &[part(&dist)]),
        point_batch(&hist_jobs, &[part(&hist)]),
    )
}

fn bulk_table(
    points: &BTreeMap<usize, PointAcc>,
    jobs: &BTreeMap<usize, &ReplicaJob>,
) -> arrow_array::RecordBatch {
    let (mut t, mut js) = (BulkModulus::default(), Vec::new());
    for (pt, acc) in points.iter().filter(|(_, a)| {
        !a.bulk.is_empty() || a.bulk_flagged > 0 || !a.shear.is_empty() || a.shear_flagged > 0
    }) {
        let j = jobs[pt];
        let e = j.scene.eps_l0;
        let (k, se) = mean_se(&acc.bulk);
        let (g, g_se) = mean_se(&acc.shear);
        t.push(BulkModulusRow {
            n_replicas: acc.bulk.len() as i32,
            n_flagged: acc.bulk_flagged as i32,
            p_l0: j.protocol.schedule.last().copied(),
            k_mean: k,
            k_se: se,
            k_over_e: k / e,
            k_over_e_se: se.map(|s| s / e),
            k_theory: theory::bulk_modulus(&j.scene),
            g_n_replicas: acc.shear.len() as i32,
            g_n_flagged: acc.shear_flagged as i32,
            g_mean: g,
            g_se,
            g_over_k: (!acc.g_over_k.is_empty()).then(|| mean_se(&acc.g_over_k).0),
            g_over_k_se: mean_se(&acc.g_over_k).1,
            g_over_k_n: acc.g_over_k.len() as i32,
            g_theory: theory::shear_modulus(&j.scene),
        });
        js.push(j);
    }
    point_batch(&js, &[part(&t)])
}

fn onset_table(
    points: &BTreeMap<usize, PointAcc>,
    jobs: &BTreeMap<usize, &ReplicaJob>,
) -> arrow_array::RecordBatch {
    let (mut t, mut js) = (Onset::default(), Vec::new());
    for (pt, acc) in points {
        for (f, v) in &acc.onsets {
            let found: Vec<crate::observables::Onset> = v.iter().flatten().copied().collect();
            let p: Vec<f64> = found.iter().map(|x| x.p_l0).collect();
            let z: Vec<f64> = found.iter().map(|x| x.z).collect();
            let (pm, pse) = mean_se(&p);
            let (zm, zse) = mean_se(&z);
            let sd = |se: Option<f64>| se.map(|s| s * (found.len() as f64).sqrt());
            t.push(OnsetRow {
                fraction: f64::from_bits(*f),
                n_replicas: found.len() as i32,
                n_none: (v.len() - found.len()) as i32,
                p_l0_mean: (!found.is_empty()).then_some(pm),
                p_l0_se: pse,
                p_l0_sd: sd(pse),
                z_mean: (!found.is_empty()).then_some(zm),
                z_se: zse,
                z_sd: sd(zse),
            });
            js.push(jobs[pt]);
        }
    }
    point_batch(&js, &[part(&t)])
}
