//! Writing a replica's tables: from what the simulation produced ([`ReplicaOutput`]) to the
//! typed tables of [`super::schema`], and from there to zstd-compressed Parquet with provenance.
//!
//! Every table carries every parameter of its replica as a typed column (no values hidden in
//! directory names). Timing columns are `wall_time_s` and `finished_at`; they are the only
//! columns that differ between reruns.

use super::IoError;
use super::schema::{
    Cat, Channels, ChannelsRow, Contacts, ContactsRow, DataTable, Membranes, MembranesRow,
    Replicas, ReplicasRow, Snapshots, SnapshotsRow, Steps, StepsRow, Utc, replica_batch,
};
use crate::Vec2;
use crate::params::RecordParams;
use crate::protocol::{ReplicaSummary, StepRecord};
use crate::sweep::ReplicaJob;
use arrow_array::RecordBatch;
use parquet::arrow::ArrowWriter;
use parquet::basic::{Compression, ZstdLevel};
use parquet::file::metadata::KeyValue;
use parquet::file::properties::WriterProperties;
use std::path::Path;

/// Everything one replica produced.
#[derive(Clone, Debug)]
pub struct ReplicaOutput {
    /// The job.
    pub job: ReplicaJob,
    /// Sweep name.
    pub sweep: String,
    /// Records in order.
    pub records: Vec<StepRecord>,
    /// Point positions at chosen records: (record step, P*l0, positions).
    pub snapshots: Vec<(u32, f64, Vec<Vec2>)>,
    /// The onset of wall force at each fraction of `record.onset`, in its order.
    pub onsets: Vec<(f64, Option<crate::observables::Onset>)>,
    /// How it ended, or why it could not start.
    pub summary: Result<ReplicaSummary, String>,
    /// Wall-clock seconds of the simulation (timing).
    pub wall_time_s: f64,
    /// End time, microseconds since the Unix epoch, UTC (timing).
    pub finished_at_us: i64,
}

impl ReplicaOutput {
    /// `done` or `failed`.
    pub fn status(&self) -> &'static str {
        match &self.summary {
            Ok(s) if !s.stop.is_fatal() => "done",
            _ => "failed",
        }
    }
    /// The stop reason's short name (`placement` when the replica could not start).
    pub fn stop_name(&self) -> &'static str {
        match &self.summary {
            Ok(s) => s.stop.name(),
            Err(_) => "placement",
        }
    }
    /// The full stop message.
    pub fn stop_message(&self) -> String {
        match &self.summary {
            Ok(s) => s.stop.to_string(),
            Err(e) => e.clone(),
        }
    }
}

impl StepsRow {
    /// The row of one record; `replica_failed` says whether the replica ended with a fatal stop.
    pub fn from_record(r: &StepRecord, replica_failed: bool) -> Self {
        let o = &r.obs;
        StepsRow {
            step: r.step as i32,
            stage: r.stage,
            p_l0: r.p_l0,
            box_current: r.box_size,
            box_shear: r.box_shear,
            pore_probe: r.channels.as_ref().map(|c| c.probe),
            pore_open_fraction: r.channels.as_ref().map(|c| c.open_fraction),
            pore_spanning_fraction: r.channels.as_ref().map(|c| c.spanning_fraction),
            pore_components: r.channels.as_ref().map(|c| c.components.len() as i32),
            open_contact_fraction: r.channels.as_ref().and_then(|c| c.open_contacts),
            pore_spans: r.channels.as_ref().map(|c| Cat::from(c.spans())),
            joint_spans: r.channels.as_ref().map(|c| Cat::from(c.joint_spans())),
            joint_spanning_fraction: r.channels.as_ref().map(|c| c.joint_spanning_fraction),
            f_wall: o.f_wall,
            f_wall_left: o.f_wall_left,
            f_wall_right: o.f_wall_right,
            f_wall_bottom: o.f_wall_bottom,
            f_wall_top: o.f_wall_top,
            p_wall: o.p_wall,
            f_inflation_net_x: o.f_inflation_net_x,
            f_inflation_net_y: o.f_inflation_net_y,
            area_fraction: o.area_fraction,
            porosity: o.porosity,
            area_mean: o.area_mean,
            z: o.z,
            z_wall: o.z_wall,
            n_contacts: o.n_contacts as i32,
            f_contact_mean: o.f_contact_mean,
            residual: o.residual,
            relax_steps: r.relax_steps as i64,
            stop: Cat::from(r.stop.name()),
            energy: o.energy,
            energy_elastic: o.energy_elastic,
            stretch_max: o.stretch_max,
            replica_failed,
        }
    }
}

/// The record of one step as the jsonl lines of `softgrain scene` print it: the own columns of
/// the steps table, under the same names, except `replica_failed` (not known while a replica
/// runs; a failed scene ends with an error instead).
pub fn record_json(r: &StepRecord) -> serde_json::Value {
    let mut v = serde_json::to_value(StepsRow::from_record(r, false)).expect("a row serialises");
    if let Some(m) = v.as_object_mut() {
        m.remove("replica_failed");
    }
    v
}

/// The `replicas` table: one row.
pub fn replicas_table(o: &ReplicaOutput) -> Replicas {
    let sum = o.summary.as_ref().ok();
    let mut t = Replicas::default();
    t.push(ReplicasRow {
        status: Cat::from(o.status()),
        stop: Cat::from(o.stop_name()),
        stop_message: o.stop_message(),
        n_records: o.records.len() as i32,
        n_unconverged: sum.map_or(0, |s| s.n_unconverged as i32),
        total_steps: sum.map_or(0, |s| s.total_steps as i64),
        point_steps: sum.map_or(0, |s| s.point_steps as i64),
        failed_at_p_l0: sum.and_then(|s| s.failed_at_p_l0),
        bulk_modulus: sum.and_then(|s| s.bulk_modulus),
        bulk_modulus_half: sum.and_then(|s| s.bulk_modulus_half),
        bulk_contact_changes: sum.and_then(|s| s.bulk_contact_changes).map(|c| c as i32),
        bulk_flag: sum.and_then(|s| s.bulk_flag),
        onset_fraction: o.onsets.iter().map(|(f, _)| Some(*f)).collect(),
        onset_p_l0: o.onsets.iter().map(|(_, x)| x.map(|x| x.p_l0)).collect(),
        onset_z: o.onsets.iter().map(|(_, x)| x.map(|x| x.z)).collect(),
        shear_modulus: sum.and_then(|s| s.shear_modulus),
        shear_modulus_half: sum.and_then(|s| s.shear_modulus_half),
        shear_contact_changes: sum.and_then(|s| s.shear_contact_changes).map(|c| c as i32),
        shear_flag: sum.and_then(|s| s.shear_flag),
        physics_version: crate::PHYSICS_VERSION as i32,
        wall_time_s: o.wall_time_s,
        finished_at: Utc(o.finished_at_us),
    });
    t
}

/// The `steps` table: one row per record.
pub fn steps_table(o: &ReplicaOutput) -> Steps {
    let failed = o.status() == "failed";
    let mut t = Steps::default();
    for r in &o.records {
        t.push(StepsRow::from_record(r, failed));
    }
    t
}

/// The `membranes` table: one row per record and membrane.
pub fn membranes_table(o: &ReplicaOutput) -> Membranes {
    let mut t = Membranes::default();
    for r in &o.records {
        for m in &r.obs.membranes {
            t.push(MembranesRow {
                step: r.step as i32,
                p_l0: r.p_l0,
                membrane: m.membrane as i32,
                area: m.area,
                perimeter: m.perimeter,
                reduced_area: m.reduced_area,
                cx: m.cx,
                cy: m.cy,
                n_contacts: m.n_contacts as i32,
                n_wall_contacts: m.n_wall_contacts as i32,
                frictional: m.frictional,
                f_a: m.f_a,
            });
        }
    }
    t
}

/// The `channels` table: one row per record and open component of the pore space.
pub fn channels_table(o: &ReplicaOutput) -> Channels {
    let mut t = Channels::default();
    for r in &o.records {
        for (k, c) in r
            .channels
            .iter()
            .flat_map(|c| c.components.iter().enumerate())
        {
            t.push(ChannelsRow {
                step: r.step as i32,
                component: k as i32,
                area: c.area,
                spans: Cat::from(c.spans()),
            });
        }
    }
    t
}

/// The `contacts` table: one row per record and contacting pair (the force j exerts on i).
pub fn contacts_table(o: &ReplicaOutput) -> Contacts {
    let mut t = Contacts::default();
    for r in &o.records {
        for k in &r.obs.contacts {
            t.push(ContactsRow {
                step: r.step as i32,
                p_l0: r.p_l0,
                z: r.obs.z,
                i: k.i as i32,
                j: k.j as i32,
                fx: k.fx,
                fy: k.fy,
                f: k.f,
                f_normal: k.f_normal,
                f_tangential: k.f_tangential,
                terms: k.terms as i32,
                law: crate::observables::LAWS[usize::from(!k.high)].into(),
            });
        }
    }
    t
}

/// The `snapshots` table: one row per snapshot and point.
pub fn snapshots_table(o: &ReplicaOutput) -> Snapshots {
    let n = o.job.scene.n_points;
    let mut t = Snapshots::default();
    for (s, pl0, pos) in &o.snapshots {
        for (i, q) in pos.iter().enumerate() {
            t.push(SnapshotsRow {
                step: *s as i32,
                p_l0: *pl0,
                membrane: (i / n) as i32,
                vertex: (i % n) as i32,
                x: q.x,
                y: q.y,
            });
        }
    }
    t
}

/// Writes a batch to `path` as Parquet ([`encode`]), atomically.
pub fn write_parquet(path: &Path, batch: &RecordBatch, provenance: &str) -> Result<(), IoError> {
    super::store::check_output(path)?;
    let bytes = encode(batch, provenance, path)?;
    super::write_atomic(path, &bytes)
}

/// The writer properties of every Parquet file softgrain writes: zstd at `level`, the key-value
/// metadata `meta` (the provenance first), `created_by` naming this build, and row groups of at
/// most `max_group_rows` rows where given (else the writer's default).
pub fn parquet_props(
    level: i32,
    meta: Vec<(&str, &str)>,
    max_group_rows: Option<usize>,
) -> WriterProperties {
    let mut b = WriterProperties::builder()
        .set_compression(Compression::ZSTD(
            ZstdLevel::try_new(level).expect("valid level"),
        ))
        .set_key_value_metadata(Some(
            meta.into_iter()
                .map(|(k, v)| KeyValue::new(k.to_string(), v.to_string()))
                .collect(),
        ))
        .set_created_by(format!("softgrain {}", env!("CARGO_PKG_VERSION")));
    if let Some(n) = max_group_rows {
        b = b.set_max_row_group_row_count(Some(n));
    }
    b.build()
}

/// Encodes a batch as a zstd-compressed Parquet file with the provenance in its metadata.
pub fn encode(
    batch: &RecordBatch,
    provenance: &str,
    path_for_errors: &Path,
) -> Result<Vec<u8>, IoError> {
    let props = parquet_props(3, vec![(super::PROVENANCE_KEY, provenance)], None);
    let perr = |e: parquet::errors::ParquetError| IoError::Parquet {
        path: path_for_errors.to_path_buf(),
        message: e.to_string(),
    };
    let mut buf = Vec::new();
    let mut w = ArrowWriter::try_new(&mut buf, batch.schema(), Some(props)).map_err(perr)?;
    w.write(batch).map_err(perr)?;
    w.close().map_err(perr)?;
    Ok(buf)
}

/// Tables a job writes, in write order.
pub fn tables_for(job: &ReplicaJob, record: &RecordParams) -> Vec<DataTable> {
    DataTable::ALL
        .into_iter()
        .filter(|t| match t {
            DataTable::Snapshots => job.snapshots,
            DataTable::Contacts => record.contacts,
            DataTable::Membranes => record.membranes,
            DataTable::Channels => record.channels,
            DataTable::Steps | DataTable::Replicas => true,
        })
        .collect()
}

/// The record batch of `table` for one replica: identity and parameter columns, then the
/// table's own.
pub fn batch(table: DataTable, o: &ReplicaOutput) -> RecordBatch {
    let (j, s) = (&o.job, o.sweep.as_str());
    match table {
        DataTable::Replicas => replica_batch(j, s, &replicas_table(o)),
        DataTable::Steps => replica_batch(j, s, &steps_table(o)),
        DataTable::Membranes => replica_batch(j, s, &membranes_table(o)),
        DataTable::Channels => replica_batch(j, s, &channels_table(o)),
        DataTable::Contacts => replica_batch(j, s, &contacts_table(o)),
        DataTable::Snapshots => replica_batch(j, s, &snapshots_table(o)),
    }
}
