//! The per-replica Parquet tables and their schemas.
//!
//! Every table carries every parameter of its replica as a typed column (no values hidden in
//! directory names): `replica_id`, `sweep`, the scene, protocol and relaxation parameters, `seed`,
//! `seed_index`, `point`. Text columns with few values are dictionary-encoded (pandas reads
//! them as categoricals). Each field has a `unit` in its metadata: `r0` (length), `F` (force, the
//! unit of `E = eps*l0` and `P*l0`), `F/r0`, `r0^2`, `F*r0` (energy), `1` (dimensionless),
//! `count`, `s` (wall-clock seconds). Timing columns are `wall_time_s` and `finished_at`; they
//! are the only columns that differ between reruns.

use super::IoError;
use crate::Vec2;
use crate::protocol::{ReplicaSummary, StepRecord};
use crate::relax::StopReason;
use crate::sweep::ReplicaJob;
use arrow_array::types::Int32Type;
use arrow_array::{
    ArrayRef, BooleanArray, DictionaryArray, Float64Array, RecordBatch, StringArray,
    TimestampMicrosecondArray, UInt32Array, UInt64Array,
};
use arrow_schema::{DataType, Field, Schema, TimeUnit};
use parquet::arrow::ArrowWriter;
use parquet::basic::{Compression, ZstdLevel};
use parquet::file::metadata::KeyValue;
use parquet::file::properties::WriterProperties;
use std::collections::HashMap;
use std::path::Path;
use std::sync::Arc;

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

/// A table under construction: typed columns with units (shared by the aggregate tables).
pub struct Cols {
    fields: Vec<Field>,
    arrays: Vec<ArrayRef>,
}

fn meta(unit: &str) -> HashMap<String, String> {
    HashMap::from([("unit".to_string(), unit.to_string())])
}

#[allow(missing_docs)] // one method per column type
impl Cols {
    pub fn new() -> Self {
        Cols {
            fields: Vec::new(),
            arrays: Vec::new(),
        }
    }
    pub fn push(&mut self, name: &str, unit: &str, nullable: bool, a: ArrayRef) {
        self.fields
            .push(Field::new(name, a.data_type().clone(), nullable).with_metadata(meta(unit)));
        self.arrays.push(a);
    }
    pub fn f64(&mut self, name: &str, unit: &str, v: Vec<f64>) {
        self.push(name, unit, false, Arc::new(Float64Array::from(v)));
    }
    pub fn opt_f64(&mut self, name: &str, unit: &str, v: Vec<Option<f64>>) {
        self.push(name, unit, true, Arc::new(Float64Array::from(v)));
    }
    pub fn u32(&mut self, name: &str, unit: &str, v: Vec<u32>) {
        self.push(name, unit, false, Arc::new(UInt32Array::from(v)));
    }
    pub fn u64(&mut self, name: &str, unit: &str, v: Vec<u64>) {
        self.push(name, unit, false, Arc::new(UInt64Array::from(v)));
    }
    pub fn bool(&mut self, name: &str, v: Vec<bool>) {
        self.push(name, "1", false, Arc::new(BooleanArray::from(v)));
    }
    pub fn dict(&mut self, name: &str, v: Vec<&str>) {
        let a: DictionaryArray<Int32Type> = v.into_iter().collect();
        self.push(name, "category", false, Arc::new(a));
    }
    pub fn string(&mut self, name: &str, v: Vec<String>) {
        self.push(name, "text", false, Arc::new(StringArray::from(v)));
    }
    pub fn timestamp(&mut self, name: &str, v: Vec<i64>) {
        self.push(
            name,
            "UTC",
            false,
            Arc::new(TimestampMicrosecondArray::from(v).with_timezone("UTC")),
        );
    }
    pub fn finish(self) -> RecordBatch {
        let schema = Arc::new(Schema::new(self.fields));
        RecordBatch::try_new(schema, self.arrays)
            .expect("columns of equal length and matching types")
    }
}

/// The parameter columns every table repeats, `n` rows.
fn params(c: &mut Cols, o: &ReplicaOutput, n: usize) {
    let j = &o.job;
    let (s, p, r) = (&j.scene, &j.protocol, &j.relax);
    let rep = |v: f64| vec![v; n];
    c.dict("replica_id", vec![j.id.as_str(); n]);
    c.dict("sweep", vec![o.sweep.as_str(); n]);
    c.u32("point", "index", vec![j.point as u32; n]);
    c.u32("seed_index", "index", vec![j.seed_index; n]);
    c.u64("seed", "seed", vec![s.seed; n]);
    let friction = s.friction.to_string();
    let law = s.pressure_law.to_string();
    let mode = p.mode.to_string();
    let method = r.method.to_string();
    c.dict("friction", vec![friction.as_str(); n]);
    c.dict("pressure_law", vec![law.as_str(); n]);
    c.u32("n_membranes", "count", vec![s.n_membranes as u32; n]);
    c.u32("n_points", "count", vec![s.n_points as u32; n]);
    c.f64("r0", "r0", rep(s.r0));
    c.f64("eps_l0", "F", rep(s.eps_l0));
    c.f64("box", "r0", rep(s.box_size));
    c.f64("contact_range", "l0", rep(s.contact_range));
    c.f64("contact_stiffness", "eps", rep(s.contact_stiffness));
    c.f64("wall_stiffness", "eps", rep(s.wall_stiffness));
    c.f64("mass", "m", rep(s.mass));
    c.dict("mode", vec![mode.as_str(); n]);
    c.f64("rate", "F/time", rep(p.rate));
    c.opt_f64("compress", "1", vec![p.compress; n]);
    c.dict("method", vec![method.as_str(); n]);
    c.f64("tol", "1", rep(r.tol));
    c.u64("max_steps", "count", vec![r.max_steps; n]);
    c.f64("dt_frac", "sqrt(m/k_max)", rep(r.dt_frac));
    c.f64("fire_dt_max", "dt_md", rep(r.fire_dt_max));
    c.f64("damping", "sqrt(k_max/m)", rep(r.damping));
    c.f64("skin", "d_c", rep(r.skin));
}

/// The `replicas` table: one row.
pub fn replicas_batch(o: &ReplicaOutput) -> RecordBatch {
    let mut c = Cols::new();
    params(&mut c, o, 1);
    let sum = o.summary.as_ref().ok();
    c.dict("status", vec![o.status()]);
    c.dict("stop", vec![o.stop_name()]);
    c.string("stop_message", vec![o.stop_message()]);
    c.u32("n_records", "count", vec![o.records.len() as u32]);
    c.u32(
        "n_unconverged",
        "count",
        vec![sum.map_or(0, |s| s.n_unconverged)],
    );
    c.u64(
        "total_steps",
        "count",
        vec![sum.map_or(0, |s| s.total_steps)],
    );
    c.u64(
        "point_steps",
        "count",
        vec![sum.map_or(0, |s| s.point_steps)],
    );
    c.opt_f64(
        "failed_at_p_l0",
        "F",
        vec![sum.and_then(|s| s.failed_at_p_l0)],
    );
    c.opt_f64(
        "bulk_modulus",
        "F/r0",
        vec![sum.and_then(|s| s.bulk_modulus)],
    );
    c.u32("physics_version", "version", vec![crate::PHYSICS_VERSION]);
    c.f64("wall_time_s", "s", vec![o.wall_time_s]);
    c.timestamp("finished_at", vec![o.finished_at_us]);
    c.finish()
}

/// The `steps` table: one row per record.
pub fn steps_batch(o: &ReplicaOutput) -> RecordBatch {
    let rs = &o.records;
    let n = rs.len();
    let mut c = Cols::new();
    params(&mut c, o, n);
    let f = |g: &dyn Fn(&StepRecord) -> f64| rs.iter().map(g).collect::<Vec<f64>>();
    c.u32("step", "index", rs.iter().map(|r| r.step).collect());
    let stages: Vec<String> = rs.iter().map(|r| r.stage.to_string()).collect();
    c.dict("stage", stages.iter().map(|s| s.as_str()).collect());
    c.f64("p_l0", "F", f(&|r| r.p_l0));
    c.f64("box_current", "r0", f(&|r| r.box_size));
    c.f64("f_wall", "F", f(&|r| r.obs.f_wall));
    c.f64("f_wall_left", "F", f(&|r| r.obs.f_wall_left));
    c.f64("f_wall_right", "F", f(&|r| r.obs.f_wall_right));
    c.f64("f_wall_bottom", "F", f(&|r| r.obs.f_wall_bottom));
    c.f64("f_wall_top", "F", f(&|r| r.obs.f_wall_top));
    c.f64("p_wall", "F/r0", f(&|r| r.obs.p_wall));
    c.f64("f_inflation_net_x", "F", f(&|r| r.obs.f_inflation_net_x));
    c.f64("f_inflation_net_y", "F", f(&|r| r.obs.f_inflation_net_y));
    c.f64("area_fraction", "1", f(&|r| r.obs.area_fraction));
    c.f64("porosity", "1", f(&|r| r.obs.porosity));
    c.f64("area_mean", "r0^2", f(&|r| r.obs.area_mean));
    c.f64("z", "contacts/membrane", f(&|r| r.obs.z));
    c.f64("z_wall", "wall contacts/membrane", f(&|r| r.obs.z_wall));
    c.u32(
        "n_contacts",
        "count",
        rs.iter().map(|r| r.obs.n_contacts).collect(),
    );
    c.f64("f_contact_mean", "F", f(&|r| r.obs.f_contact_mean));
    c.f64("residual", "F", f(&|r| r.obs.residual));
    c.u64(
        "relax_steps",
        "count",
        rs.iter().map(|r| r.relax_steps).collect(),
    );
    c.dict("stop", rs.iter().map(|r| r.stop.name()).collect());
    c.opt_f64("energy", "F*r0", rs.iter().map(|r| r.obs.energy).collect());
    c.f64("energy_elastic", "F*r0", f(&|r| r.obs.energy_elastic));
    c.f64("stretch_max", "l0", f(&|r| r.obs.stretch_max));
    c.bool("replica_failed", vec![o.status() == "failed"; n]);
    c.finish()
}

/// The `membranes` table: one row per record and membrane.
pub fn membranes_batch(o: &ReplicaOutput) -> RecordBatch {
    let rows: Vec<(&StepRecord, &crate::observables::MembraneObs)> = o
        .records
        .iter()
        .flat_map(|r| r.obs.membranes.iter().map(move |m| (r, m)))
        .collect();
    let mut c = Cols::new();
    params(&mut c, o, rows.len());
    c.u32("step", "index", rows.iter().map(|(r, _)| r.step).collect());
    c.f64("p_l0", "F", rows.iter().map(|(r, _)| r.p_l0).collect());
    c.u32(
        "membrane",
        "index",
        rows.iter().map(|(_, m)| m.membrane).collect(),
    );
    c.f64("area", "r0^2", rows.iter().map(|(_, m)| m.area).collect());
    c.f64(
        "perimeter",
        "r0",
        rows.iter().map(|(_, m)| m.perimeter).collect(),
    );
    c.f64(
        "reduced_area",
        "1",
        rows.iter().map(|(_, m)| m.reduced_area).collect(),
    );
    c.f64("cx", "r0", rows.iter().map(|(_, m)| m.cx).collect());
    c.f64("cy", "r0", rows.iter().map(|(_, m)| m.cy).collect());
    c.u32(
        "n_contacts",
        "count",
        rows.iter().map(|(_, m)| m.n_contacts).collect(),
    );
    c.u32(
        "n_wall_contacts",
        "count",
        rows.iter().map(|(_, m)| m.n_wall_contacts).collect(),
    );
    c.opt_f64("f_a", "F", rows.iter().map(|(_, m)| m.f_a).collect());
    c.finish()
}

/// The `contacts` table: one row per record and contacting pair (the force j exerts on i).
pub fn contacts_batch(o: &ReplicaOutput) -> RecordBatch {
    let rows: Vec<(&StepRecord, &crate::observables::ContactObs)> = o
        .records
        .iter()
        .flat_map(|r| r.obs.contacts.iter().map(move |k| (r, k)))
        .collect();
    let mut c = Cols::new();
    params(&mut c, o, rows.len());
    c.u32("step", "index", rows.iter().map(|(r, _)| r.step).collect());
    c.f64("p_l0", "F", rows.iter().map(|(r, _)| r.p_l0).collect());
    c.f64(
        "z",
        "contacts/membrane",
        rows.iter().map(|(r, _)| r.obs.z).collect(),
    );
    c.u32("i", "index", rows.iter().map(|(_, k)| k.i).collect());
    c.u32("j", "index", rows.iter().map(|(_, k)| k.j).collect());
    c.f64("fx", "F", rows.iter().map(|(_, k)| k.fx).collect());
    c.f64("fy", "F", rows.iter().map(|(_, k)| k.fy).collect());
    c.f64("f", "F", rows.iter().map(|(_, k)| k.f).collect());
    c.f64(
        "f_normal",
        "F",
        rows.iter().map(|(_, k)| k.f_normal).collect(),
    );
    c.f64(
        "f_tangential",
        "F",
        rows.iter().map(|(_, k)| k.f_tangential).collect(),
    );
    c.u32(
        "terms",
        "count",
        rows.iter().map(|(_, k)| k.terms).collect(),
    );
    c.finish()
}

/// The `snapshots` table: one row per snapshot and point.
pub fn snapshots_batch(o: &ReplicaOutput) -> RecordBatch {
    let n = o.job.scene.n_points;
    let total: usize = o.snapshots.iter().map(|s| s.2.len()).sum();
    let mut c = Cols::new();
    params(&mut c, o, total);
    let mut step = Vec::with_capacity(total);
    let mut p = Vec::with_capacity(total);
    let mut mem = Vec::with_capacity(total);
    let mut pt = Vec::with_capacity(total);
    let mut x = Vec::with_capacity(total);
    let mut y = Vec::with_capacity(total);
    for (s, pl0, pos) in &o.snapshots {
        for (i, q) in pos.iter().enumerate() {
            step.push(*s);
            p.push(*pl0);
            mem.push((i / n) as u32);
            pt.push((i % n) as u32);
            x.push(q.x);
            y.push(q.y);
        }
    }
    c.u32("step", "index", step);
    c.f64("p_l0", "F", p);
    c.u32("membrane", "index", mem);
    c.u32("point", "index", pt);
    c.f64("x", "r0", x);
    c.f64("y", "r0", y);
    c.finish()
}

/// The provenance record stored in every file's key-value metadata (`softgrain.provenance`).
pub fn provenance(o: &ReplicaOutput, plan_hash: &str, git: &str) -> String {
    serde_json::json!({
        "engine": "softgrain",
        "engine_version": env!("CARGO_PKG_VERSION"),
        "physics_version": crate::PHYSICS_VERSION,
        "git_commit": git,
        "sweep": o.sweep,
        "plan_hash": plan_hash,
        "replica_id": o.job.id,
        "seed": o.job.scene.seed,
        "scene": o.job.scene,
        "protocol": o.job.protocol,
        "relax": o.job.relax,
        "status": o.status(),
        "stop": o.stop_message(),
    })
    .to_string()
}

/// Encodes a batch as a zstd-compressed Parquet file with the provenance in its metadata.
pub fn encode(
    batch: &RecordBatch,
    provenance: &str,
    path_for_errors: &Path,
) -> Result<Vec<u8>, IoError> {
    let props = WriterProperties::builder()
        .set_compression(Compression::ZSTD(
            ZstdLevel::try_new(3).expect("valid level"),
        ))
        .set_key_value_metadata(Some(vec![KeyValue::new(
            "softgrain.provenance".to_string(),
            provenance.to_string(),
        )]))
        .set_created_by(format!("softgrain {}", env!("CARGO_PKG_VERSION")))
        .build();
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

/// The table batch by name.
pub fn batch(table: &str, o: &ReplicaOutput) -> RecordBatch {
    match table {
        "replicas" => replicas_batch(o),
        "steps" => steps_batch(o),
        "membranes" => membranes_batch(o),
        "contacts" => contacts_batch(o),
        "snapshots" => snapshots_batch(o),
        other => panic!("unknown table {other}"),
    }
}

/// Data type of a column as Parquet stores it (for schema checks).
pub fn timestamp_type() -> DataType {
    DataType::Timestamp(TimeUnit::Microsecond, Some("UTC".into()))
}

/// Stop reasons that a step record can carry.
pub fn step_stop_names() -> [&'static str; 3] {
    [
        StopReason::Converged.name(),
        StopReason::MaxSteps.name(),
        StopReason::Ramped.name(),
    ]
}
