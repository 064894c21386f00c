//! One replica: simulated with the records its tables need, then staged in the store.

use crate::io::IoError;
use crate::io::dataset::tables_for;
use crate::io::store;
use crate::io::tables::{ReplicaOutput, batch};
use crate::protocol::run_replica;
use crate::sweep::{RecordParams, ReplicaJob};
use std::path::Path;
use std::time::Instant;

/// Runs one replica and collects everything its tables need.
pub fn simulate(job: &ReplicaJob, sweep: &str, record: &RecordParams) -> ReplicaOutput {
    simulate_with(job, sweep, record, &|_, _| {})
}

/// [`simulate`], calling `on_record(p_l0, records so far)` after each record (for progress).
pub fn simulate_with(
    job: &ReplicaJob,
    sweep: &str,
    record: &RecordParams,
    on_record: &(dyn Fn(f64, usize) + Sync),
) -> ReplicaOutput {
    let t = Instant::now();
    let mut records = Vec::new();
    let mut snapshots = Vec::new();
    let every = record.snapshots_every.max(1);
    let mut last: Option<(u32, f64, Vec<crate::Vec2>)> = None;
    let summary = run_replica(&job.scene, &job.protocol, &job.relax, |rec, pack| {
        let mut rec = rec.clone();
        if record.channels {
            let forces: Vec<f64> = rec.obs.contacts.iter().map(|c| c.f).collect();
            let pairs: Vec<(u32, u32, f64)> =
                rec.obs.contacts.iter().map(|c| (c.i, c.j, c.f)).collect();
            let closed = crate::channels::closed_pairs(&pairs, record.open_force);
            let mut ch = crate::channels::analyse(
                pack,
                job.scene.dc(),
                record.channel_probe * job.scene.r0,
                &closed,
            );
            ch.open_contacts = crate::channels::open_contact_fraction(&forces, record.open_force);
            rec.channels = Some(ch);
        }
        if !record.contacts {
            rec.obs.contacts.clear();
        }
        if !record.membranes {
            rec.obs.membranes.clear();
        }
        if job.snapshots {
            if rec.step % every == 0 {
                snapshots.push((rec.step, rec.p_l0, pack.pos.clone()));
                last = None;
            } else {
                last = Some((rec.step, rec.p_l0, pack.pos.clone()));
            }
        }
        let p_l0 = rec.p_l0;
        records.push(rec);
        on_record(p_l0, records.len());
    })
    .map_err(|e| e.to_string());
    if let Some(l) = last {
        snapshots.push(l);
    }
    let wall = t.elapsed().as_secs_f64();
    let now = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map(|d| d.as_micros() as i64)
        .unwrap_or(0);
    let curve: Vec<(f64, f64, f64)> = records
        .iter()
        .filter(|r| r.stage == crate::protocol::Stage::Inflate)
        .map(|r| (r.p_l0, r.obs.f_wall, r.obs.z))
        .collect();
    let onsets = crate::observables::wall_force_onsets(&curve, &record.onset);
    ReplicaOutput {
        job: job.clone(),
        sweep: sweep.to_string(),
        records,
        snapshots,
        onsets,
        summary,
        wall_time_s: wall,
        finished_at_us: now,
    }
}

/// Stages a finished replica's tables (see [`crate::io::store`]).
pub fn write_replica(out: &Path, o: &ReplicaOutput, record: &RecordParams) -> Result<(), IoError> {
    let tables: Vec<_> = tables_for(&o.job, record)
        .into_iter()
        .map(|t| (t, batch(t, o)))
        .collect();
    store::stage(
        out,
        &o.job.id,
        o.job.index,
        o.status(),
        o.stop_name(),
        &tables,
        false,
    )
}
