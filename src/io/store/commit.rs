//! Commits: compacted files and their records, and the write of a commit of staged replicas
//! (pending files, the record: the commit point, the renames into `data/`). The order of writes
//! is in the module docs of [`super`]; the log readers snapshot is [`super::log`], merges
//! [`super::merge()`], recovery and repair [`super::recover()`].

use super::fsx::{
    ensure_dir, rerr, sync_dir, sync_this_dir, valid_id, valid_stem, werr, write_file,
};
use super::hash::{content_hash, schema_hash, sha256};
use super::log::core_of;
use super::staging::{StagedReplica, read_staged, read_staged_table, unstage};
use super::{ROW_GROUP_ROWS, ROWS_PER_COMMIT, crash, seal};
use crate::io::schema::DataTable;
use crate::io::{IoError, read};
use crate::sweep::{Plan, ReplicaJob};
use arrow_array::RecordBatch;
use parquet::arrow::ArrowWriter;
use parquet::file::properties::WriterProperties;
use serde::{Deserialize, Serialize};
use std::collections::{BTreeMap, BTreeSet};
use std::fs::{self, File, OpenOptions};
use std::path::{Path, PathBuf};

/// The Parquet key-value metadata key under which every compacted file carries its part of its
/// commit's record (sealed JSON).
pub const COMMIT_KEY: &str = "softgrain.commit";

/// One table file of a commit.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct CommitFile {
    /// File name under `data/<table>/`.
    pub file: String,
    /// Rows.
    pub rows: u64,
    /// Bytes.
    pub bytes: u64,
    /// [`schema_hash`] of the file's schema as a reader decodes it (column names, types,
    /// units, docs, provenance), which the rows' content hashes do not cover.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub schema: Option<String>,
}

/// One replica of a commit: where its rows are and what they hash to.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct CommitReplica {
    /// Replica id.
    pub replica_id: String,
    /// Plan index.
    pub index: usize,
    /// `done` or `failed`.
    pub status: String,
    /// Stop reason.
    pub stop: String,
    /// Rows per table (its rows follow those of the replicas before it, in this order).
    pub rows: BTreeMap<String, u64>,
    /// [`content_hash`] of its rows, per table.
    pub content: BTreeMap<String, String>,
}

/// What makes a commit one part of a merge: the merge replaces the commits it supersedes once
/// every one of its parts is recorded.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct MergePart {
    /// The merge (12 hex digits, shared by its parts).
    pub id: String,
    /// This part, from 0.
    pub part: usize,
    /// How many parts the merge has.
    pub parts: usize,
    /// The stems of the commits it replaces.
    pub supersedes: Vec<String>,
}

/// A commit record: a set of compacted files and the replicas they hold.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct Commit {
    /// Name stem of its files.
    pub stem: String,
    /// Plan hash when it was written.
    pub plan_hash: String,
    /// Set when the commit is a part of a merge.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub merge: Option<MergePart>,
    /// Its files by table.
    pub files: BTreeMap<String, CommitFile>,
    /// Its replicas, in plan order.
    pub replicas: Vec<CommitReplica>,
    /// Tables whose file and record are both lost (a record rebuilt without them): every
    /// replica of the commit is damaged.
    #[serde(skip)]
    pub unknown: BTreeSet<String>,
}

impl Commit {
    /// The row range of replica `k` in `table`.
    pub fn range(&self, k: usize, table: &str) -> std::ops::Range<usize> {
        let before: u64 = self.replicas[..k]
            .iter()
            .map(|r| r.rows.get(table).copied().unwrap_or(0))
            .sum();
        let n = self.replicas[k].rows.get(table).copied().unwrap_or(0);
        before as usize..(before + n) as usize
    }

    /// Whether every name in it is one the store writes (ids, stems, tables, file names), so
    /// that none can lead outside the dataset.
    pub(super) fn names_valid(&self) -> bool {
        valid_stem(&self.stem)
            && self
                .files
                .iter()
                .all(|(t, f)| DataTable::from_name(t).is_some() && f.file == part_name(&self.stem))
            && self.replicas.iter().all(|r| {
                valid_id(&r.replica_id)
                    && r.rows.keys().all(|t| self.files.contains_key(t))
                    && r.content.keys().all(|t| r.rows.contains_key(t))
            })
            && self.merge.as_ref().is_none_or(|m| {
                m.part < m.parts
                    && m.id.len() == 12
                    && m.id.bytes().all(|b| b.is_ascii_hexdigit())
                    && m.supersedes.iter().all(|s| valid_stem(s))
            })
            && self.files.iter().all(|(t, f)| {
                f.rows
                    == self
                        .replicas
                        .iter()
                        .map(|r| r.rows.get(t).copied().unwrap_or(0))
                        .sum::<u64>()
            })
    }
}

pub(crate) fn part_name(stem: &str) -> String {
    format!("part-{stem}.parquet")
}

pub(crate) fn commits_dir(out: &Path) -> PathBuf {
    out.join("_commits")
}

pub(super) fn record_path(out: &Path, stem: &str) -> PathBuf {
    commits_dir(out).join(format!("{stem}.json"))
}

pub(crate) fn pending_root(out: &Path) -> PathBuf {
    out.join("_pending")
}

pub(super) fn pending_dir(out: &Path, stem: &str) -> PathBuf {
    pending_root(out).join(stem)
}

pub(super) fn pending_file(out: &Path, stem: &str, table: &str) -> PathBuf {
    pending_dir(out, stem).join(format!("{table}.parquet"))
}

pub(crate) fn data_dir(out: &Path, table: &str) -> PathBuf {
    out.join("data").join(table)
}

pub(crate) fn data_file(out: &Path, table: &str, file: &str) -> PathBuf {
    data_dir(out, table).join(file)
}

/// Where a commit's file of `table` is: published under `data/`, or still under `_pending/`
/// (committed, its rename not yet done); the `data/` path when it is in neither.
pub fn locate(out: &Path, c: &Commit, table: &str) -> PathBuf {
    let p = data_file(out, table, &part_name(&c.stem));
    if fs::symlink_metadata(&p).is_ok() {
        return p;
    }
    let q = pending_file(out, &c.stem, table);
    if fs::symlink_metadata(&q).is_ok_and(|m| m.file_type().is_file()) {
        return q;
    }
    p
}

pub(super) fn zstd_props(provenance: &str, core: &str, sorted_rows: usize) -> WriterProperties {
    crate::io::tables::parquet_props(
        1,
        vec![(crate::io::PROVENANCE_KEY, provenance), (COMMIT_KEY, core)],
        Some(sorted_rows.clamp(1, ROW_GROUP_ROWS)),
    )
}

/// The rows of replica `k` of a commit being written, in `table` (`None`: it has none there).
pub(super) type RowsOf<'a> = dyn FnMut(usize, &str) -> Result<Option<RecordBatch>, IoError> + 'a;

/// Writes a commit's files under `_pending/<stem>/` (each synced, then the directory); with
/// `check_rows`, every replica's rows are checked against its recorded content hash on the way
/// (rows decoded from other Parquet files; staged rows come checked by their file checksums);
/// returns the commit with its files' sizes and schema hashes.
pub(super) fn write_pending(
    out: &Path,
    mut c: Commit,
    provenance: &serde_json::Value,
    rows_of: &mut RowsOf<'_>,
    check_rows: bool,
) -> Result<Commit, IoError> {
    let dir = pending_dir(out, &c.stem);
    ensure_dir(&pending_root(out))?;
    if dir.exists() {
        // an uncommitted attempt of the same commit: its record does not exist (checked by the
        // caller), so nothing refers to it
        fs::remove_dir_all(&dir).map_err(werr(&dir))?;
        crash::point("pending: stale attempt removed");
    }
    fs::create_dir(&dir).map_err(werr(&dir))?;
    sync_dir(&dir);
    crash::point("pending: directory");
    let tables: Vec<String> = c.files.keys().cloned().collect();
    for t in &tables {
        let p = pending_file(out, &c.stem, t);
        let core = String::from_utf8(seal::seal_json_compact(&core_of(&c, t))).expect("json");
        let mut prov = provenance.clone();
        prov["table"] = serde_json::json!(t);
        prov["commit"] = serde_json::json!(c.stem);
        prov["replicas"] = serde_json::json!(c.replicas.len());
        let rows = c.files[t].rows;
        let res = (|| {
            let f = OpenOptions::new()
                .write(true)
                .create_new(true)
                .open(&p)
                .map_err(werr(&p))?;
            let perr = |e: parquet::errors::ParquetError| IoError::Parquet {
                path: p.clone(),
                message: e.to_string(),
            };
            let mut w: Option<ArrowWriter<File>> = None;
            let mut f = Some(f);
            for k in 0..c.replicas.len() {
                let Some(want) = c.replicas[k].content.get(t).cloned() else {
                    continue;
                };
                let Some(b) = rows_of(k, t)? else {
                    continue;
                };
                if check_rows && content_hash(&b, 0..b.num_rows()) != want {
                    return Err(IoError::Format {
                        path: p.clone(),
                        message: format!(
                            "replica {}: its rows differ from what was written; `softgrain run` redoes it",
                            c.replicas[k].replica_id
                        ),
                    });
                }
                if w.is_none() {
                    let props = zstd_props(&prov.to_string(), &core, rows as usize);
                    w = Some(
                        ArrowWriter::try_new(f.take().expect("once"), b.schema(), Some(props))
                            .map_err(perr)?,
                    );
                }
                w.as_mut().expect("created").write(&b).map_err(perr)?;
            }
            let Some(w) = w else {
                return Err(IoError::Format {
                    path: p.clone(),
                    message: "a table of the commit has no replica".into(),
                });
            };
            let file = w.into_inner().map_err(perr)?;
            file.sync_all().map_err(werr(&p))?;
            Ok(file.metadata().map_err(rerr(&p))?.len())
        })();
        let bytes = res?;
        let schema = read::read_schema(&p)?;
        let schema = schema_hash(&schema);
        let f = c.files.get_mut(t).expect("listed");
        f.bytes = bytes;
        f.schema = Some(schema);
        crash::point("pending: file written and synced");
    }
    sync_this_dir(&dir);
    crash::point("pending: directory synced");
    Ok(c)
}

/// Writes a commit's record (synced, renamed, directory synced): the commit point.
pub(super) fn write_record(out: &Path, c: &Commit) -> Result<(), IoError> {
    let dir = commits_dir(out);
    ensure_dir(&dir)?;
    // the rename inside is the commit point
    write_file(&record_path(out, &c.stem), &seal::seal_json(c), true)
}

/// Renames a committed file set from `_pending/` into `data/` (what is already there is left);
/// then removes the emptied pending directory.
pub(super) fn publish(out: &Path, c: &Commit) -> Result<usize, IoError> {
    let mut n = 0;
    if c.merge.is_some() {
        return Ok(0); // a merge is published by switching whole directories
    }
    for t in c.files.keys() {
        let dest = data_file(out, t, &part_name(&c.stem));
        if fs::symlink_metadata(&dest).is_ok() {
            continue;
        }
        let src = pending_file(out, &c.stem, t);
        if !src.exists() {
            continue; // lost: `scan` reports it
        }
        ensure_dir(&data_dir(out, t))?;
        fs::rename(&src, &dest).map_err(werr(&dest))?;
        sync_dir(&dest);
        n += 1;
        crash::point("publish: file renamed into data/");
    }
    remove_pending(out, &c.stem)?;
    Ok(n)
}

/// Removes a commit's pending directory (after its files are published or superseded).
pub(super) fn remove_pending(out: &Path, stem: &str) -> Result<(), IoError> {
    let dir = pending_dir(out, stem);
    if fs::symlink_metadata(&dir).is_ok() {
        fs::remove_dir_all(&dir).map_err(werr(&dir))?;
        sync_this_dir(&pending_root(out));
        crash::point("pending: directory removed");
    }
    Ok(())
}

/// A commit stem for replicas starting at plan index `first`.
pub(super) fn stem_for(first: usize, ids: &[&str], salt: &str) -> String {
    format!(
        "{first:06}-{}",
        &sha256(format!("{}{salt}", ids.join(",")).as_bytes())[..12]
    )
}

/// Compacts the staged replicas `jobs` (finished, in plan order) into commits of at most
/// [`ROWS_PER_COMMIT`] rows per table; returns the commits written. `provenance` goes into
/// every file's metadata.
pub fn compact(
    out: &Path,
    plan: &Plan,
    jobs: &[&ReplicaJob],
    provenance: &serde_json::Value,
) -> Result<Vec<Commit>, IoError> {
    let mut staged: Vec<(&ReplicaJob, StagedReplica)> = Vec::new();
    for j in jobs {
        if let Some(s) = read_staged(out, &j.id) {
            staged.push((j, s));
        }
    }
    staged.sort_by_key(|(j, _)| j.index);
    let mut done = Vec::new();
    for range in chunks(staged.iter().map(|(_, s)| {
        s.tables
            .iter()
            .map(|(t, f)| (t.clone(), f.rows))
            .collect::<BTreeMap<_, _>>()
    })) {
        done.push(compact_one(out, plan, &staged[range], provenance)?);
    }
    Ok(done)
}

/// Consecutive ranges of replicas (given by their rows per table) up to the row budget.
pub(super) fn chunks(
    rows: impl Iterator<Item = BTreeMap<String, u64>>,
) -> Vec<std::ops::Range<usize>> {
    let rows: Vec<_> = rows.collect();
    let mut out = Vec::new();
    let mut start = 0;
    while start < rows.len() {
        let mut end = start;
        let mut sum: BTreeMap<String, u64> = BTreeMap::new();
        while end < rows.len() {
            let fits = rows[end]
                .iter()
                .all(|(t, n)| sum.get(t).copied().unwrap_or(0) + n <= ROWS_PER_COMMIT as u64);
            if !fits && end > start {
                break;
            }
            for (t, n) in &rows[end] {
                *sum.entry(t.clone()).or_default() += n;
            }
            end += 1;
        }
        out.push(start..end);
        start = end;
    }
    out
}

pub(super) fn commit_of(
    stem: String,
    plan_hash: &str,
    merge: Option<MergePart>,
    reps: Vec<CommitReplica>,
) -> Commit {
    let mut files: BTreeMap<String, CommitFile> = BTreeMap::new();
    for r in &reps {
        for (t, n) in &r.rows {
            files
                .entry(t.clone())
                .or_insert_with(|| CommitFile {
                    file: part_name(&stem),
                    rows: 0,
                    bytes: 0,
                    schema: None,
                })
                .rows += n;
        }
    }
    Commit {
        stem,
        plan_hash: plan_hash.to_string(),
        merge,
        files,
        replicas: reps,
        unknown: BTreeSet::new(),
    }
}

pub(super) fn compact_one(
    out: &Path,
    plan: &Plan,
    staged: &[(&ReplicaJob, StagedReplica)],
    provenance: &serde_json::Value,
) -> Result<Commit, IoError> {
    let ids: Vec<&str> = staged.iter().map(|(j, _)| j.id.as_str()).collect();
    let stem = stem_for(staged[0].0.index, &ids, "");
    if record_path(out, &stem).exists() {
        return Err(IoError::Format {
            path: record_path(out, &stem),
            message: "a commit of these replicas exists already; `softgrain compact` finishes it"
                .into(),
        });
    }
    let reps: Vec<CommitReplica> = staged
        .iter()
        .map(|(j, s)| CommitReplica {
            replica_id: j.id.clone(),
            index: j.index,
            status: s.status.clone(),
            stop: s.stop.clone(),
            rows: s.tables.iter().map(|(t, f)| (t.clone(), f.rows)).collect(),
            content: s
                .tables
                .iter()
                .map(|(t, f)| (t.clone(), f.content.clone()))
                .collect(),
        })
        .collect();
    let c = commit_of(stem, &plan.hash, None, reps);
    let mut rows_of = |k: usize, t: &str| -> Result<Option<RecordBatch>, IoError> {
        let (j, s) = &staged[k];
        match s.tables.get(t) {
            Some(f) => Ok(Some(read_staged_table(out, j, &plan.name, f)?)),
            None => Ok(None),
        }
    };
    let c = match write_pending(out, c, provenance, &mut rows_of, false) {
        Ok(c) => c,
        Err(e) => {
            let _ = fs::remove_dir_all(pending_dir(out, &stem_for(staged[0].0.index, &ids, "")));
            return Err(e);
        }
    };
    if let Err(e) = write_record(out, &c) {
        let _ = fs::remove_dir_all(pending_dir(out, &c.stem));
        return Err(e);
    }
    publish(out, &c)?;
    for (j, _) in staged {
        unstage(out, &j.id);
    }
    Ok(c)
}
