//! The dataset directory as a whole: its plan, its manifest, and which replicas are done.
//!
//! ```text
//! <out>/_plan.json                         the expanded plan (every replica's parameters)
//! <out>/_manifest.json                     plan hash, provenance, status of every replica
//! <out>/data/<table>/part-<replica_id>.parquet
//! ```
//!
//! A replica is done when every table it writes is on disk; `replicas` is written last, so its
//! file marks the replica as finished. Everything here reads files only.

use super::schema::{DataTable, Replicas};
use super::{IoError, part_path, read, write_atomic};
use crate::params::RecordParams;
use crate::sweep::{Plan, ReplicaJob};
use serde_json::json;
use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};

/// Tables a job writes, in write order.
pub fn tables_for(job: &ReplicaJob, record: &RecordParams) -> Vec<DataTable> {
    DataTable::ALL
        .into_iter()
        .filter(|t| match t {
            DataTable::Snapshots => job.snapshots,
            DataTable::Contacts => record.contacts,
            DataTable::Membranes => record.membranes,
            DataTable::Steps | DataTable::Replicas => true,
        })
        .collect()
}

/// True when every table the job needs is on disk.
pub fn is_done(out: &Path, job: &ReplicaJob, record: &RecordParams) -> bool {
    tables_for(job, record)
        .iter()
        .all(|t| part_path(out, *t, &job.id).exists())
}

/// How a written replica ended, from its `replicas` file.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct ReplicaStatus {
    /// `done` or `failed`.
    pub status: String,
    /// The stop reason's short name.
    pub stop: String,
}

impl ReplicaStatus {
    /// Status `done`.
    pub fn is_done(&self) -> bool {
        self.status == "done"
    }
}

/// Status of every replica of `plan` that has a `replicas` file in `out`, by replica id.
pub fn replica_statuses(
    out: &Path,
    plan: &Plan,
) -> Result<BTreeMap<String, ReplicaStatus>, IoError> {
    let wanted: BTreeSet<&str> = plan.replicas.iter().map(|j| j.id.as_str()).collect();
    let mut m = BTreeMap::new();
    for p in read::part_files(out, DataTable::Replicas)? {
        let Some(id) = read::part_id(&p) else {
            continue;
        };
        if !wanted.contains(id.as_str()) {
            continue;
        }
        let r: Replicas = read::read(&p)?;
        let (Some(status), Some(stop)) = (r.status.first(), r.stop.first()) else {
            return Err(IoError::Format {
                path: p,
                message: "a replicas file without a row".into(),
            });
        };
        m.insert(
            id,
            ReplicaStatus {
                status: status.0.clone(),
                stop: stop.0.clone(),
            },
        );
    }
    Ok(m)
}

/// Reads the plan of `out` back (written by `run`).
pub fn load_plan(out: &Path) -> Result<Plan, IoError> {
    let p = out.join("_plan.json");
    let text = std::fs::read_to_string(&p).map_err(|source| IoError::Read {
        path: p.clone(),
        source,
    })?;
    serde_json::from_str(&text).map_err(|e| IoError::Format {
        path: p,
        message: e.to_string(),
    })
}

/// Writes `_plan.json` (the expanded plan) and `_manifest.json` (status of every replica).
pub fn write_plan_and_manifest(out: &Path, plan: &Plan, git: &str) -> Result<(), IoError> {
    let plan_json = serde_json::to_vec_pretty(plan).expect("plan serialises");
    write_atomic(&out.join("_plan.json"), &plan_json)?;
    write_manifest(out, plan, git)
}

/// Rewrites `_manifest.json` from the files on disk.
pub fn write_manifest(out: &Path, plan: &Plan, git: &str) -> Result<(), IoError> {
    let st = replica_statuses(out, plan)?;
    let reps: Vec<_> = plan
        .replicas
        .iter()
        .map(|j| {
            let (status, stop) = match st.get(&j.id) {
                Some(s) if is_done(out, j, &plan.record) => (s.status.clone(), s.stop.clone()),
                _ => ("pending".to_string(), String::new()),
            };
            json!({ "index": j.index, "id": j.id, "point": j.point, "seed_index": j.seed_index, "seed": j.scene.seed, "status": status, "stop": stop, "axes": j.axis_values })
        })
        .collect();
    let count = |s: &str| reps.iter().filter(|r| r["status"] == s).count();
    let doc = json!({
        "sweep": plan.name,
        "plan_hash": plan.hash,
        "engine_version": env!("CARGO_PKG_VERSION"),
        "physics_version": crate::PHYSICS_VERSION,
        "git_commit": git,
        "n_replicas": plan.replicas.len(),
        "done": count("done"),
        "failed": count("failed"),
        "pending": count("pending"),
        "replicas": reps,
    });
    write_atomic(
        &out.join("_manifest.json"),
        serde_json::to_string_pretty(&doc).expect("json").as_bytes(),
    )
}

/// Part files under `out` whose replica is not in `plan`.
pub fn orphans(out: &Path, plan: &Plan) -> Result<Vec<PathBuf>, IoError> {
    let ids: BTreeSet<&str> = plan.replicas.iter().map(|j| j.id.as_str()).collect();
    let mut v = Vec::new();
    for t in DataTable::ALL {
        for p in read::part_files(out, t)? {
            if read::part_id(&p).is_none_or(|id| !ids.contains(id.as_str())) {
                v.push(p);
            }
        }
    }
    Ok(v)
}

/// Done, failed and pending replicas of the sweep in `out` (from `_plan.json` and the files).
#[derive(Clone, Debug, PartialEq)]
pub struct StatusReport {
    /// Sweep name.
    pub sweep: String,
    /// Replicas planned.
    pub planned: usize,
    /// Written, status done.
    pub done: usize,
    /// Written, status failed.
    pub failed: usize,
    /// Not written.
    pub pending: usize,
    /// Failed replicas: id and stop reason.
    pub failures: Vec<(String, String)>,
    /// Part files of replicas not in the plan.
    pub orphans: usize,
    /// Leftover temporary files of interrupted writes.
    pub temporaries: usize,
}

/// The status of the dataset in `out`.
pub fn status(out: &Path) -> Result<StatusReport, IoError> {
    let plan = load_plan(out)?;
    let st = replica_statuses(out, &plan)?;
    let mut r = StatusReport {
        sweep: plan.name.clone(),
        planned: plan.replicas.len(),
        done: 0,
        failed: 0,
        pending: 0,
        failures: Vec::new(),
        orphans: orphans(out, &plan)?.len(),
        temporaries: 0,
    };
    for j in &plan.replicas {
        match st.get(&j.id) {
            Some(s) if is_done(out, j, &plan.record) => {
                if s.is_done() {
                    r.done += 1;
                } else {
                    r.failed += 1;
                    r.failures.push((j.id.clone(), s.stop.clone()));
                }
            }
            _ => r.pending += 1,
        }
    }
    for t in DataTable::ALL {
        let d = out.join("data").join(t.name());
        if let Ok(rd) = std::fs::read_dir(&d) {
            r.temporaries += rd
                .filter_map(Result::ok)
                .filter(|e| e.file_name().to_string_lossy().ends_with(".tmp"))
                .count();
        }
    }
    Ok(r)
}
