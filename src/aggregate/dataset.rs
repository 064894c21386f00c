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

use super::columns::{f64s, strings};
use super::fit::{FitRow, FitSpec, ValidFitSpec, gaussian_fit};
use crate::io::tables::{Cols, encode};
use crate::io::{IoError, part_path, read, write_atomic};
use crate::runner::{load_plan, replica_statuses};
use crate::sweep::seed::sha256_hex;
use crate::sweep::{Plan, ReplicaJob};
use crate::theory;
use rand::SeedableRng;
use rand_pcg::Pcg64Mcg;
use rayon::prelude::*;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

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
}

impl Default for AggregateOptions {
    fn default() -> Self {
        AggregateOptions {
            fit: FitSpec::default(),
            p_bins: 4,
            z_bin_width: 0.5,
            hist_width: 0.1,
            hist_per_decade: 10,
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
    /// Records left out because their relaxation did not converge.
    pub unconverged_records: u64,
    /// Files written.
    pub files: Vec<PathBuf>,
}

/// One contact reduced to what the statistics need.
#[derive(Clone, Copy, Debug)]
struct Sample {
    by_mean: f64,
    by_fa: f64,
    p_bin: u16,
    z_bin: u16,
    replica: u32,
}

#[derive(Default)]
struct PointAcc {
    samples: Vec<Sample>,
    /// per P*l0 (bits) -> per replica values of the curve observables
    curves: BTreeMap<u64, Vec<[f64; 6]>>,
    /// per P*l0 (bits) -> reduced areas
    areas: BTreeMap<u64, Vec<f64>>,
    bulk: Vec<f64>,
    replicas: Vec<u32>,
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
    for i in 0..k {
        if x < edges[i + 1] {
            return i as u16;
        }
    }
    (k - 1) as u16
}

/// Aggregates the dataset in `dir`.
pub fn aggregate(dir: &Path, opts: &AggregateOptions) -> Result<AggregateReport, IoError> {
    let plan = load_plan(dir)?;
    let spec: ValidFitSpec = opts.fit.clone().check().map_err(|e| IoError::Format {
        path: dir.to_path_buf(),
        message: e.to_string(),
    })?;
    let statuses = replica_statuses(dir, &plan)?;
    let mut report = AggregateReport::default();
    let mut points: BTreeMap<usize, PointAcc> = BTreeMap::new();
    let mut rep_of_point: BTreeMap<usize, &ReplicaJob> = BTreeMap::new();
    for job in &plan.replicas {
        rep_of_point.entry(job.point).or_insert(job);
        let ok = statuses.get(&job.id).is_some_and(|(s, _)| s == "done");
        if !ok {
            report.skipped += 1;
            continue;
        }
        report.replicas += 1;
        let acc = points.entry(job.point).or_default();
        read_replica(dir, job, opts, acc, &mut report)?;
    }
    let agg = dir.join("agg");
    std::fs::create_dir_all(&agg).map_err(|source| IoError::Write {
        path: agg.clone(),
        source,
    })?;
    let prov = serde_json::json!({
        "engine": "softgrain",
        "engine_version": env!("CARGO_PKG_VERSION"),
        "aggregate_of": plan.name,
        "plan_hash": plan.hash,
        "fit": { "cuts": opts.fit.cuts, "ks_min_cut": opts.fit.ks_min_cut, "min_tail": opts.fit.min_tail, "n_boot": opts.fit.n_boot, "n_cluster_boot": opts.fit.n_cluster_boot },
        "p_bins": opts.p_bins, "z_bin_width": opts.z_bin_width,
        "replicas_used": report.replicas, "contacts": report.contacts, "zero_contacts_dropped": report.zero_contacts,
    })
    .to_string();
    let mut write = |name: &str, b: arrow_array::RecordBatch| -> Result<(), IoError> {
        let p = agg.join(format!("{name}.parquet"));
        write_atomic(&p, &encode(&b, &prov, &p)?)?;
        report.files.push(p);
        Ok(())
    };
    write("curves", curves_table(&points, &rep_of_point))?;
    let (hist, fits) = force_tables(&plan, &points, &rep_of_point, opts, &spec);
    write("force_hist", hist)?;
    write("tail_fits", fits)?;
    let (ad, ah) = area_tables(&points, &rep_of_point);
    write("area_dist", ad)?;
    write("area_hist", ah)?;
    write("bulk_modulus", bulk_table(&points, &rep_of_point))?;
    Ok(report)
}

fn read_replica(
    dir: &Path,
    job: &ReplicaJob,
    opts: &AggregateOptions,
    acc: &mut PointAcc,
    report: &mut AggregateReport,
) -> Result<(), IoError> {
    let sp = part_path(dir, "steps", &job.id);
    let st = read::read_table(&sp)?;
    let step = f64s(&st, "step", &sp)?;
    let stage = strings(&st, "stage", &sp)?;
    let stop = strings(&st, "stop", &sp)?;
    let p_l0 = f64s(&st, "p_l0", &sp)?;
    let z = f64s(&st, "z", &sp)?;
    let cols = [
        "f_wall",
        "porosity",
        "z",
        "f_contact_mean",
        "area_mean",
        "p_wall",
    ]
    .map(|c| f64s(&st, c, &sp));
    let cols: Vec<Vec<f64>> = cols.into_iter().collect::<Result<_, _>>()?;
    // usable records: inflation, relaxed (or ramp records)
    let mut usable: BTreeMap<u32, (f64, f64)> = BTreeMap::new();
    for i in 0..step.len() {
        if stage[i] != "inflate" {
            continue;
        }
        if stop[i] != "converged" && stop[i] != "ramped" {
            report.unconverged_records += 1;
            continue;
        }
        usable.insert(step[i] as u32, (p_l0[i], z[i]));
        acc.curves.entry(p_l0[i].to_bits()).or_default().push([
            cols[0][i], cols[1][i], cols[2][i], cols[3][i], cols[4][i], cols[5][i],
        ]);
    }
    let rp = part_path(dir, "replicas", &job.id);
    let rb = read::read_table(&rp)?;
    let k = f64s(&rb, "bulk_modulus", &rp)?;
    if let Some(k) = k.first().filter(|k| k.is_finite()) {
        acc.bulk.push(*k);
    }
    acc.replicas.push(job.index as u32);
    let mp = part_path(dir, "membranes", &job.id);
    // F_a per (step, membrane), areas per pressure
    let mut fa: BTreeMap<(u32, u32), f64> = BTreeMap::new();
    if mp.exists() {
        let mb = read::read_table(&mp)?;
        let ms = f64s(&mb, "step", &mp)?;
        let mm = f64s(&mb, "membrane", &mp)?;
        let mf = f64s(&mb, "f_a", &mp)?;
        let ra = f64s(&mb, "reduced_area", &mp)?;
        for i in 0..ms.len() {
            let s = ms[i] as u32;
            if let Some((p, _)) = usable.get(&s) {
                fa.insert((s, mm[i] as u32), mf[i]);
                acc.areas.entry(p.to_bits()).or_default().push(ra[i]);
            }
        }
    }
    let cp = part_path(dir, "contacts", &job.id);
    if !cp.exists() {
        return Ok(());
    }
    let cb = read::read_table(&cp)?;
    let cs = f64s(&cb, "step", &cp)?;
    let ci = f64s(&cb, "i", &cp)?;
    let cj = f64s(&cb, "j", &cp)?;
    let cf = f64s(&cb, "f", &cp)?;
    let edges = p_bin_edges(job, opts.p_bins);
    // contacts of one record are contiguous: normalise by that packing's mean force
    let mut i0 = 0;
    while i0 < cs.len() {
        let s = cs[i0] as u32;
        let mut i1 = i0;
        while i1 < cs.len() && cs[i1] as u32 == s {
            i1 += 1;
        }
        if let Some(&(p, zz)) = usable.get(&s) {
            let zero = job.relax.tol * p.max(1e-3 * job.scene.eps_l0);
            let live: Vec<usize> = (i0..i1).filter(|&k| cf[k] > zero).collect();
            report.contacts += (i1 - i0) as u64;
            report.zero_contacts += ((i1 - i0) - live.len()) as u64;
            if !live.is_empty() {
                let mean = live.iter().map(|&k| cf[k]).sum::<f64>() / live.len() as f64;
                let pb = bin_of(&edges, p);
                let zb = (zz / opts.z_bin_width).floor().max(0.0) as u16;
                for &k in &live {
                    let fai = fa.get(&(s, ci[k] as u32)).copied().unwrap_or(f64::NAN);
                    let faj = fa.get(&(s, cj[k] as u32)).copied().unwrap_or(f64::NAN);
                    let fstar = 0.5 * (fai + faj);
                    acc.samples.push(Sample {
                        by_mean: cf[k] / mean,
                        by_fa: cf[k] / fstar,
                        p_bin: pb,
                        z_bin: zb,
                        replica: job.index as u32,
                    });
                }
            }
        }
        i0 = i1;
    }
    Ok(())
}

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
    let mut rows: Vec<(&ReplicaJob, f64, &Vec<[f64; 6]>)> = Vec::new();
    for (pt, acc) in points {
        for (p, v) in &acc.curves {
            rows.push((jobs[pt], f64::from_bits(*p), v));
        }
    }
    let mut c = Cols::new();
    let js: Vec<&ReplicaJob> = rows.iter().map(|r| r.0).collect();
    point_cols_vec(&mut c, &js);
    let get =
        |f: &dyn Fn(&ReplicaJob) -> f64| rows.iter().map(|(j, _, _)| f(j)).collect::<Vec<f64>>();
    c.f64("p_l0", "F", rows.iter().map(|r| r.1).collect());
    c.u32(
        "n_replicas",
        "count",
        rows.iter().map(|r| r.2.len() as u32).collect(),
    );
    for (k, (name, unit)) in [
        ("f_wall", "F"),
        ("porosity", "1"),
        ("z", "contacts/membrane"),
        ("f_contact_mean", "F"),
        ("area_mean", "r0^2"),
        ("p_wall", "F/r0"),
    ]
    .iter()
    .enumerate()
    {
        let ms: Vec<(f64, Option<f64>)> = rows
            .iter()
            .map(|r| mean_se(&r.2.iter().map(|v| v[k]).collect::<Vec<_>>()))
            .collect();
        c.f64(
            &format!("{name}_mean"),
            unit,
            ms.iter().map(|m| m.0).collect(),
        );
        c.opt_f64(
            &format!("{name}_se"),
            unit,
            ms.iter().map(|m| m.1).collect(),
        );
    }
    // theory beside the measurements (MODEL.md section 7)
    let th = |f: &dyn Fn(&ReplicaJob, f64, &Vec<[f64; 6]>) -> Option<f64>| {
        rows.iter()
            .map(|(j, p, v)| f(j, *p, v))
            .collect::<Vec<Option<f64>>>()
    };
    c.opt_f64("tau_d", "1", th(&|j, p, _| theory::tau_dilute(&j.scene, p)));
    c.opt_f64(
        "porosity_d",
        "1",
        th(&|j, p, _| theory::tau_dilute(&j.scene, p).map(|t| 1.0 - t)),
    );
    c.opt_f64(
        "r_e",
        "r0",
        th(&|j, p, _| theory::equilibrium_radius(&j.scene, p)),
    );
    c.f64("p_tau_l", "F", get(&|j| theory::p_tau_l(&j.scene)));
    c.f64(
        "p_tau_l0_exact",
        "F",
        get(&|j| theory::p_tau_l0_exact(&j.scene)),
    );
    c.f64("p_q_l0", "F", get(&|j| theory::p_q_l0(&j.scene)));
    c.f64(
        "f_sq",
        "F",
        rows.iter()
            .map(|(j, p, _)| theory::wall_force_square(&j.scene, *p, theory::p_q_l0(&j.scene)))
            .collect(),
    );
    c.opt_f64(
        "f_a",
        "F",
        th(&|j, p, v| {
            let a = v.iter().map(|x| x[4]).sum::<f64>() / v.len() as f64;
            let z = v.iter().map(|x| x[2]).sum::<f64>() / v.len() as f64;
            theory::mean_contact_force(&j.scene, p, (a / std::f64::consts::PI).sqrt(), z)
        }),
    );
    c.finish()
}

type GroupKey = (usize, &'static str, u16, &'static str);

fn group_seed(master: u64, key: &GroupKey) -> u64 {
    let h = sha256_hex(format!("{master}/{}/{}/{}/{}", key.0, key.1, key.2, key.3).as_bytes());
    u64::from_str_radix(&h[..16], 16).expect("hex")
}

struct Hist {
    scale: &'static str,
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
    let mk = |scale: &'static str, e: &[f64]| {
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
    [mk("lin", &lin_edges), mk("log", &log_edges)]
}

fn force_tables(
    plan: &Plan,
    points: &BTreeMap<usize, PointAcc>,
    jobs: &BTreeMap<usize, &ReplicaJob>,
    opts: &AggregateOptions,
    spec: &ValidFitSpec,
) -> (arrow_array::RecordBatch, arrow_array::RecordBatch) {
    // groups: point x {p_l0 bin, z bin} x {mean, fa}
    let mut groups: Vec<(GroupKey, f64, f64, Vec<f64>, Vec<u32>)> = Vec::new();
    for (pt, acc) in points {
        let edges = p_bin_edges(jobs[pt], opts.p_bins);
        let mut by: BTreeMap<(&'static str, u16), Vec<&Sample>> = BTreeMap::new();
        for s in &acc.samples {
            by.entry(("p_l0", s.p_bin)).or_default().push(s);
            by.entry(("z", s.z_bin)).or_default().push(s);
        }
        for ((kind, b), ss) in by {
            let (lo, hi) = if kind == "p_l0" {
                (edges[b as usize], edges[b as usize + 1])
            } else {
                (
                    b as f64 * opts.z_bin_width,
                    (b as f64 + 1.0) * opts.z_bin_width,
                )
            };
            for norm in ["mean", "fa"] {
                let (xs, cl): (Vec<f64>, Vec<u32>) = ss
                    .iter()
                    .map(|s| (if norm == "mean" { s.by_mean } else { s.by_fa }, s.replica))
                    .filter(|(x, _)| x.is_finite() && *x > 0.0)
                    .unzip();
                if !xs.is_empty() {
                    groups.push(((*pt, kind, b, norm), lo, hi, xs, cl));
                }
            }
        }
    }
    let results: Vec<([Hist; 2], Vec<FitRow>)> = groups
        .par_iter()
        .map(|(key, _, _, xs, cl)| {
            let mut rng =
                Pcg64Mcg::seed_from_u64(group_seed(plan.master_seed ^ opts.fit.seed, key));
            (
                histograms(xs, opts.hist_width, opts.hist_per_decade),
                spec.fit(xs, cl, &mut rng),
            )
        })
        .collect();
    // histogram table
    let mut hrows: Vec<(usize, usize, usize)> = Vec::new(); // (group, scale, bin)
    for (g, (h, _)) in results.iter().enumerate() {
        for (si, hh) in h.iter().enumerate() {
            for b in 0..hh.lo.len() {
                hrows.push((g, si, b));
            }
        }
    }
    let hist = {
        let mut c = Cols::new();
        group_cols(
            &mut c,
            &groups,
            jobs,
            &hrows.iter().map(|r| r.0).collect::<Vec<_>>(),
        );
        c.dict(
            "scale",
            hrows
                .iter()
                .map(|&(g, s, _)| results[g].0[s].scale)
                .collect(),
        );
        c.u32("bin", "index", hrows.iter().map(|r| r.2 as u32).collect());
        c.f64(
            "x_lo",
            "1",
            hrows
                .iter()
                .map(|&(g, s, b)| results[g].0[s].lo[b])
                .collect(),
        );
        c.f64(
            "x_hi",
            "1",
            hrows
                .iter()
                .map(|&(g, s, b)| results[g].0[s].hi[b])
                .collect(),
        );
        c.u64(
            "count",
            "count",
            hrows
                .iter()
                .map(|&(g, s, b)| results[g].0[s].count[b])
                .collect(),
        );
        c.f64(
            "density",
            "1",
            hrows
                .iter()
                .map(|&(g, s, b)| results[g].0[s].density[b])
                .collect(),
        );
        c.f64(
            "ccdf",
            "1",
            hrows
                .iter()
                .map(|&(g, s, b)| results[g].0[s].ccdf[b])
                .collect(),
        );
        c.finish()
    };
    // fit table
    let mut frows: Vec<(usize, &FitRow)> = Vec::new();
    for (g, (_, rows)) in results.iter().enumerate() {
        for r in rows {
            frows.push((g, r));
        }
    }
    let fits = {
        let mut c = Cols::new();
        group_cols(
            &mut c,
            &groups,
            jobs,
            &frows.iter().map(|r| r.0).collect::<Vec<_>>(),
        );
        fit_cols(&mut c, &frows.iter().map(|r| r.1).collect::<Vec<_>>());
        c.finish()
    };
    (hist, fits)
}

fn group_cols(
    c: &mut Cols,
    groups: &[(GroupKey, f64, f64, Vec<f64>, Vec<u32>)],
    jobs: &BTreeMap<usize, &ReplicaJob>,
    which: &[usize],
) {
    let js: Vec<&ReplicaJob> = which.iter().map(|&g| jobs[&groups[g].0.0]).collect();
    point_cols_vec(c, &js);
    c.dict("bin_kind", which.iter().map(|&g| groups[g].0.1).collect());
    c.u32(
        "bin_index",
        "index",
        which.iter().map(|&g| groups[g].0.2 as u32).collect(),
    );
    c.f64(
        "bin_lo",
        "F or contacts/membrane",
        which.iter().map(|&g| groups[g].1).collect(),
    );
    c.f64(
        "bin_hi",
        "F or contacts/membrane",
        which.iter().map(|&g| groups[g].2).collect(),
    );
    c.dict(
        "normalisation",
        which.iter().map(|&g| groups[g].0.3).collect(),
    );
    c.u64(
        "n_samples",
        "count",
        which.iter().map(|&g| groups[g].3.len() as u64).collect(),
    );
}

/// The long-format columns of tail-fit rows (shared with `softgrain fit`).
pub fn fit_cols(c: &mut Cols, rows: &[&FitRow]) {
    c.f64("f_min", "1", rows.iter().map(|r| r.f_min).collect());
    c.dict("f_min_rule", rows.iter().map(|r| r.f_min_rule).collect());
    c.dict("model", rows.iter().map(|r| r.model).collect());
    c.u64(
        "n_tail",
        "count",
        rows.iter().map(|r| r.n_tail as u64).collect(),
    );
    c.u64(
        "n_replicas",
        "count",
        rows.iter().map(|r| r.n_replicas as u64).collect(),
    );
    c.dict("p1_name", rows.iter().map(|r| r.p1_name).collect());
    c.opt_f64("p1", "1", rows.iter().map(|r| r.p1).collect());
    c.opt_f64("p1_se", "1", rows.iter().map(|r| r.p1_se).collect());
    c.opt_f64("p1_lo", "1", rows.iter().map(|r| r.p1_lo).collect());
    c.opt_f64("p1_hi", "1", rows.iter().map(|r| r.p1_hi).collect());
    c.dict("p2_name", rows.iter().map(|r| r.p2_name).collect());
    c.opt_f64("p2", "1", rows.iter().map(|r| r.p2).collect());
    c.opt_f64("p2_se", "1", rows.iter().map(|r| r.p2_se).collect());
    c.opt_f64("p2_lo", "1", rows.iter().map(|r| r.p2_lo).collect());
    c.opt_f64("p2_hi", "1", rows.iter().map(|r| r.p2_hi).collect());
    c.opt_f64("loglik", "1", rows.iter().map(|r| r.loglik).collect());
    c.opt_f64("aic", "1", rows.iter().map(|r| r.aic).collect());
    c.opt_f64("bic", "1", rows.iter().map(|r| r.bic).collect());
    c.opt_f64("d_aic", "1", rows.iter().map(|r| r.d_aic).collect());
    c.opt_f64("d_bic", "1", rows.iter().map(|r| r.d_bic).collect());
    c.opt_f64("ks_d", "1", rows.iter().map(|r| r.ks_d).collect());
    c.opt_f64("gof_p", "1", rows.iter().map(|r| r.gof_p).collect());
    c.u64(
        "n_boot",
        "count",
        rows.iter().map(|r| r.n_boot as u64).collect(),
    );
    c.dict("vs_model", rows.iter().map(|r| r.vs_model).collect());
    c.opt_f64("vuong_r", "1", rows.iter().map(|r| r.vuong_r).collect());
    c.opt_f64(
        "vuong_r_norm",
        "1",
        rows.iter().map(|r| r.vuong_r_norm).collect(),
    );
    c.opt_f64("vuong_p", "1", rows.iter().map(|r| r.vuong_p).collect());
    c.opt_f64(
        "vuong_norm_lo",
        "1",
        rows.iter().map(|r| r.vuong_norm_lo).collect(),
    );
    c.opt_f64(
        "vuong_norm_hi",
        "1",
        rows.iter().map(|r| r.vuong_norm_hi).collect(),
    );
    c.opt_f64(
        "nested_lr_p",
        "1",
        rows.iter().map(|r| r.nested_lr_p).collect(),
    );
    c.dict("verdict", rows.iter().map(|r| r.verdict).collect());
    c.opt_f64(
        "rep_p1_mean",
        "1",
        rows.iter().map(|r| r.rep_p1_mean).collect(),
    );
    c.opt_f64("rep_p1_sd", "1", rows.iter().map(|r| r.rep_p1_sd).collect());
    c.u64(
        "rep_n",
        "count",
        rows.iter().map(|r| r.rep_n as u64).collect(),
    );
    c.dict("status", rows.iter().map(|r| r.status).collect());
}

fn area_tables(
    points: &BTreeMap<usize, PointAcc>,
    jobs: &BTreeMap<usize, &ReplicaJob>,
) -> (arrow_array::RecordBatch, arrow_array::RecordBatch) {
    let mut rows: Vec<(&ReplicaJob, f64, (f64, f64, f64), usize)> = Vec::new();
    let mut hist: Vec<(&ReplicaJob, f64, f64, f64, u64, f64)> = Vec::new();
    for (pt, acc) in points {
        for (p, v) in &acc.areas {
            let p = f64::from_bits(*p);
            let g = gaussian_fit(v);
            rows.push((jobs[pt], p, g, v.len()));
            let h = &histograms(v, (g.1 / 4.0).max(1e-6), 10)[0];
            for b in 0..h.lo.len() {
                if h.count[b] > 0 || (h.lo[b] >= g.0 - 5.0 * g.1 && h.hi[b] <= g.0 + 5.0 * g.1) {
                    hist.push((jobs[pt], p, h.lo[b], h.hi[b], h.count[b], h.density[b]));
                }
            }
        }
    }
    let mut c = Cols::new();
    let js: Vec<&ReplicaJob> = rows.iter().map(|r| r.0).collect();
    point_cols_vec(&mut c, &js);
    c.f64("p_l0", "F", rows.iter().map(|r| r.1).collect());
    c.u64("n", "count", rows.iter().map(|r| r.3 as u64).collect());
    c.f64(
        "reduced_area_mean",
        "1",
        rows.iter().map(|r| r.2.0).collect(),
    );
    c.f64("reduced_area_sd", "1", rows.iter().map(|r| r.2.1).collect());
    c.f64("gauss_mu", "1", rows.iter().map(|r| r.2.0).collect());
    c.f64("gauss_sigma", "1", rows.iter().map(|r| r.2.1).collect());
    c.f64("ks_d", "1", rows.iter().map(|r| r.2.2).collect());
    let dist = c.finish();
    let mut c = Cols::new();
    let js: Vec<&ReplicaJob> = hist.iter().map(|r| r.0).collect();
    point_cols_vec(&mut c, &js);
    c.f64("p_l0", "F", hist.iter().map(|r| r.1).collect());
    c.f64("x_lo", "1", hist.iter().map(|r| r.2).collect());
    c.f64("x_hi", "1", hist.iter().map(|r| r.3).collect());
    c.u64("count", "count", hist.iter().map(|r| r.4).collect());
    c.f64("density", "1", hist.iter().map(|r| r.5).collect());
    (dist, c.finish())
}

fn point_cols_vec(c: &mut Cols, js: &[&ReplicaJob]) {
    let fr: Vec<String> = js.iter().map(|j| j.scene.friction.to_string()).collect();
    let law: Vec<String> = js
        .iter()
        .map(|j| j.scene.pressure_law.to_string())
        .collect();
    c.u32(
        "point",
        "index",
        js.iter().map(|j| j.point as u32).collect(),
    );
    c.dict("friction", fr.iter().map(|s| s.as_str()).collect());
    c.dict("pressure_law", law.iter().map(|s| s.as_str()).collect());
    c.f64("eps_l0", "F", js.iter().map(|j| j.scene.eps_l0).collect());
    c.u32(
        "n_membranes",
        "count",
        js.iter().map(|j| j.scene.n_membranes as u32).collect(),
    );
    c.u32(
        "n_points",
        "count",
        js.iter().map(|j| j.scene.n_points as u32).collect(),
    );
    c.f64("box", "r0", js.iter().map(|j| j.scene.box_size).collect());
    c.f64(
        "contact_range",
        "l0",
        js.iter().map(|j| j.scene.contact_range).collect(),
    );
}

fn bulk_table(
    points: &BTreeMap<usize, PointAcc>,
    jobs: &BTreeMap<usize, &ReplicaJob>,
) -> arrow_array::RecordBatch {
    let rows: Vec<(&ReplicaJob, &Vec<f64>)> = points
        .iter()
        .filter(|(_, a)| !a.bulk.is_empty())
        .map(|(p, a)| (jobs[p], &a.bulk))
        .collect();
    let mut c = Cols::new();
    let js: Vec<&ReplicaJob> = rows.iter().map(|r| r.0).collect();
    point_cols_vec(&mut c, &js);
    let ms: Vec<(f64, Option<f64>)> = rows.iter().map(|r| mean_se(r.1)).collect();
    c.u32(
        "n_replicas",
        "count",
        rows.iter().map(|r| r.1.len() as u32).collect(),
    );
    c.opt_f64(
        "p_l0",
        "F",
        rows.iter()
            .map(|r| r.0.protocol.schedule.last().copied())
            .collect(),
    );
    c.f64("k_mean", "F/r0", ms.iter().map(|m| m.0).collect());
    c.opt_f64("k_se", "F/r0", ms.iter().map(|m| m.1).collect());
    c.f64(
        "k_over_e",
        "1/r0",
        rows.iter()
            .zip(&ms)
            .map(|(r, m)| m.0 / r.0.scene.eps_l0)
            .collect(),
    );
    c.opt_f64(
        "k_over_e_se",
        "1/r0",
        rows.iter()
            .zip(&ms)
            .map(|(r, m)| m.1.map(|s| s / r.0.scene.eps_l0))
            .collect(),
    );
    c.f64(
        "k_theory",
        "F/r0",
        rows.iter()
            .map(|r| theory::bulk_modulus(&r.0.scene))
            .collect(),
    );
    c.finish()
}
