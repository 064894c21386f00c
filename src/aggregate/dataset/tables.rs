//! The aggregate tables of one grid point from its replicas' contributions: curves, force
//! histograms and tail fits per group, areas, moduli and onsets.

use super::*;
use crate::aggregate::fit::{ValidFitSpec, gaussian_fit};
use crate::io::agg_schema::AggTable;
use crate::io::agg_schema::{
    AreaDist, AreaDistRow, AreaHist, AreaHistRow, BulkModulus, BulkModulusRow, Curves, CurvesRow,
    FitGroups, FitGroupsRow, ForceHist, ForceHistRow, Onset, OnsetRow, TailFits, TailFitsRow,
};
use crate::io::agg_schema::{BinKind, HistScale, Normalisation as Norm};
use crate::io::schema::{part, point_batch};
use crate::progress::Meter;
use crate::sweep::ReplicaJob;
use crate::sweep::seed::sha256_hex;
use crate::theory;
use rayon::prelude::*;
use std::collections::BTreeMap;

/// Everything collected for one grid point.
#[derive(Default)]
pub(super) struct PointAcc {
    pub(super) samples: Vec<Sample>,
    /// P*l0 (bits) -> one sample per replica.
    pub(super) curves: BTreeMap<u64, Vec<CurveSample>>,
    /// P*l0 (bits) -> reduced areas of every membrane of every replica.
    pub(super) areas: BTreeMap<u64, Vec<f64>>,
    /// Bulk moduli of the replicas that have a trusted one (flag `ok`), or every one with
    /// `include_flagged_k`.
    pub(super) bulk: Vec<f64>,
    /// Bulk moduli left out for their flag.
    pub(super) bulk_flagged: usize,
    /// Shear moduli, as `bulk`.
    pub(super) shear: Vec<f64>,
    /// Shear moduli left out for their flag.
    pub(super) shear_flagged: usize,
    /// G/K of each replica whose K and G are both used.
    pub(super) g_over_k: Vec<f64>,
    /// The residuals of the records that gave force samples.
    pub(super) residuals: Vec<RecordResidual>,
    /// P*l0 (bits) -> inflation records there that ran out of `relax.max_steps`.
    pub(super) unconverged: BTreeMap<u64, u32>,
    /// Onset fraction (bits) -> each replica's onset, or none.
    pub(super) onsets: BTreeMap<u64, Vec<Option<crate::observables::Onset>>>,
}

/// Mean and largest residual (absolute and relative) of a set of records.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub(super) struct ResidualStats {
    pub(super) mean: f64,
    pub(super) max: f64,
    pub(super) rel_max: f64,
}

impl ResidualStats {
    pub(super) fn of<'a>(rs: impl Iterator<Item = &'a RecordResidual>) -> ResidualStats {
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
    pub(super) fn of(self, s: &Sample) -> f64 {
        match self {
            Norm::Mean => s.by_mean,
            Norm::Fa => s.by_fa,
        }
    }
}

/// One force group: the normalised forces of one bin of one grid point.
pub(super) struct Group {
    pub(super) point: usize,
    pub(super) kind: BinKind,
    pub(super) bin: u16,
    pub(super) norm: Norm,
    pub(super) lo: f64,
    pub(super) hi: f64,
    pub(super) xs: Vec<f64>,
    /// The replica of each sample.
    pub(super) clusters: Vec<u32>,
    /// How far from balance the group's records were.
    pub(super) residual: ResidualStats,
}

impl Group {
    /// The seed of every draw of this group: a hash of the master seed and the group key.
    pub(super) fn seed(&self, master: u64) -> u64 {
        let key = format!(
            "{master}/{}/{}/{}/{}",
            self.point,
            self.kind.name(),
            self.bin,
            self.norm.name()
        );
        u64::from_str_radix(&sha256_hex(key.as_bytes())[..16], 16).expect("hex")
    }

    pub(super) fn row(&self) -> FitGroupsRow {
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

pub(super) fn p_bin_edges(job: &ReplicaJob, k: usize) -> Vec<f64> {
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

pub(super) fn bin_of(edges: &[f64], x: f64) -> u16 {
    let k = edges.len() - 1;
    (0..k).find(|&i| x < edges[i + 1]).unwrap_or(k - 1) as u16
}

/// The agg tables of one grid point (or of none: the empty tables).
pub(super) struct PointTables {
    pub(super) curves: arrow_array::RecordBatch,
    pub(super) hist: arrow_array::RecordBatch,
    pub(super) fits: arrow_array::RecordBatch,
    pub(super) area_dist: arrow_array::RecordBatch,
    pub(super) area_hist: arrow_array::RecordBatch,
    pub(super) bulk: arrow_array::RecordBatch,
    pub(super) onset: arrow_array::RecordBatch,
}

impl PointTables {
    /// This grid point's rows of aggregate table `t`.
    pub(super) fn batch(&self, t: AggTable) -> &arrow_array::RecordBatch {
        match t {
            AggTable::Curves => &self.curves,
            AggTable::ForceHist => &self.hist,
            AggTable::TailFits => &self.fits,
            AggTable::AreaDist => &self.area_dist,
            AggTable::AreaHist => &self.area_hist,
            AggTable::BulkModulus => &self.bulk,
            AggTable::Onset => &self.onset,
        }
    }
}

/// Folds the contributions of one grid point's replicas (in plan order) and computes its rows.
pub(super) fn point_tables(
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

/// Mean and standard error (`None` below two values).
pub(super) fn mean_se(v: &[f64]) -> (f64, Option<f64>) {
    let n = v.len() as f64;
    let m = v.iter().sum::<f64>() / n;
    if v.len() < 2 {
        return (m, None);
    }
    let var = v.iter().map(|x| (x - m).powi(2)).sum::<f64>() / (n - 1.0);
    (m, Some((var / n).sqrt()))
}

pub(super) fn curves_table(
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
pub(super) struct Hist {
    pub(super) scale: HistScale,
    pub(super) lo: Vec<f64>,
    pub(super) hi: Vec<f64>,
    pub(super) count: Vec<u64>,
    pub(super) density: Vec<f64>,
    pub(super) ccdf: Vec<f64>,
}

/// Linear and logarithmic histograms of `xs` (all finite, > 0): count, density (integrates to 1
/// over the bins) and CCDF at each bin's lower edge.
pub(super) fn histograms(xs: &[f64], width: f64, per_decade: usize) -> [Hist; 2] {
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
pub(super) fn groups(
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

pub(super) fn force_tables(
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

pub(super) fn area_tables(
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

pub(super) fn bulk_table(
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

pub(super) fn onset_table(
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
