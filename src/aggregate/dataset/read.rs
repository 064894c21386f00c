//! Reading one replica: its usable records, moduli, onsets, areas and normalised contact
//! forces, reduced to what the aggregation keeps ([`Contribution`]).

use super::*;
use crate::io::schema::{Contacts, Membranes, Replicas, Steps, Table};
use crate::io::{DataTable, IoError};
use crate::protocol::Stage;
use crate::sweep::ReplicaJob;
use std::collections::BTreeMap;
use std::path::Path;

/// One contact reduced to what the statistics need.
#[derive(Clone, Copy, Debug)]
pub(super) struct Sample {
    /// f / <f> of its packing.
    pub(super) by_mean: f64,
    /// f / F_a, F_a averaged over the contact's two membranes.
    pub(super) by_fa: f64,
    pub(super) p_bin: u16,
    pub(super) z_bin: u16,
    /// Plan index of its replica (the bootstrap's cluster).
    pub(super) replica: u32,
}

/// The step observables that the curves average, of one replica at one pressure.
#[derive(Clone, Copy, Debug)]
pub(super) struct CurveSample {
    pub(super) f_wall: f64,
    pub(super) porosity: f64,
    pub(super) z: f64,
    pub(super) f_contact_mean: f64,
    pub(super) area_mean: f64,
    pub(super) p_wall: f64,
    /// Largest point force of the record.
    pub(super) residual: f64,
    /// Fraction of its (non-zero) contacts carrying less than their mean force, where the
    /// contacts were recorded.
    pub(super) weak: Option<f64>,
    /// Open-channel analysis, where the sweep recorded it.
    pub(super) pore: Option<PoreSample>,
}

/// The open-channel analysis of one replica at one pressure.
#[derive(Clone, Copy, Debug)]
pub(super) struct PoreSample {
    /// Open pore fraction.
    pub(super) open: f64,
    /// The pore space joins two opposite walls.
    pub(super) spans: bool,
    /// The joint view (pores and open contacts) joins two opposite walls.
    pub(super) joint_spans: bool,
    /// Fraction of open contacts (none without contacts).
    pub(super) open_contacts: Option<f64>,
}

/// How far from balance one record that gave force samples was, and which bins it fed.
#[derive(Clone, Copy, Debug)]
pub(super) struct RecordResidual {
    pub(super) p_bin: u16,
    pub(super) z_bin: u16,
    /// Largest point force.
    pub(super) residual: f64,
    /// The same over the relaxation's force scale max(P*l0, 1e-3 E).
    pub(super) relative: f64,
}

/// What one replica contributes to its grid point (folded in plan order, so that the result
/// does not depend on how the replicas are laid out in files).
#[derive(Default)]
pub(super) struct Contribution {
    pub(super) samples: Vec<Sample>,
    pub(super) curves: Vec<(u64, CurveSample)>,
    pub(super) areas: Vec<(u64, f64)>,
    pub(super) bulk: Option<f64>,
    /// Its bulk modulus flag is `ok`.
    pub(super) bulk_trusted: bool,
    pub(super) shear: Option<f64>,
    /// Its shear modulus flag is `ok`.
    pub(super) shear_trusted: bool,
    /// P*l0 (bits) of each inflation record that ran out of `relax.max_steps`.
    pub(super) unconverged_at: Vec<u64>,
    pub(super) residuals: Vec<RecordResidual>,
    /// (fraction, onset) of the replica.
    pub(super) onsets: Vec<(f64, Option<crate::observables::Onset>)>,
    pub(super) contacts: u64,
    pub(super) zero_contacts: u64,
}

/// A record that enters the statistics.
#[derive(Clone, Copy)]
pub(super) struct Usable {
    pub(super) p_l0: f64,
    pub(super) z: f64,
    pub(super) residual: f64,
    /// Its sample in the contribution's curves.
    pub(super) curve: usize,
}

pub(super) fn table<T: Table>(
    dir: &Path,
    batches: &BTreeMap<DataTable, arrow_array::RecordBatch>,
    t: DataTable,
) -> Result<Option<T>, IoError> {
    batches
        .get(&t)
        .map(|b| T::from_batch(b, &dir.join("data").join(t.name())))
        .transpose()
}

pub(super) fn contribution(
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
    let usable = usable_records(&st, opts, &mut out);
    let reps: Replicas =
        table(dir, batches, DataTable::Replicas)?.ok_or_else(|| missing(DataTable::Replicas))?;
    moduli(&reps, &mut out);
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
    contact_samples(job, &c, &usable, &fa, opts, &mut out);
    Ok(out)
}

/// The records that enter the statistics: inflation, data of their protocol (relaxed, ramped
/// or finite), and with `include_unconverged` those that ran out of relax.max_steps; their
/// curve samples go into `out`.
fn usable_records(
    st: &Steps,
    opts: &AggregateOptions,
    out: &mut Contribution,
) -> BTreeMap<i32, Usable> {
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
    usable
}

/// The replica's bulk and shear moduli, and whether their flags trust them.
fn moduli(reps: &Replicas, out: &mut Contribution) {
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
}

/// The live contacts of every usable record, normalised by that packing's mean force and by
/// F_a, with the record's bins and residual.
fn contact_samples(
    job: &ReplicaJob,
    c: &Contacts,
    usable: &BTreeMap<i32, Usable>,
    fa: &BTreeMap<(i32, i32), f64>,
    opts: &AggregateOptions,
    out: &mut Contribution,
) {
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
}
