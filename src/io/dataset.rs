//! The dataset directory as a whole: its plan, manifest and data dictionary, which replicas
//! are done, and reading a replica's tables wherever they are. Storage itself (staging,
//! commits, compaction, integrity, locks) is [`super::store`].

use super::schema::{ColumnDef, DataTable, Table, replica_table_columns};
use super::store::{self, ReplicaState, StoreState, Verify};
use super::{IoError, write_atomic};
use crate::sweep::{Plan, ReplicaJob};
use serde_json::json;

pub use super::tables::tables_for;
use std::path::{Path, PathBuf};

/// The plan's second copy (sealed like `_plan.json`): either repairs the other.
pub const PLAN_COPY: &str = "_plan.copy.json";

/// One copy of the plan, and whether it lacks its checksum.
fn plan_copy(out: &Path, name: &str) -> Result<(Plan, bool), IoError> {
    let p = out.join(name);
    let bytes = std::fs::read(&p).map_err(|source| IoError::Read {
        path: p.clone(),
        source,
    })?;
    let mut unsealed = false;
    let body = match store::seal::unseal(&bytes) {
        Ok(b) => b,
        // a plan written without a checksum is read as it is (it names its version), and
        // reported
        Err(store::seal::SealError::Unsealed) => {
            unsealed = true;
            &bytes[..]
        }
        Err(e) => {
            return Err(IoError::Format {
                path: p,
                message: format!("damaged plan: {e}"),
            });
        }
    };
    // a dataset of another physics version is named as such, before its plan is decoded (its
    // parameters may not be this version's)
    let doc = serde_json::from_slice::<serde_json::Value>(body).map_err(|e| IoError::Format {
        path: p.clone(),
        message: format!("damaged plan: it does not decode ({e})"),
    })?;
    if doc.get("replicas").is_none() || doc.get("hash").is_none() {
        return Err(IoError::Format {
            path: p,
            message: "damaged plan: it has no replicas or hash".into(),
        });
    }
    let v = doc
        .get("physics_version")
        .and_then(|x| x.as_u64())
        .unwrap_or(0);
    if v != crate::PHYSICS_VERSION as u64 {
        return Err(IoError::OtherVersion { path: p, found: v });
    }
    serde_json::from_value(doc)
        .map(|plan| (plan, unsealed))
        .map_err(|e| IoError::Format {
            path: p,
            message: format!("damaged plan: {e}"),
        })
}

/// Reads the plan of `out` back (written by `run`): `_plan.json`, or its copy when it is
/// damaged or missing.
pub fn load_plan(out: &Path) -> Result<Plan, IoError> {
    load_plan_noting(out).map(|(p, _)| p)
}

/// The plan and, when one of its two copies is damaged or missing, what is wrong with it.
pub fn load_plan_noting(out: &Path) -> Result<(Plan, Option<store::MetaDamage>), IoError> {
    let damage = |file: &str, reason: String| {
        Some(store::MetaDamage {
            file: out.join(file),
            reason,
            repairable: true,
        })
    };
    let no_sum = store::seal::SealError::Unsealed.to_string();
    match plan_copy(out, "_plan.json") {
        Ok((p, unsealed)) => {
            let copy = plan_copy(out, PLAN_COPY);
            let note = match copy {
                _ if unsealed => damage("_plan.json", no_sum),
                Ok((c, false)) if c.hash == p.hash => None,
                Ok((_, true)) => damage(PLAN_COPY, no_sum),
                Ok(_) => damage(PLAN_COPY, "differs from _plan.json".into()),
                Err(e) => damage(PLAN_COPY, e.to_string()),
            };
            Ok((p, note))
        }
        Err(e @ IoError::OtherVersion { .. }) => Err(e),
        Err(e) => match plan_copy(out, PLAN_COPY) {
            Ok((p, _)) => Ok((
                p,
                Some(store::MetaDamage {
                    file: out.join("_plan.json"),
                    reason: e.to_string(),
                    repairable: true,
                }),
            )),
            Err(_) => Err(e),
        },
    }
}

/// Checks that `out` may hold `plan`: a directory belongs to one sweep (its name); the same
/// sweep with more or fewer axis values may replace its plan (finished replicas keep their ids).
pub fn check_owner(out: &Path, plan: &Plan) -> Result<(), IoError> {
    let p = out.join("_plan.json");
    if !p.exists() {
        return Ok(());
    }
    match load_plan(out) {
        Ok(old) if old.name != plan.name => Err(IoError::Format {
            path: p,
            message: format!(
                "this directory holds sweep '{}', not '{}': give another --out",
                old.name, plan.name
            ),
        }),
        Ok(_) => Ok(()),
        // another physics version's dataset is never mixed with this one's
        Err(e @ IoError::OtherVersion { .. }) => Err(e),
        // a damaged plan is rewritten: the data's own records say what they are
        Err(_) => Ok(()),
    }
}

/// Writes `_plan.json` and its copy (durably, one after the other) and `_schema.json`.
pub fn write_plan(out: &Path, plan: &Plan, git: &str) -> Result<(), IoError> {
    let plan_json = store::seal::seal_json(plan);
    write_atomic(&out.join("_plan.json"), &plan_json)?;
    write_atomic(&out.join(PLAN_COPY), &plan_json)?;
    let schema = schema_json(plan, git);
    store::write_file(
        &out.join("_schema.json"),
        &store::seal::seal_json(&schema),
        false,
    )
}

/// Rewrites the plan's damaged copy from the intact one, and a damaged `_schema.json` (its
/// provenance then names this build). Returns a note per file rewritten.
pub fn repair_metadata(out: &Path, git: &str) -> Result<Vec<String>, IoError> {
    let (plan, damage) = load_plan_noting(out)?;
    let mut notes = Vec::new();
    if let Some(d) = damage {
        let bytes = store::seal::seal_json(&plan);
        write_atomic(&out.join("_plan.json"), &bytes)?;
        write_atomic(&out.join(PLAN_COPY), &bytes)?;
        notes.push(format!(
            "rewrote {} from its copy ({})",
            d.file.display(),
            d.reason
        ));
    }
    let schema = out.join("_schema.json");
    if let Some(d) = check_sealed(&schema) {
        store::write_file(
            &schema,
            &store::seal::seal_json(&schema_json(&plan, git)),
            false,
        )?;
        refresh_agg_schema(out)?;
        notes.push(format!("rewrote {} ({})", schema.display(), d.reason));
    }
    Ok(notes)
}

/// Whether a sealed derived file (`_manifest.json`, `_schema.json`) is intact (`None`) or what
/// is wrong (a missing file is not damage: it is written again).
pub fn check_sealed(p: &Path) -> Option<store::MetaDamage> {
    let bytes = std::fs::read(p).ok()?;
    let problem = match store::seal::unseal(&bytes) {
        Ok(b) => serde_json::from_slice::<serde_json::Value>(b)
            .err()
            .map(|e| format!("it does not decode ({e})")),
        Err(e) => Some(e.to_string()),
    };
    problem.map(|reason| store::MetaDamage {
        file: p.to_path_buf(),
        reason,
        repairable: true,
    })
}

fn columns_json(cols: &[ColumnDef]) -> serde_json::Value {
    cols.iter()
        .map(|c| {
            json!({
                "name": c.name,
                "type": c.data_type.to_string(),
                "nullable": c.nullable,
                "unit": c.unit,
                "doc": c.doc,
                "values": c.values,
            })
        })
        .collect()
}

/// After `aggregate`: `_schema.json` describes the aggregate tables as this build writes them
/// (a dataset run by an earlier build may lack a table or a column); the data tables and the
/// provenance stay as the run wrote them. A missing or unreadable `_schema.json` is left alone.
pub fn refresh_agg_schema(out: &Path) -> Result<(), IoError> {
    let p = out.join("_schema.json");
    // a schema written without a checksum (by an earlier build) is refreshed too; a damaged one
    // is left to `compact`, which rewrites it from the plan
    let Some(mut doc) = std::fs::read(&p).ok().and_then(|t| {
        let body = match store::seal::unseal(&t) {
            Ok(b) => b,
            Err(store::seal::SealError::Unsealed) => &t[..],
            Err(_) => return None,
        };
        serde_json::from_slice::<serde_json::Value>(body).ok()
    }) else {
        return Ok(());
    };
    let Some(tables) = doc.get_mut("tables").and_then(|t| t.as_object_mut()) else {
        return Ok(());
    };
    let fresh = agg_schema_entries();
    if fresh.iter().all(|(k, v)| tables.get(k) == Some(v)) && check_sealed(&p).is_none() {
        return Ok(());
    }
    for (k, v) in fresh {
        tables.insert(k, v);
    }
    if let Some(o) = doc.as_object_mut() {
        o.remove("checksum");
    }
    store::write_file(&p, &store::seal::seal_json(&doc), false)
}

/// The `_schema.json` entries of the aggregate tables.
fn agg_schema_entries() -> Vec<(String, serde_json::Value)> {
    let point = super::schema::point_column_defs();
    super::agg_schema::AggTable::ALL
        .into_iter()
        .map(|t| {
            let mut v = point.clone();
            v.extend(t.columns());
            (
                format!("agg/{}", t.name()),
                json!({ "row": t.row(), "columns": columns_json(&v) }),
            )
        })
        .collect()
}

/// The data dictionary of a dataset (`_schema.json`): every table with every column's type,
/// unit and meaning, and the dataset's provenance.
pub fn schema_json(plan: &Plan, git: &str) -> serde_json::Value {
    let mut tables = serde_json::Map::new();
    for t in DataTable::ALL {
        tables.insert(
            format!("data/{}", t.name()),
            json!({ "row": t.row(), "columns": columns_json(&replica_table_columns(t.columns())) }),
        );
    }
    tables.extend(agg_schema_entries());
    json!({
        "sweep": plan.name,
        "plan_hash": plan.hash,
        "engine_version": env!("CARGO_PKG_VERSION"),
        "physics_version": crate::PHYSICS_VERSION,
        "git_commit": git,
        "tables": tables,
    })
}

/// Rewrites `_manifest.json` from the store's state.
pub fn write_manifest(
    out: &Path,
    plan: &Plan,
    state: &StoreState,
    git: &str,
) -> Result<(), IoError> {
    let reps: Vec<_> = plan
        .replicas
        .iter()
        .map(|j| {
            let (status, stop) = match state.replicas.get(&j.id) {
                Some(ReplicaState::Damaged { .. }) => ("damaged", ""),
                Some(s) => (s.status().unwrap_or("pending"), s.stop().unwrap_or("")),
                None => ("pending", ""),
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
        "damaged": count("damaged"),
        "commits": state.commits.len(),
        "replicas": reps,
    });
    store::write_file(
        &out.join("_manifest.json"),
        &store::seal::seal_json(&doc),
        false,
    )
}

/// Done, failed, pending and damaged replicas of the sweep in `out`.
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
    /// Ids of the pending replicas, in plan order.
    pub pending_ids: Vec<String>,
    /// Written, finished, not yet compacted (in `_staging`).
    pub staged: usize,
    /// Failed replicas: id and stop reason.
    pub failures: Vec<(String, String)>,
    /// Damaged replicas: id, file and what is wrong.
    pub damaged: Vec<(String, PathBuf, String)>,
    /// Compacted file sets.
    pub commits: usize,
    /// Replicas in the store that are not in the plan.
    pub orphans: usize,
    /// Files under `data/` that no commit lists.
    pub foreign: Vec<PathBuf>,
    /// Temporary files of interrupted or running writes.
    pub temporaries: usize,
    /// Writers running now: `writer (pid on host)`.
    pub writers: Vec<String>,
    /// Damaged, missing or foreign metadata (commit records, staged records, plan, manifest,
    /// schema): `run` or `compact` repairs what an intact copy holds.
    pub metadata: Vec<store::MetaDamage>,
    /// Damaged or missing aggregate tables (`softgrain aggregate` writes them again).
    pub agg: Vec<store::MetaDamage>,
    /// Replicas held by two commits: the replica and the commit whose copy is not read
    /// (`softgrain compact` keeps one).
    pub duplicates: Vec<(String, String)>,
    /// Commits or merges of killed writers not yet finished (readers of `data/` do not see all
    /// of them yet; `softgrain compact` or `run` finishes them).
    pub unfinished: usize,
}

impl StatusReport {
    /// Whether anything needs a repair: damaged replicas, metadata or aggregate tables, foreign
    /// or duplicated files, unfinished commits.
    pub fn needs_repair(&self) -> bool {
        !self.damaged.is_empty()
            || !self.metadata.is_empty()
            || !self.agg.is_empty()
            || !self.foreign.is_empty()
            || !self.duplicates.is_empty()
            || self.unfinished > 0
    }
}

/// The aggregate tables' checksums, `agg/_checksums.json` (sealed): every table's file, its
/// size and SHA-256.
pub const AGG_CHECKSUMS: &str = "_checksums.json";

/// Checks `agg/` against its checksums: every table of this build present, every file's bytes
/// as written. Empty when the dataset was not aggregated.
pub fn check_agg(out: &Path) -> Vec<store::MetaDamage> {
    let dir = out.join("agg");
    let mut v = Vec::new();
    let bad = |file: PathBuf, reason: String| store::MetaDamage {
        file,
        reason,
        repairable: false,
    };
    if let Err(e) = store::check_dir(&dir) {
        return vec![bad(dir, e.to_string())];
    }
    if !dir.exists() {
        return v;
    }
    let sums = dir.join(AGG_CHECKSUMS);
    let recorded: std::collections::BTreeMap<String, (u64, String)> = match std::fs::read(&sums) {
        Err(_) => {
            return vec![bad(
                sums,
                "missing: the aggregate tables cannot be checked".into(),
            )];
        }
        Ok(b) => match store::seal::open_json(&b) {
            Ok(AggSums { files }) => files,
            Err(e) => return vec![bad(sums, e)],
        },
    };
    for t in super::agg_schema::AggTable::ALL {
        let p = t.path(out);
        let name = p
            .file_name()
            .map(|n| n.to_string_lossy().to_string())
            .unwrap_or_default();
        let Some((bytes, sha)) = recorded.get(&name) else {
            v.push(bad(p, "not recorded in agg/_checksums.json".into()));
            continue;
        };
        match std::fs::read(&p) {
            Err(_) => v.push(bad(p, "missing".into())),
            Ok(b) if b.len() as u64 != *bytes => {
                v.push(bad(p, format!("{} bytes, {bytes} recorded", b.len())))
            }
            Ok(b) if store::hash::sha256(&b) != *sha => {
                v.push(bad(p, "its checksum does not match its contents".into()))
            }
            Ok(_) => {}
        }
    }
    v
}

/// What `agg/_checksums.json` holds.
#[derive(serde::Serialize, serde::Deserialize)]
pub struct AggSums {
    /// File name -> (bytes, SHA-256).
    pub files: std::collections::BTreeMap<String, (u64, String)>,
}

/// Refuses to read `agg/` when it is damaged: the error names every damaged table.
pub fn require_agg(out: &Path) -> Result<(), IoError> {
    let bad = check_agg(out);
    if bad.is_empty() {
        return Ok(());
    }
    Err(IoError::Format {
        path: out.join("agg"),
        message: format!(
            "damaged aggregate tables ({}); `softgrain aggregate` writes them again",
            bad.iter()
                .map(|d| format!("{}: {}", d.file.display(), d.reason))
                .collect::<Vec<_>>()
                .join("; ")
        ),
    })
}

/// The status of the dataset in `out` (reads only; `verify` says how thoroughly).
pub fn status(out: &Path, verify: Verify) -> Result<StatusReport, IoError> {
    let (plan, plan_damage) = load_plan_noting(out)?;
    let st = store::scan(out, &plan, verify)?;
    let mut metadata = st.metadata.clone();
    metadata.extend(plan_damage);
    for f in ["_manifest.json", "_schema.json"] {
        metadata.extend(check_sealed(&out.join(f)));
    }
    let mut r = StatusReport {
        sweep: plan.name.clone(),
        planned: plan.replicas.len(),
        done: 0,
        failed: 0,
        pending: 0,
        pending_ids: Vec::new(),
        staged: 0,
        failures: Vec::new(),
        damaged: Vec::new(),
        commits: st.commits.len(),
        orphans: st.orphans,
        foreign: st.foreign.clone(),
        temporaries: st.temporaries,
        writers: store::live_writers(out)
            .into_iter()
            .map(|w| format!("{} (pid {} on {})", w.writer, w.pid, w.host))
            .collect(),
        metadata,
        agg: check_agg(out),
        duplicates: st.duplicates.clone(),
        unfinished: st.unfinished,
    };
    for j in &plan.replicas {
        match &st.replicas[&j.id] {
            ReplicaState::Pending => {
                r.pending += 1;
                r.pending_ids.push(j.id.clone());
            }
            ReplicaState::Damaged { file, reason } => {
                r.damaged.push((j.id.clone(), file.clone(), reason.clone()))
            }
            s => {
                if matches!(s, ReplicaState::Staged { .. }) {
                    r.staged += 1;
                }
                if s.status() == Some("done") {
                    r.done += 1;
                } else {
                    r.failed += 1;
                    r.failures
                        .push((j.id.clone(), s.stop().unwrap_or("").to_string()));
                }
            }
        }
    }
    Ok(r)
}

/// A dataset opened for reading: its plan, and where every replica's rows are.
pub struct Dataset {
    /// Directory.
    pub dir: PathBuf,
    /// The plan.
    pub plan: Plan,
    /// The store's state.
    pub state: StoreState,
}

impl Dataset {
    /// Opens `dir` (checks file presence and sizes; `verify` to check every hash too).
    pub fn open(dir: &Path, verify: Verify) -> Result<Dataset, IoError> {
        let plan = load_plan(dir)?;
        let state = store::scan(dir, &plan, verify)?;
        Ok(Dataset {
            dir: dir.to_path_buf(),
            plan,
            state,
        })
    }

    /// The state of a replica.
    pub fn state(&self, job: &ReplicaJob) -> &ReplicaState {
        &self.state.replicas[&job.id]
    }

    /// A replica's rows of table `T` (`None`: not written, or the replica did not record that
    /// table).
    pub fn read<T: Table>(&self, job: &ReplicaJob, table: DataTable) -> Result<Option<T>, IoError> {
        match store::read_replica_batch(&self.dir, &self.state, job, &self.plan.name, table)? {
            Some(b) => Ok(Some(T::from_batch(
                &b,
                &self.dir.join("data").join(table.name()),
            )?)),
            None => Ok(None),
        }
    }
}

impl Dataset {
    /// Calls `f` with every finished replica of the plan and its batches of `tables` (the
    /// tables it wrote), reading each compacted file once; replicas come commit by commit (then
    /// the staged ones), not in plan order. Every replica's rows are checked against the hash
    /// recorded when it was written: a damaged replica is an error naming its file, or, with
    /// `skip_damaged`, left out and counted (the count is returned).
    pub fn for_each<F>(
        &self,
        tables: &[DataTable],
        skip_damaged: bool,
        mut f: F,
    ) -> Result<usize, IoError>
    where
        F: FnMut(
            &ReplicaJob,
            &std::collections::BTreeMap<DataTable, arrow_array::RecordBatch>,
        ) -> Result<(), IoError>,
    {
        use std::collections::BTreeMap;
        let jobs: BTreeMap<&str, &ReplicaJob> = self
            .plan
            .replicas
            .iter()
            .map(|j| (j.id.as_str(), j))
            .collect();
        let mut skipped = 0;
        let mut damaged = |path: PathBuf, id: &str, why: &str| -> Result<(), IoError> {
            if skip_damaged {
                skipped += 1;
                Ok(())
            } else {
                Err(IoError::Format {
                    path,
                    message: format!(
                        "replica {id}: {why}; `softgrain status` lists damaged replicas and `softgrain run` redoes them (or pass --skip-damaged)"
                    ),
                })
            }
        };
        for (id, st) in &self.state.replicas {
            if let ReplicaState::Damaged { file, reason } = st {
                damaged(file.clone(), id, reason)?;
            }
        }
        'commits: for c in self.state.commits.values() {
            // a replica's rows are read from the commit that holds it (a duplicate is not)
            let live = |r: &&super::store::CommitReplica| {
                matches!(
                    self.state.replicas.get(&r.replica_id),
                    Some(ReplicaState::Committed { stem, .. }) if *stem == c.stem
                )
            };
            if !c.replicas.iter().any(|r| live(&r)) {
                continue;
            }
            let mut files: BTreeMap<DataTable, (PathBuf, arrow_array::RecordBatch)> =
                BTreeMap::new();
            for t in tables {
                if let Some(cf) = c.files.get(t.name()) {
                    let p = store::locate(&self.dir, c, t.name());
                    let read = super::read::read_table(&p)
                        .map_err(|e| format!("its file does not decode ({e})"))
                        .and_then(|b| store::check_schema(&p, cf).map(|()| b));
                    match read {
                        Ok(b) => {
                            files.insert(*t, (p, b));
                        }
                        Err(e) => {
                            // a file that does not decode: every replica with rows in it
                            for r in c.replicas.iter().filter(live) {
                                damaged(p.clone(), &r.replica_id, &e)?;
                            }
                            continue 'commits;
                        }
                    }
                }
            }
            for (k, r) in c.replicas.iter().enumerate() {
                let Some(job) = jobs.get(r.replica_id.as_str()) else {
                    continue;
                };
                if !live(&r) {
                    continue;
                }
                let mut mine = BTreeMap::new();
                let mut bad = None;
                for (t, (p, b)) in &files {
                    if let Some(want) = r.content.get(t.name()) {
                        let range = c.range(k, t.name());
                        if range.end > b.num_rows()
                            || store::content_hash(b, range.clone()) != *want
                        {
                            bad = Some(p.clone());
                            break;
                        }
                        mine.insert(*t, b.slice(range.start, range.len()));
                    }
                }
                match bad {
                    Some(p) => damaged(p, &r.replica_id, "its rows differ from what was written")?,
                    None => f(job, &mine)?,
                }
            }
        }
        for j in &self.plan.replicas {
            if !matches!(
                self.state.replicas.get(&j.id),
                Some(ReplicaState::Staged { .. })
            ) {
                continue;
            }
            let mut mine = BTreeMap::new();
            for t in tables {
                if let Some(b) =
                    store::read_replica_batch(&self.dir, &self.state, j, &self.plan.name, *t)?
                {
                    mine.insert(*t, b);
                }
            }
            match store::check_staged(&self.dir, &j.id, &mine) {
                Some(p) => damaged(p, &j.id, "its staged rows differ from what was written")?,
                None => f(j, &mine)?,
            }
        }
        Ok(skipped)
    }
}
