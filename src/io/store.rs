//! The dataset store: how replicas reach disk, stay whole, and become a few large files.
//!
//! ```text
//! <out>/_plan.json                       the expanded plan
//! <out>/_manifest.json                   status of every replica (refreshed during a run)
//! <out>/_schema.json                     the data dictionary with the dataset's provenance
//! <out>/_locks/<writer>.lock             one per running writer (a shard of a run)
//! <out>/_staging/<replica_id>/           a finished replica: one file per table + done.json
//! <out>/_commits/<stem>.json             what a compacted file set holds, with checksums
//! <out>/data/<table>/part-<stem>.parquet the compacted tables readers open
//! ```
//!
//! **Staging.** A finished replica writes each of its tables to `_staging/<id>/` (temporary
//! name, then rename), then `done.json` with each file's size, SHA-256 and a content hash of
//! its rows: `done.json` marks the replica finished. Staged files are not synced: a killed
//! process loses nothing the kernel holds, and a power loss shows up as a checksum mismatch,
//! which makes the replica pending again. Readers never look at `_staging`.
//!
//! **Compaction.** When a writer finishes (and every [`COMPACT_EVERY`] staged replicas), it
//! merges the replicas it staged, in plan order, into one file per table (large row groups,
//! zstd): each file is written under a temporary name and synced; then the commit record
//! `_commits/<stem>.json` (the commit point: synced, renamed); then the files are renamed into
//! `data/<table>/`; then the staged copies are deleted. A crash at any point leaves either the
//! staged replicas (compacted again next time) or a commit whose renames the next writer
//! finishes. Data files are removed by renaming them to a hidden name before their commit
//! record goes, so a visible file always has its commit.
//!
//! **Integrity.** A commit records, per replica and table, the row count and a hash of the
//! rows' values ([`content_hash`]); staged replicas record file checksums. [`scan`] with
//! [`Verify::Full`] recomputes them: a replica whose rows were truncated, flipped, lost or
//! copied from another replica is reported damaged, with its file. A writer re-stages the intact
//! replicas of a damaged commit and runs the damaged ones again.
//!
//! **Writers.** Each writer holds a lock file `_locks/shard-<i>-of-<n>.lock` (pid, host, plan
//! hash, heartbeat). A lock whose process is gone (same host) or whose heartbeat is older than
//! [`STALE_AFTER`] (another host) is taken over. Shards of one plan run at the same time; a
//! writer of another plan, or of an overlapping selection, is refused.

use super::schema::{DataTable, own_columns, texts, with_parameters};
use super::{IoError, read};
use crate::sweep::{Plan, ReplicaJob};
use arrow_array::cast::AsArray;
use arrow_array::types::{Float64Type, Int32Type, Int64Type, TimestampMicrosecondType};
use arrow_array::{Array, RecordBatch};
use arrow_schema::DataType;
use parquet::arrow::ArrowWriter;
use parquet::basic::{Compression, ZstdLevel};
use parquet::file::metadata::KeyValue;
use parquet::file::properties::WriterProperties;
use serde::{Deserialize, Serialize};
use sha2::{Digest, Sha256};
use std::collections::{BTreeMap, BTreeSet};
use std::fs::{self, File, OpenOptions};
use std::io::Write;
use std::path::{Path, PathBuf};
use std::time::{Duration, SystemTime};

/// Staged replicas a writer accumulates before it compacts them.
pub const COMPACT_EVERY: usize = 4096;

/// Rows of the largest table above which a commit is closed and the next one started (bounds
/// the memory of readers, which read one commit's file at a time).
pub const ROWS_PER_COMMIT: usize = 1 << 22;

/// Rows per row group of a compacted file.
const ROW_GROUP_ROWS: usize = 1 << 17;

/// A lock or temporary file from another host is stale after this long without a heartbeat.
pub const STALE_AFTER: Duration = Duration::from_secs(600);

/// How often a writer refreshes its lock's heartbeat and the manifest.
pub const HEARTBEAT: Duration = Duration::from_secs(30);

fn werr(p: &Path) -> impl FnOnce(std::io::Error) -> IoError + '_ {
    move |source| IoError::Write {
        path: p.to_path_buf(),
        source,
    }
}

fn rerr(p: &Path) -> impl FnOnce(std::io::Error) -> IoError + '_ {
    move |source| IoError::Read {
        path: p.to_path_buf(),
        source,
    }
}

/// This machine's name (for lock files).
pub fn host() -> String {
    fs::read_to_string("/proc/sys/kernel/hostname")
        .ok()
        .or_else(|| std::env::var("HOSTNAME").ok())
        .map(|h| h.trim().to_string())
        .filter(|h| !h.is_empty())
        .unwrap_or_else(|| "unknown-host".into())
}

/// Whether process `pid` runs on this machine (`None`: cannot tell here).
pub(crate) fn pid_alive(pid: u32) -> Option<bool> {
    Path::new("/proc/self")
        .exists()
        .then(|| Path::new(&format!("/proc/{pid}")).exists())
}

/// A temporary name beside `path` that nobody can guess or plant in advance:
/// `.<name>.<host>.<pid>.<random>.tmp`.
pub(crate) fn tmp_path(path: &Path) -> PathBuf {
    let dir = path.parent().unwrap_or(Path::new("."));
    let name = path.file_name().and_then(|n| n.to_str()).unwrap_or("file");
    let r = getrandom::u64().unwrap_or_else(|_| {
        // no entropy source: time and address still make clashes implausible
        let t = SystemTime::now()
            .duration_since(SystemTime::UNIX_EPOCH)
            .map(|d| d.as_nanos() as u64)
            .unwrap_or(0);
        t ^ (&t as *const u64 as u64)
    });
    dir.join(format!(
        ".{name}.{}.{}.{r:016x}.tmp",
        host(),
        std::process::id()
    ))
}

/// Writes `bytes` to `path` through a new temporary file (created exclusively: an existing file
/// or a planted symbolic link makes it fail, never followed), then renames it into place.
/// `durable`: sync the file and the directory too.
pub fn write_file(path: &Path, bytes: &[u8], durable: bool) -> Result<(), IoError> {
    let tmp = tmp_path(path);
    let res = (|| {
        let mut f = OpenOptions::new()
            .write(true)
            .create_new(true)
            .open(&tmp)
            .map_err(werr(&tmp))?;
        f.write_all(bytes).map_err(werr(&tmp))?;
        if durable {
            f.sync_all().map_err(werr(&tmp))?;
        }
        drop(f);
        fs::rename(&tmp, path).map_err(werr(path))?;
        if durable {
            sync_dir(path);
        }
        Ok(())
    })();
    if res.is_err() {
        let _ = fs::remove_file(&tmp);
    }
    res
}

/// Makes a rename in `path`'s directory durable (not every filesystem can sync a directory).
pub(crate) fn sync_dir(path: &Path) {
    if let Some(d) = path.parent().and_then(|d| File::open(d).ok()) {
        let _ = d.sync_all();
    }
}

/// Removes the temporary files (`.*.tmp`) in `dir` that no live writer owns: those of a process
/// of this host that is gone, and those of other hosts older than [`STALE_AFTER`]. Returns how
/// many it removed.
pub fn clean_temps(dir: &Path) -> usize {
    let Ok(rd) = fs::read_dir(dir) else {
        return 0;
    };
    let me = host();
    let mut n = 0;
    for e in rd.filter_map(Result::ok) {
        let name = e.file_name().to_string_lossy().to_string();
        if !(name.starts_with('.') && name.ends_with(".tmp")) {
            continue;
        }
        // .<name>.<host>.<pid>.<random>.tmp
        let parts: Vec<&str> = name.rsplitn(4, '.').collect();
        let stale = match (
            parts.get(2).and_then(|p| p.parse::<u32>().ok()),
            parts.get(3),
        ) {
            (Some(pid), Some(rest)) if rest.ends_with(&format!(".{me}")) => {
                pid != std::process::id() && pid_alive(pid) != Some(true)
            }
            _ => e
                .metadata()
                .and_then(|m| m.modified())
                .ok()
                .and_then(|t| t.elapsed().ok())
                .is_none_or(|age| age > STALE_AFTER),
        };
        if stale && fs::remove_file(e.path()).is_ok() {
            n += 1;
        }
    }
    n
}

/// Hex SHA-256 of bytes.
fn sha256(bytes: &[u8]) -> String {
    Sha256::digest(bytes)
        .iter()
        .map(|b| format!("{b:02x}"))
        .collect()
}

/// A hash of the values of rows `range` of a batch: every column's name, then every value in
/// a canonical form (integers and floats by their bits, text by its bytes, categoricals by their
/// text, nulls marked), so that it does not depend on the file's encoding. Timing columns are
/// included: a flipped byte anywhere is found.
pub fn content_hash(b: &RecordBatch, range: std::ops::Range<usize>) -> String {
    let mut h = Sha256::new();
    for (f, c) in b.schema().fields().iter().zip(b.columns()) {
        h.update(f.name().as_bytes());
        h.update([0u8]);
        let c = c.slice(range.start, range.len());
        let null = |h: &mut Sha256, i: usize| {
            let is_null = c.is_null(i);
            h.update([u8::from(is_null)]);
            is_null
        };
        match c.data_type() {
            DataType::Int32 => {
                let a = c.as_primitive::<Int32Type>();
                for i in 0..a.len() {
                    if !null(&mut h, i) {
                        h.update(a.value(i).to_le_bytes());
                    }
                }
            }
            DataType::Int64 => {
                let a = c.as_primitive::<Int64Type>();
                for i in 0..a.len() {
                    if !null(&mut h, i) {
                        h.update(a.value(i).to_le_bytes());
                    }
                }
            }
            DataType::Float64 => {
                let a = c.as_primitive::<Float64Type>();
                for i in 0..a.len() {
                    if !null(&mut h, i) {
                        h.update(a.value(i).to_bits().to_le_bytes());
                    }
                }
            }
            DataType::Timestamp(_, _) => {
                let a = c.as_primitive::<TimestampMicrosecondType>();
                for i in 0..a.len() {
                    if !null(&mut h, i) {
                        h.update(a.value(i).to_le_bytes());
                    }
                }
            }
            DataType::Boolean => {
                let a = c.as_boolean();
                for i in 0..a.len() {
                    if !null(&mut h, i) {
                        h.update([u8::from(a.value(i))]);
                    }
                }
            }
            DataType::Utf8 => {
                let a = c.as_string::<i32>();
                for i in 0..a.len() {
                    if !null(&mut h, i) {
                        let v = a.value(i);
                        h.update((v.len() as u64).to_le_bytes());
                        h.update(v.as_bytes());
                    }
                }
            }
            DataType::Dictionary(k, v) if **k == DataType::Int32 && **v == DataType::Utf8 => {
                let d = c.as_dictionary::<Int32Type>();
                let values = d.values().as_string::<i32>();
                for i in 0..d.len() {
                    if !null(&mut h, i) {
                        let v = values.value(d.keys().value(i) as usize);
                        h.update((v.len() as u64).to_le_bytes());
                        h.update(v.as_bytes());
                    }
                }
            }
            DataType::List(f) if f.data_type() == &DataType::Float64 => {
                let a = c.as_list::<i32>();
                for i in 0..a.len() {
                    if !null(&mut h, i) {
                        let v = a.value(i);
                        let v = v.as_primitive::<Float64Type>();
                        h.update((v.len() as u64).to_le_bytes());
                        for x in v.iter() {
                            match x {
                                None => h.update([0u8]),
                                Some(x) => {
                                    h.update([1u8]);
                                    h.update(x.to_bits().to_le_bytes());
                                }
                            }
                        }
                    }
                }
            }
            other => h.update(format!("unhashed type {other}").as_bytes()),
        }
    }
    h.finalize()
        .iter()
        .take(16)
        .map(|b| format!("{b:02x}"))
        .collect()
}

/// One staged table of a replica: an Arrow IPC file at `offset` in the replica's data file.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct StagedFile {
    /// Rows.
    pub rows: u64,
    /// Where its bytes start in the data file.
    pub offset: u64,
    /// Bytes.
    pub bytes: u64,
    /// SHA-256 of the file.
    pub sha256: String,
    /// [`content_hash`] of its rows.
    pub content: String,
}

/// `done.json` of a staged replica: what it wrote and how it ended.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct StagedReplica {
    /// Replica id.
    pub replica_id: String,
    /// Plan index.
    pub index: usize,
    /// `done` or `failed`.
    pub status: String,
    /// Stop reason.
    pub stop: String,
    /// Its tables by name.
    pub tables: BTreeMap<String, StagedFile>,
}

fn staging_root(out: &Path) -> PathBuf {
    out.join("_staging")
}

/// The data file of a staged replica: the Arrow IPC files of its tables, one after another.
fn staged_data(out: &Path, id: &str) -> PathBuf {
    staging_root(out).join(format!("{id}.data"))
}

/// The record of a staged replica (written last: it marks the replica finished).
fn staged_done(out: &Path, id: &str) -> PathBuf {
    staging_root(out).join(format!("{id}.done.json"))
}

/// Removes a replica's staged files.
pub fn unstage(out: &Path, id: &str) {
    let _ = fs::remove_file(staged_done(out, id));
    let _ = fs::remove_file(staged_data(out, id));
}

/// An Arrow IPC file of one batch.
fn ipc_bytes(b: &RecordBatch, path: &Path) -> Result<Vec<u8>, IoError> {
    let perr = |e: arrow_schema::ArrowError| IoError::Format {
        path: path.to_path_buf(),
        message: format!("arrow ipc: {e}"),
    };
    let mut w = arrow_ipc::writer::FileWriter::try_new(Vec::new(), &b.schema()).map_err(perr)?;
    w.write(b).map_err(perr)?;
    w.finish().map_err(perr)?;
    w.into_inner().map_err(perr)
}

/// The batch of an Arrow IPC file.
/// The batch of the bytes of an Arrow IPC file (`path`: for errors).
fn read_ipc_bytes(bytes: Vec<u8>, path: &Path) -> Result<RecordBatch, IoError> {
    let perr = |e: arrow_schema::ArrowError| IoError::Format {
        path: path.to_path_buf(),
        message: format!("arrow ipc: {e}"),
    };
    let r =
        arrow_ipc::reader::FileReader::try_new(std::io::Cursor::new(bytes), None).map_err(perr)?;
    let schema = r.schema();
    let batches = r.collect::<Result<Vec<_>, _>>().map_err(perr)?;
    arrow_select::concat::concat_batches(&schema, &batches).map_err(perr)
}

/// The bytes of a staged table.
fn staged_bytes(out: &Path, id: &str, f: &StagedFile) -> Result<Vec<u8>, IoError> {
    use std::io::{Read, Seek, SeekFrom};
    let p = staged_data(out, id);
    let mut file = File::open(&p).map_err(rerr(&p))?;
    file.seek(SeekFrom::Start(f.offset)).map_err(rerr(&p))?;
    let mut buf = vec![0u8; f.bytes as usize];
    file.read_exact(&mut buf).map_err(rerr(&p))?;
    Ok(buf)
}

/// A staged table's full batch (identity and parameter columns rebuilt from `job`).
fn read_staged_table(
    out: &Path,
    job: &ReplicaJob,
    sweep: &str,
    f: &StagedFile,
) -> Result<RecordBatch, IoError> {
    let bytes = staged_bytes(out, &job.id, f)?;
    let own = read_ipc_bytes(bytes, &staged_data(out, &job.id))?;
    Ok(with_parameters(job, sweep, &own))
}

/// Stages a finished replica: each table's own columns (`tables`: the table and its full
/// batch), then `done.json` with each file's size and checksum and the content hash of the full
/// rows (what its commit will hold).
pub fn stage(
    out: &Path,
    id: &str,
    index: usize,
    status: &str,
    stop: &str,
    tables: &[(DataTable, RecordBatch)],
) -> Result<(), IoError> {
    let root = staging_root(out);
    fs::create_dir_all(&root).map_err(werr(&root))?;
    let data_path = staged_data(out, id);
    let mut files = BTreeMap::new();
    let mut data = Vec::new();
    for (t, batch) in tables {
        let bytes = ipc_bytes(&own_columns(batch), &data_path)?;
        files.insert(
            t.name().to_string(),
            StagedFile {
                rows: batch.num_rows() as u64,
                offset: data.len() as u64,
                bytes: bytes.len() as u64,
                sha256: sha256(&bytes),
                content: content_hash(batch, 0..batch.num_rows()),
            },
        );
        data.extend_from_slice(&bytes);
    }
    write_file(&data_path, &data, false)?;
    let done = StagedReplica {
        replica_id: id.to_string(),
        index,
        status: status.to_string(),
        stop: stop.to_string(),
        tables: files,
    };
    let json = serde_json::to_vec_pretty(&done).expect("serialises");
    write_file(&staged_done(out, id), &json, false)
}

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

/// Checks the schema of commit file `f` at `p` against its record (files recorded without one
/// pass); the error says what differs.
pub fn check_schema(p: &Path, f: &CommitFile) -> Result<(), String> {
    let Some(want) = &f.schema else {
        return Ok(());
    };
    let schema = read::read_schema(p).map_err(|e| format!("unreadable: {e}"))?;
    if schema_hash(&schema) != *want {
        return Err(
            "its column names, types, units or provenance differ from what was written".into(),
        );
    }
    Ok(())
}

/// SHA-256 of everything a reader gets from a file besides its values: every field's name,
/// type, nullability and metadata, and the schema's metadata (keys sorted).
pub fn schema_hash(s: &arrow_schema::Schema) -> String {
    let mut h = Sha256::new();
    // (metadata iterates in key order)
    let sorted = |m: &arrow_schema::Metadata| {
        m.iter()
            .map(|(k, v)| format!("{k:?}={v:?};"))
            .collect::<String>()
    };
    for f in s.fields() {
        h.update(
            format!(
                "{:?}|{:?}|{}|{}\n",
                f.name(),
                f.data_type(),
                f.is_nullable(),
                sorted(f.metadata())
            )
            .as_bytes(),
        );
    }
    h.update(sorted(s.metadata()).as_bytes());
    h.finalize().iter().map(|b| format!("{b:02x}")).collect()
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

/// A commit record: a set of compacted files and the replicas they hold.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct Commit {
    /// Name stem of its files.
    pub stem: String,
    /// Plan hash when it was written.
    pub plan_hash: String,
    /// Its files by table.
    pub files: BTreeMap<String, CommitFile>,
    /// Its replicas, in plan order.
    pub replicas: Vec<CommitReplica>,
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
}

fn commits_dir(out: &Path) -> PathBuf {
    out.join("_commits")
}

fn data_file(out: &Path, table: &str, file: &str) -> PathBuf {
    out.join("data").join(table).join(file)
}

/// Every commit record of `out`, sorted by stem.
pub fn commits(out: &Path) -> Result<Vec<Commit>, IoError> {
    let dir = commits_dir(out);
    let mut v = Vec::new();
    let Ok(rd) = fs::read_dir(&dir) else {
        return Ok(v);
    };
    let mut names: Vec<PathBuf> = rd
        .filter_map(Result::ok)
        .map(|e| e.path())
        .filter(|p| {
            p.extension().is_some_and(|e| e == "json")
                && !p
                    .file_name()
                    .is_some_and(|n| n.to_string_lossy().starts_with('.'))
        })
        .collect();
    names.sort();
    for p in names {
        let text = fs::read_to_string(&p).map_err(rerr(&p))?;
        let c: Commit = serde_json::from_str(&text).map_err(|e| IoError::Format {
            path: p.clone(),
            message: format!("damaged commit record: {e}"),
        })?;
        v.push(c);
    }
    Ok(v)
}

fn zstd_props(provenance: &str, sorted_rows: usize) -> WriterProperties {
    WriterProperties::builder()
        .set_compression(Compression::ZSTD(
            ZstdLevel::try_new(1).expect("valid level"),
        ))
        .set_max_row_group_row_count(Some(sorted_rows.clamp(1, ROW_GROUP_ROWS)))
        .set_key_value_metadata(Some(vec![KeyValue::new(
            "softgrain.provenance".to_string(),
            provenance.to_string(),
        )]))
        .set_created_by(format!("softgrain {}", env!("CARGO_PKG_VERSION")))
        .build()
}

/// Compacts the staged replicas `jobs` (finished, verified, in plan order) into commits of at
/// most [`ROWS_PER_COMMIT`] rows per table; returns the commits written. `provenance` goes into
/// every file's metadata.
pub fn compact(
    out: &Path,
    plan: &Plan,
    jobs: &[&ReplicaJob],
    provenance: &serde_json::Value,
) -> Result<Vec<Commit>, IoError> {
    let mut staged: Vec<(&ReplicaJob, StagedReplica)> = Vec::new();
    for j in jobs {
        if let Some(s) = read_staged(out, &j.id)? {
            staged.push((j, s));
        }
    }
    staged.sort_by_key(|(j, _)| j.index);
    let mut done = Vec::new();
    let mut start = 0;
    while start < staged.len() {
        // replicas up to the row budget of the largest table
        let mut end = start;
        let mut rows: BTreeMap<String, u64> = BTreeMap::new();
        while end < staged.len() {
            let fits =
                staged[end].1.tables.iter().all(|(t, f)| {
                    rows.get(t).copied().unwrap_or(0) + f.rows <= ROWS_PER_COMMIT as u64
                });
            if !fits && end > start {
                break;
            }
            for (t, f) in &staged[end].1.tables {
                *rows.entry(t.clone()).or_default() += f.rows;
            }
            end += 1;
        }
        done.push(compact_one(out, plan, &staged[start..end], provenance)?);
        start = end;
    }
    Ok(done)
}

fn read_staged(out: &Path, id: &str) -> Result<Option<StagedReplica>, IoError> {
    let p = staged_done(out, id);
    let Ok(text) = fs::read_to_string(&p) else {
        return Ok(None);
    };
    Ok(serde_json::from_str(&text).ok())
}

fn compact_one(
    out: &Path,
    plan: &Plan,
    staged: &[(&ReplicaJob, StagedReplica)],
    provenance: &serde_json::Value,
) -> Result<Commit, IoError> {
    let ids: Vec<&str> = staged.iter().map(|(j, _)| j.id.as_str()).collect();
    let stem = format!(
        "{:06}-{}",
        staged[0].0.index,
        &sha256(ids.join(",").as_bytes())[..12]
    );
    let tables: BTreeSet<String> = staged
        .iter()
        .flat_map(|(_, s)| s.tables.keys().cloned())
        .collect();
    let mut files = BTreeMap::new();
    let mut tmps = Vec::new();
    for t in &tables {
        let file = format!("part-{stem}.parquet");
        let dest = data_file(out, t, &file);
        let dir = dest.parent().expect("under data/").to_path_buf();
        fs::create_dir_all(&dir).map_err(werr(&dir))?;
        let tmp = tmp_path(&dest);
        let rows: u64 = staged
            .iter()
            .filter_map(|(_, s)| s.tables.get(t))
            .map(|f| f.rows)
            .sum();
        let mut prov = provenance.clone();
        prov["table"] = serde_json::json!(t);
        prov["commit"] = serde_json::json!(stem);
        prov["replicas"] = serde_json::json!(staged.len());
        let res = (|| {
            let f = OpenOptions::new()
                .write(true)
                .create_new(true)
                .open(&tmp)
                .map_err(werr(&tmp))?;
            let perr = |e: parquet::errors::ParquetError| IoError::Parquet {
                path: tmp.clone(),
                message: e.to_string(),
            };
            let mut w: Option<ArrowWriter<File>> = None;
            let mut f = Some(f);
            for (j, s) in staged {
                if !s.tables.contains_key(t) {
                    continue;
                }
                // the staged bytes are what was written (their checksum), so the rows hash to
                // what done.json records, which the commit takes over
                let src = staged_data(out, &j.id);
                let bytes = staged_bytes(out, &j.id, &s.tables[t])?;
                if sha256(&bytes) != s.tables[t].sha256 {
                    return Err(IoError::Format {
                        path: src,
                        message: format!(
                            "replica {}: its staged file differs from what was written; `softgrain run` redoes it",
                            j.id
                        ),
                    });
                }
                let b = with_parameters(j, &plan.name, &read_ipc_bytes(bytes, &src)?);
                if w.is_none() {
                    let props = zstd_props(&prov.to_string(), rows as usize);
                    w = Some(
                        ArrowWriter::try_new(f.take().expect("once"), b.schema(), Some(props))
                            .map_err(perr)?,
                    );
                }
                w.as_mut().expect("created").write(&b).map_err(perr)?;
            }
            let file = w
                .expect("a table has a replica")
                .into_inner()
                .map_err(perr)?;
            file.sync_all().map_err(werr(&tmp))?;
            let bytes = file.metadata().map_err(rerr(&tmp))?.len();
            Ok(bytes)
        })();
        let res = res.and_then(|bytes| {
            let schema = read::read_schema(&tmp)?;
            Ok((bytes, schema_hash(&schema)))
        });
        let (bytes, schema) = match res {
            Ok(b) => b,
            Err(e) => {
                let _ = fs::remove_file(&tmp);
                for (t, _) in &tmps {
                    let _ = fs::remove_file(t);
                }
                return Err(e);
            }
        };
        files.insert(
            t.clone(),
            CommitFile {
                file,
                rows,
                bytes,
                schema: Some(schema),
            },
        );
        tmps.push((tmp, dest));
    }
    let commit = Commit {
        stem: stem.clone(),
        plan_hash: plan.hash.clone(),
        files,
        replicas: staged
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
            .collect(),
    };
    let cdir = commits_dir(out);
    fs::create_dir_all(&cdir).map_err(werr(&cdir))?;
    // the commit point
    if let Err(e) = write_file(
        &cdir.join(format!("{stem}.json")),
        &serde_json::to_vec_pretty(&commit).expect("serialises"),
        true,
    ) {
        for (t, _) in &tmps {
            let _ = fs::remove_file(t);
        }
        return Err(e);
    }
    for (tmp, dest) in &tmps {
        fs::rename(tmp, dest).map_err(werr(dest))?;
        sync_dir(dest);
    }
    for (j, _) in staged {
        unstage(out, &j.id);
    }
    Ok(commit)
}

/// Finishes what a killed writer left: the renames of commits whose record exists; removes
/// staged copies of committed replicas, half-written staging directories of the replicas in
/// `mine` (the selection of the calling writer) and stale temporary files. Returns a note per
/// thing it repaired.
pub fn recover(out: &Path, mine: &BTreeSet<&str>) -> Result<Vec<String>, IoError> {
    let mut notes = Vec::new();
    for dir in temp_dirs(out) {
        let n = clean_temps(&dir);
        if n > 0 {
            notes.push(format!(
                "removed {n} stale temporary files in {}",
                dir.display()
            ));
        }
    }
    let mut committed = BTreeSet::new();
    for c in commits(out)? {
        for (t, f) in &c.files {
            let dest = data_file(out, t, &f.file);
            if dest.exists() {
                continue;
            }
            // the renames did not all happen: finish them from the temporary files
            let dir = dest.parent().expect("under data/");
            let prefix = format!(".{}.", f.file);
            let tmp = fs::read_dir(dir).ok().and_then(|rd| {
                rd.filter_map(Result::ok).map(|e| e.path()).find(|p| {
                    p.file_name()
                        .is_some_and(|n| n.to_string_lossy().starts_with(&prefix))
                })
            });
            if let Some(tmp) = tmp {
                fs::rename(&tmp, &dest).map_err(werr(&dest))?;
                notes.push(format!("finished the commit of {}", dest.display()));
            }
        }
        for r in &c.replicas {
            committed.insert(r.replica_id.clone());
        }
    }
    for id in staged_ids(out) {
        if committed.contains(&id) {
            unstage(out, &id);
        } else if mine.contains(id.as_str()) && !staged_done(out, &id).exists() {
            unstage(out, &id);
            notes.push(format!("removed the unfinished staging of replica {id}"));
        }
    }
    Ok(notes)
}

/// Directories where temporary files of a writer can be.
fn temp_dirs(out: &Path) -> Vec<PathBuf> {
    let mut v = vec![
        out.to_path_buf(),
        commits_dir(out),
        out.join("_locks"),
        staging_root(out),
    ];
    for t in DataTable::ALL {
        v.push(out.join("data").join(t.name()));
    }
    v
}

/// The replica ids with staged files (finished or not), sorted.
fn staged_ids(out: &Path) -> Vec<String> {
    let Ok(rd) = fs::read_dir(staging_root(out)) else {
        return Vec::new();
    };
    let mut ids: Vec<String> = rd
        .filter_map(Result::ok)
        .filter_map(|e| {
            let n = e.file_name().to_string_lossy().to_string();
            if n.starts_with('.') {
                return None;
            }
            n.strip_suffix(".done.json")
                .or_else(|| n.strip_suffix(".data"))
                .map(str::to_string)
        })
        .collect();
    ids.sort();
    ids.dedup();
    ids
}

/// How thoroughly [`scan`] checks.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Verify {
    /// Files present with the recorded sizes.
    Quick,
    /// Also every checksum and content hash (reads every file).
    Full,
}

/// Where a replica is.
#[derive(Clone, Debug, PartialEq)]
pub enum ReplicaState {
    /// Not written.
    Pending,
    /// Finished, in `_staging`.
    Staged {
        /// `done` or `failed`.
        status: String,
        /// Stop reason.
        stop: String,
    },
    /// In compacted files.
    Committed {
        /// Its commit's stem.
        stem: String,
        /// `done` or `failed`.
        status: String,
        /// Stop reason.
        stop: String,
    },
    /// Written, but its files do not hold what was recorded.
    Damaged {
        /// The file.
        file: PathBuf,
        /// What is wrong.
        reason: String,
    },
}

impl ReplicaState {
    /// Finished (staged or committed) with this status.
    pub fn status(&self) -> Option<&str> {
        match self {
            ReplicaState::Staged { status, .. } | ReplicaState::Committed { status, .. } => {
                Some(status)
            }
            _ => None,
        }
    }
    /// Finished (staged or committed) with this stop reason.
    pub fn stop(&self) -> Option<&str> {
        match self {
            ReplicaState::Staged { stop, .. } | ReplicaState::Committed { stop, .. } => Some(stop),
            _ => None,
        }
    }
}

/// What the store holds.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct StoreState {
    /// The state of every replica of the plan, by id.
    pub replicas: BTreeMap<String, ReplicaState>,
    /// The commits, by stem.
    pub commits: BTreeMap<String, Commit>,
    /// Commits with a damaged replica (their intact replicas can be re-staged).
    pub damaged_commits: BTreeSet<String>,
    /// Replicas in the store that the plan does not have.
    pub orphans: usize,
    /// Files under `data/` that no commit lists (not written by this store, or of an older
    /// layout).
    pub foreign: Vec<PathBuf>,
    /// Temporary files of interrupted or running writes.
    pub temporaries: usize,
}

/// Reads the state of every replica of `plan` in `out` (never modifies anything).
pub fn scan(out: &Path, plan: &Plan, verify: Verify) -> Result<StoreState, IoError> {
    let mut st = StoreState::default();
    let wanted: BTreeSet<&str> = plan.replicas.iter().map(|j| j.id.as_str()).collect();
    let mut listed: BTreeSet<PathBuf> = BTreeSet::new();
    for c in commits(out)? {
        let mut bad: BTreeMap<String, (PathBuf, String)> = BTreeMap::new();
        for (t, f) in &c.files {
            let p = data_file(out, t, &f.file);
            listed.insert(p.clone());
            let problem = match fs::metadata(&p) {
                Err(_) => Some("missing".to_string()),
                Ok(m) if m.len() != f.bytes => {
                    Some(format!("{} bytes, {} recorded", m.len(), f.bytes))
                }
                Ok(_) if verify == Verify::Full => verify_commit_file(&p, &c, t).err(),
                Ok(_) => None,
            };
            match problem {
                // a file-level fault damages every replica with rows in it
                Some(reason) if !reason.starts_with("replica ") => {
                    for r in &c.replicas {
                        if r.rows.get(t).copied().unwrap_or(0) > 0 || f.rows == 0 {
                            bad.entry(r.replica_id.clone())
                                .or_insert((p.clone(), reason.clone()));
                        }
                    }
                }
                Some(reason) => {
                    // "replica <id>: ..."
                    let id = reason["replica ".len()..]
                        .split(':')
                        .next()
                        .unwrap_or("")
                        .to_string();
                    bad.entry(id).or_insert((p.clone(), reason));
                }
                None => {}
            }
        }
        if !bad.is_empty() {
            st.damaged_commits.insert(c.stem.clone());
        }
        for r in &c.replicas {
            if !wanted.contains(r.replica_id.as_str()) {
                st.orphans += 1;
                continue;
            }
            let s = match bad.get(&r.replica_id) {
                Some((file, reason)) => ReplicaState::Damaged {
                    file: file.clone(),
                    reason: reason.clone(),
                },
                None => ReplicaState::Committed {
                    stem: c.stem.clone(),
                    status: r.status.clone(),
                    stop: r.stop.clone(),
                },
            };
            st.replicas.insert(r.replica_id.clone(), s);
        }
        st.commits.insert(c.stem.clone(), c);
    }
    for id in staged_ids(out) {
        if st
            .replicas
            .get(&id)
            .is_some_and(|s| matches!(s, ReplicaState::Committed { .. }))
        {
            continue;
        }
        if !wanted.contains(id.as_str()) {
            st.orphans += 1;
            continue;
        }
        if let Some(s) = verify_staged(out, &id, verify) {
            st.replicas.insert(id, s);
        }
    }
    for t in DataTable::ALL {
        let dir = out.join("data").join(t.name());
        if let Ok(rd) = fs::read_dir(&dir) {
            for e in rd.filter_map(Result::ok) {
                let name = e.file_name().to_string_lossy().to_string();
                if name.ends_with(".tmp") {
                    st.temporaries += 1;
                } else if !name.starts_with('.')
                    && !name.starts_with('_')
                    && !listed.contains(&e.path())
                {
                    st.foreign.push(e.path());
                }
            }
        }
    }
    if let Ok(rd) = fs::read_dir(staging_root(out)) {
        st.temporaries += rd
            .filter_map(Result::ok)
            .filter(|f| f.file_name().to_string_lossy().ends_with(".tmp"))
            .count();
    }
    for j in &plan.replicas {
        st.replicas
            .entry(j.id.clone())
            .or_insert(ReplicaState::Pending);
    }
    Ok(st)
}

/// The state of a staged replica (`None`: staged data without its record, i.e. in flight or
/// killed).
fn verify_staged(out: &Path, id: &str, verify: Verify) -> Option<ReplicaState> {
    let done_path = staged_done(out, id);
    let text = fs::read_to_string(&done_path).ok()?;
    let damaged = |file: PathBuf, reason: String| Some(ReplicaState::Damaged { file, reason });
    let Ok(done) = serde_json::from_str::<StagedReplica>(&text) else {
        return damaged(done_path, "unreadable record".into());
    };
    if done.replica_id != id {
        return damaged(done_path, format!("records replica {}", done.replica_id));
    }
    let data = staged_data(out, id);
    let want: u64 = done.tables.values().map(|f| f.bytes).sum();
    match fs::metadata(&data) {
        Err(_) => return damaged(data, "missing".into()),
        Ok(m) if m.len() != want => {
            return damaged(data, format!("{} bytes, {want} recorded", m.len()));
        }
        Ok(_) => {}
    }
    if verify == Verify::Full {
        for f in done.tables.values() {
            match staged_bytes(out, id, f) {
                Ok(b) if sha256(&b) == f.sha256 => {}
                _ => return damaged(data, "checksum mismatch".into()),
            }
        }
    }
    Some(ReplicaState::Staged {
        status: done.status,
        stop: done.stop,
    })
}

/// Decodes one compacted file and checks every replica's rows against its commit: row counts,
/// the replica id of every row, the content hash.
fn verify_commit_file(p: &Path, c: &Commit, table: &str) -> Result<(), String> {
    let b = read::read_table(p).map_err(|e| format!("unreadable: {e}"))?;
    if let Some(f) = c.files.get(table) {
        check_schema(p, f)?;
    }
    let total: u64 = c
        .replicas
        .iter()
        .map(|r| r.rows.get(table).copied().unwrap_or(0))
        .sum();
    if b.num_rows() as u64 != total {
        return Err(format!("{} rows, {total} recorded", b.num_rows()));
    }
    let ids = b
        .column_by_name("replica_id")
        .and_then(|c| texts(c.as_ref()))
        .ok_or("no replica_id column")?;
    for (k, r) in c.replicas.iter().enumerate() {
        let Some(want) = r.content.get(table) else {
            continue; // this replica did not write the table: it has no rows in it
        };
        let range = c.range(k, table);
        if ids[range.clone()].iter().any(|i| *i != r.replica_id) {
            return Err(format!("replica {}: rows of another replica", r.replica_id));
        }
        if content_hash(&b, range) != *want {
            return Err(format!(
                "replica {}: rows differ from what was written",
                r.replica_id
            ));
        }
    }
    Ok(())
}

/// The rows of one replica's `table`, from its staged file or its commit (`None`: the replica
/// did not write that table).
pub fn read_replica_batch(
    out: &Path,
    state: &StoreState,
    job: &ReplicaJob,
    sweep: &str,
    table: DataTable,
) -> Result<Option<RecordBatch>, IoError> {
    match state.replicas.get(&job.id) {
        Some(ReplicaState::Staged { .. }) => {
            match read_staged(out, &job.id)?.and_then(|d| d.tables.get(table.name()).cloned()) {
                Some(f) => Ok(Some(read_staged_table(out, job, sweep, &f)?)),
                None => Ok(None),
            }
        }
        Some(ReplicaState::Committed { stem, .. }) => {
            let c = &state.commits[stem];
            let Some(f) = c.files.get(table.name()) else {
                return Ok(None);
            };
            let k = c
                .replicas
                .iter()
                .position(|r| r.replica_id == job.id)
                .expect("a committed replica is in its commit");
            if !c.replicas[k].rows.contains_key(table.name()) {
                return Ok(None);
            }
            let p = data_file(out, table.name(), &f.file);
            let b = read::read_table(&p)?;
            let r = c.range(k, table.name());
            Ok(Some(b.slice(r.start, r.len())))
        }
        _ => Ok(None),
    }
}

/// Checks a staged replica's decoded batches against its `done.json`; returns the first file
/// whose rows differ.
pub fn check_staged(
    out: &Path,
    id: &str,
    batches: &BTreeMap<DataTable, RecordBatch>,
) -> Option<PathBuf> {
    let done = read_staged(out, id).ok().flatten()?;
    for (t, b) in batches {
        let want = done
            .tables
            .get(t.name())
            .map(|f| f.content.as_str())
            .unwrap_or("");
        if content_hash(b, 0..b.num_rows()) != want {
            return Some(staged_data(out, id));
        }
    }
    None
}

/// Re-stages the intact replicas of a damaged commit (their rows decoded and checked) and
/// removes the commit, so that its damaged replicas are pending again. Returns the replicas
/// re-staged.
pub fn salvage(out: &Path, c: &Commit) -> Result<Vec<String>, IoError> {
    let mut batches: BTreeMap<String, Option<RecordBatch>> = BTreeMap::new();
    for (t, f) in &c.files {
        batches.insert(
            t.clone(),
            read::read_table(&data_file(out, t, &f.file)).ok(),
        );
    }
    let mut saved = Vec::new();
    for (k, r) in c.replicas.iter().enumerate() {
        let mut tables = Vec::new();
        let mut ok = true;
        for t in r.rows.keys() {
            let Some(Some(b)) = batches.get(t) else {
                ok = false;
                break;
            };
            let range = c.range(k, t);
            if range.end > b.num_rows()
                || content_hash(b, range.clone()).as_str()
                    != r.content.get(t).map(String::as_str).unwrap_or("")
            {
                ok = false;
                break;
            }
            let slice = b.slice(range.start, range.len());
            let table = DataTable::ALL
                .into_iter()
                .find(|d| d.name() == t)
                .ok_or_else(|| IoError::Format {
                    path: commits_dir(out),
                    message: format!("unknown table {t}"),
                })?;
            tables.push((table, slice));
        }
        if ok {
            unstage(out, &r.replica_id);
            stage(out, &r.replica_id, r.index, &r.status, &r.stop, &tables)?;
            saved.push(r.replica_id.clone());
        }
    }
    remove_commit(out, c)?;
    Ok(saved)
}

/// Removes a commit: its data files first (renamed to hidden names, then deleted), then its
/// record, so that no visible file is ever without its commit.
pub fn remove_commit(out: &Path, c: &Commit) -> Result<(), IoError> {
    for (t, f) in &c.files {
        let p = data_file(out, t, &f.file);
        if p.exists() {
            let hidden = tmp_path(&p);
            fs::rename(&p, &hidden).map_err(werr(&p))?;
            sync_dir(&p);
            let _ = fs::remove_file(&hidden);
        }
    }
    let rec = commits_dir(out).join(format!("{}.json", c.stem));
    fs::remove_file(&rec).map_err(werr(&rec))?;
    sync_dir(&rec);
    Ok(())
}

/// A writer's lock on its selection of a dataset.
#[derive(Debug)]
pub struct Lock {
    path: PathBuf,
    info: LockInfo,
}

/// What a lock file says.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct LockInfo {
    /// Which selection: `shard-<i>-of-<n>`, or `compact` (the whole dataset).
    pub writer: String,
    /// Process id.
    pub pid: u32,
    /// Host name.
    pub host: String,
    /// Plan hash of the sweep it writes.
    pub plan_hash: String,
    /// Shard `(i, n)`; `(0, 1)` for the whole plan.
    pub shard: (usize, usize),
    /// When the writer started (seconds since the Unix epoch).
    pub started: u64,
}

/// Why a lock cannot be taken.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum LockError {
    /// Another live writer holds an overlapping selection or writes another plan.
    #[error(
        "{dir}: {what} (pid {pid} on {host}, started {age} s ago); wait for it, or stop it: a lock whose process is gone is taken over"
    )]
    Busy {
        /// Dataset directory.
        dir: String,
        /// What the other writer does.
        what: String,
        /// Its pid.
        pid: u32,
        /// Its host.
        host: String,
        /// Seconds since it started.
        age: u64,
    },
    /// The lock file cannot be written.
    #[error(transparent)]
    Io(#[from] IoError),
}

fn now_secs() -> u64 {
    SystemTime::now()
        .duration_since(SystemTime::UNIX_EPOCH)
        .map(|d| d.as_secs())
        .unwrap_or(0)
}

/// Whether the writer of a lock file is gone.
fn lock_stale(p: &Path, info: &LockInfo) -> bool {
    if info.host == host()
        && let Some(alive) = pid_alive(info.pid)
    {
        return !alive;
    }
    fs::metadata(p)
        .and_then(|m| m.modified())
        .ok()
        .and_then(|t| t.elapsed().ok())
        .is_none_or(|age| age > STALE_AFTER)
}

/// Whether two selections share replicas.
fn overlap(a: (usize, usize), b: (usize, usize)) -> bool {
    if a.1 == b.1 {
        return a.0 == b.0;
    }
    // different shard counts: shards i mod n and j mod m meet unless gcd(n, m) separates them
    let g = gcd(a.1, b.1);
    a.0 % g == b.0 % g
}

fn gcd(a: usize, b: usize) -> usize {
    if b == 0 { a } else { gcd(b, a % b) }
}

impl Lock {
    /// Takes the lock of `shard` of `plan` in `out`, taking over stale locks; refuses when a
    /// live writer holds an overlapping selection or writes another plan.
    pub fn acquire(out: &Path, plan: &Plan, shard: (usize, usize)) -> Result<Lock, LockError> {
        let dir = out.join("_locks");
        fs::create_dir_all(&dir).map_err(|e| IoError::Write {
            path: dir.clone(),
            source: e,
        })?;
        clean_temps(&dir);
        let writer = format!("shard-{}-of-{}", shard.0, shard.1);
        let path = dir.join(format!("{writer}.lock"));
        for e in fs::read_dir(&dir).map_err(|s| IoError::Read {
            path: dir.clone(),
            source: s,
        })? {
            let Ok(e) = e else { continue };
            let p = e.path();
            if p.extension().is_none_or(|x| x != "lock") {
                continue;
            }
            let Some(info) = fs::read_to_string(&p)
                .ok()
                .and_then(|t| serde_json::from_str::<LockInfo>(&t).ok())
            else {
                continue;
            };
            if lock_stale(&p, &info) {
                let _ = fs::remove_file(&p);
                continue;
            }
            let what = if info.plan_hash != plan.hash {
                Some(format!(
                    "another plan (hash {}) is being written into this directory",
                    info.plan_hash
                ))
            } else if info.writer == "compact" || overlap(info.shard, shard) {
                Some(format!("{} is being written", info.writer))
            } else {
                None
            };
            if let Some(what) = what {
                return Err(LockError::Busy {
                    dir: out.display().to_string(),
                    what,
                    pid: info.pid,
                    host: info.host,
                    age: now_secs().saturating_sub(info.started),
                });
            }
        }
        let info = LockInfo {
            writer,
            pid: std::process::id(),
            host: host(),
            plan_hash: plan.hash.clone(),
            shard,
            started: now_secs(),
        };
        // created exclusively: of two writers that got here together, one fails
        let mut f = OpenOptions::new()
            .write(true)
            .create_new(true)
            .open(&path)
            .map_err(|source| match source.kind() {
                std::io::ErrorKind::AlreadyExists => LockError::Busy {
                    dir: out.display().to_string(),
                    what: format!("{} is being written", info.writer),
                    pid: 0,
                    host: "?".into(),
                    age: 0,
                },
                _ => LockError::Io(IoError::Write {
                    path: path.clone(),
                    source,
                }),
            })?;
        f.write_all(&serde_json::to_vec_pretty(&info).expect("serialises"))
            .map_err(|source| IoError::Write {
                path: path.clone(),
                source,
            })?;
        Ok(Lock { path, info })
    }

    /// Refreshes the heartbeat (the lock file's modification time).
    pub fn heartbeat(&self) {
        let _ = write_file(
            &self.path,
            &serde_json::to_vec_pretty(&self.info).expect("serialises"),
            false,
        );
    }
}

impl Drop for Lock {
    fn drop(&mut self) {
        let _ = fs::remove_file(&self.path);
    }
}

/// Live writers of `out` (for `status`).
pub fn live_writers(out: &Path) -> Vec<LockInfo> {
    let dir = out.join("_locks");
    let Ok(rd) = fs::read_dir(&dir) else {
        return Vec::new();
    };
    let mut v: Vec<LockInfo> = rd
        .filter_map(Result::ok)
        .filter_map(|e| {
            let p = e.path();
            let info: LockInfo = serde_json::from_str(&fs::read_to_string(&p).ok()?).ok()?;
            (!lock_stale(&p, &info)).then_some(info)
        })
        .collect();
    v.sort_by(|a, b| a.writer.cmp(&b.writer));
    v
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn shard_selections_overlap_exactly_when_they_share_an_index() {
        for (a, b) in [((0, 2), (1, 2)), ((0, 4), (1, 2)), ((1, 3), (0, 3))] {
            assert!(!overlap(a, b), "{a:?} {b:?}");
        }
        for (a, b) in [
            ((0, 1), (1, 2)),
            ((0, 2), (2, 4)),
            ((1, 2), (1, 2)),
            ((0, 2), (0, 3)),
        ] {
            assert!(overlap(a, b), "{a:?} {b:?}");
        }
        // brute force
        for n in 1..7usize {
            for m in 1..7usize {
                for i in 0..n {
                    for j in 0..m {
                        let shared = (0..420).any(|k| k % n == i && k % m == j);
                        assert_eq!(overlap((i, n), (j, m)), shared, "{i}/{n} {j}/{m}");
                    }
                }
            }
        }
    }

    #[test]
    fn write_file_never_follows_a_planted_link() {
        let d = std::env::temp_dir().join(format!("softgrain-store-{}", std::process::id()));
        let _ = fs::remove_dir_all(&d);
        fs::create_dir_all(&d).unwrap();
        let target = d.join("outside");
        fs::write(&target, b"keep").unwrap();
        let dest = d.join("file");
        #[cfg(unix)]
        std::os::unix::fs::symlink(&target, &dest).unwrap();
        write_file(&dest, b"new", true).unwrap();
        assert_eq!(
            fs::read(&target).unwrap(),
            b"keep",
            "the link's target is untouched"
        );
        assert_eq!(fs::read(&dest).unwrap(), b"new");
        let _ = fs::remove_dir_all(&d);
    }
}
