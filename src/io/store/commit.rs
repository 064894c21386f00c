//! Commits: compacted files, their records, the log readers snapshot, and the three writes that
//! change it (a commit of staged replicas, a merge, the removal of a damaged commit), with the
//! recovery that finishes or undoes each. The order of writes is in the module docs of
//! [`super`].

use super::fsx::{
    clean_temps, ensure_dir, own_temp, rerr, sync_dir, sync_this_dir, tmp_path, valid_id,
    valid_stem, werr, write_file,
};
use super::hash::{content_hash, schema_hash, sha256};
use super::staging::{
    StagedReplica, check_staged_files, read_staged, read_staged_table, repair_staged, stage,
    staged_ids, unstage,
};
use super::{ROW_GROUP_ROWS, ROWS_PER_COMMIT, crash, seal};
use crate::io::schema::DataTable;
use crate::io::{IoError, read};
use crate::sweep::{Plan, ReplicaJob};
use arrow_array::RecordBatch;
use parquet::arrow::ArrowWriter;
use parquet::basic::{Compression, ZstdLevel};
use parquet::file::metadata::KeyValue;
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
    fn names_valid(&self) -> bool {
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

/// What a compacted file carries of its commit (under [`COMMIT_KEY`]): enough to rebuild the
/// record from the files when the record is damaged or missing.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
struct FileCore {
    stem: String,
    plan_hash: String,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    merge: Option<MergePart>,
    /// This file's table.
    table: String,
    /// Rows of every table of the commit.
    tables: BTreeMap<String, u64>,
    replicas: Vec<CoreReplica>,
}

#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
struct CoreReplica {
    id: String,
    index: usize,
    status: String,
    stop: String,
    /// Rows and content hash in this file's table (absent: the replica did not write it).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    rows: Option<(u64, String)>,
}

fn core_of(c: &Commit, table: &str) -> FileCore {
    FileCore {
        stem: c.stem.clone(),
        plan_hash: c.plan_hash.clone(),
        merge: c.merge.clone(),
        table: table.to_string(),
        tables: c.files.iter().map(|(t, f)| (t.clone(), f.rows)).collect(),
        replicas: c
            .replicas
            .iter()
            .map(|r| CoreReplica {
                id: r.replica_id.clone(),
                index: r.index,
                status: r.status.clone(),
                stop: r.stop.clone(),
                rows: r
                    .rows
                    .get(table)
                    .map(|n| (*n, r.content.get(table).cloned().unwrap_or_default())),
            })
            .collect(),
    }
}

pub(crate) fn part_name(stem: &str) -> String {
    format!("part-{stem}.parquet")
}

pub(crate) fn commits_dir(out: &Path) -> PathBuf {
    out.join("_commits")
}

fn record_path(out: &Path, stem: &str) -> PathBuf {
    commits_dir(out).join(format!("{stem}.json"))
}

pub(crate) fn pending_root(out: &Path) -> PathBuf {
    out.join("_pending")
}

fn pending_dir(out: &Path, stem: &str) -> PathBuf {
    pending_root(out).join(stem)
}

fn pending_file(out: &Path, stem: &str, table: &str) -> PathBuf {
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

/// The commit log as a reader snapshots it.
#[derive(Clone, Debug, Default)]
pub struct Log {
    /// The commits whose replicas are live, by stem.
    pub commits: BTreeMap<String, Commit>,
    /// Commits that a complete merge replaces (their files may still be published).
    pub superseded: BTreeMap<String, Commit>,
    /// Parts of merges that were not completed (ignored; recovery removes them).
    pub unfinished: BTreeMap<String, Commit>,
    /// Damaged or missing records: the record and what is wrong; `true` when it was rebuilt
    /// from the commit's data files.
    pub damage: Vec<(PathBuf, String, bool)>,
    /// Stems whose record must be rewritten (rebuilt, or written without a checksum).
    pub rewrite: BTreeSet<String>,
    /// Files in `_commits/` that are not commit records.
    pub foreign: Vec<PathBuf>,
}

fn read_core(p: &Path) -> Result<FileCore, String> {
    let schema = read::read_schema(p).map_err(|e| e.to_string())?;
    let text = schema
        .metadata()
        .get(COMMIT_KEY)
        .ok_or("it carries no commit record")?;
    seal::open_json(text.as_bytes())
}

/// Rebuilds a commit's record from its files' metadata (`None`: no file carries it).
fn rebuild(out: &Path, stem: &str, published_only: bool) -> Option<Commit> {
    let mut cores: BTreeMap<String, (FileCore, PathBuf)> = BTreeMap::new();
    for t in DataTable::ALL {
        let mut places = vec![data_file(out, t.name(), &part_name(stem))];
        if !published_only {
            places.push(pending_file(out, stem, t.name()));
        }
        for p in places {
            if let Ok(c) = read_core(&p)
                && c.stem == stem
                && c.table == t.name()
            {
                cores.insert(t.name().to_string(), (c, p));
                break;
            }
        }
    }
    let (first, _) = cores.values().next()?.clone();
    let ids: Vec<&str> = first.replicas.iter().map(|r| r.id.as_str()).collect();
    let consistent = cores.values().all(|(c, _)| {
        c.plan_hash == first.plan_hash
            && c.merge == first.merge
            && c.tables == first.tables
            && c.replicas
                .iter()
                .map(|r| r.id.as_str())
                .eq(ids.iter().copied())
    });
    if !consistent {
        return None;
    }
    let mut files = BTreeMap::new();
    let mut unknown = BTreeSet::new();
    for (t, rows) in &first.tables {
        let bytes = cores
            .get(t)
            .and_then(|(_, p)| fs::metadata(p).ok())
            .map_or(u64::MAX, |m| m.len());
        if !cores.contains_key(t) {
            unknown.insert(t.clone());
        }
        files.insert(
            t.clone(),
            CommitFile {
                file: part_name(stem),
                rows: *rows,
                bytes,
                schema: None,
            },
        );
    }
    let replicas = first
        .replicas
        .iter()
        .enumerate()
        .map(|(k, r)| {
            let mut rows = BTreeMap::new();
            let mut content = BTreeMap::new();
            for (t, (c, _)) in &cores {
                if let Some((n, h)) = &c.replicas[k].rows {
                    rows.insert(t.clone(), *n);
                    content.insert(t.clone(), h.clone());
                }
            }
            CommitReplica {
                replica_id: r.id.clone(),
                index: r.index,
                status: r.status.clone(),
                stop: r.stop.clone(),
                rows,
                content,
            }
        })
        .collect();
    // a merge part whose files are published belongs to a finished merge: it is a commit of its
    // own (what it superseded is gone)
    let published = cores.values().any(|(_, p)| p.starts_with(out.join("data")));
    let c = Commit {
        stem: stem.to_string(),
        plan_hash: first.plan_hash,
        merge: if published { None } else { first.merge },
        files,
        replicas,
        unknown,
    };
    // a table whose file is lost has no rows to check against: every replica is damaged, which
    // `names_valid`'s row sums cannot see
    (c.names_valid() || !c.unknown.is_empty()).then_some(c)
}

/// Reads the commit log of `out` (never modifies anything): every record checked against its
/// checksum and its names validated, damaged or missing records rebuilt from the data files'
/// own metadata, merges resolved (a merge counts once all its parts are recorded).
pub fn read_log(out: &Path) -> Result<Log, IoError> {
    let mut log = Log::default();
    let mut all: BTreeMap<String, Commit> = BTreeMap::new();
    let dir = commits_dir(out);
    super::fsx::check_dir(&dir)?;
    let mut names: Vec<(String, PathBuf)> = match fs::read_dir(&dir) {
        Ok(rd) => rd
            .filter_map(Result::ok)
            .map(|e| (e.file_name().to_string_lossy().to_string(), e.path()))
            .collect(),
        Err(_) => Vec::new(),
    };
    names.sort();
    for (name, p) in names {
        if own_temp(&name).is_some() {
            continue;
        }
        let Some(stem) = name.strip_suffix(".json").filter(|s| valid_stem(s)) else {
            log.foreign.push(p);
            continue;
        };
        let bytes = fs::read(&p).map_err(rerr(&p))?;
        let parsed = match seal::unseal(&bytes) {
            Ok(b) => {
                serde_json::from_slice::<Commit>(b).map_err(|e| format!("it does not decode ({e})"))
            }
            // a record without a checksum (or whose checksum key was hit) is read as it is,
            // reported and sealed again by the next writer
            Err(seal::SealError::Unsealed) => serde_json::from_slice::<Commit>(&bytes)
                .map_err(|e| format!("{} ({e})", seal::SealError::Unsealed))
                .inspect(|_| {
                    log.rewrite.insert(stem.to_string());
                    log.damage
                        .push((p.clone(), seal::SealError::Unsealed.to_string(), true));
                }),
            Err(e) => Err(e.to_string()),
        };
        let checked = parsed.and_then(|c| {
            if c.stem != stem {
                Err(format!("it names commit {}", c.stem))
            } else if !c.names_valid() {
                Err("it holds names or counts the store never writes".into())
            } else {
                Ok(c)
            }
        });
        match checked {
            Ok(c) => {
                all.insert(stem.to_string(), c);
            }
            Err(why) => {
                log.rewrite.remove(stem);
                match rebuild(out, stem, false) {
                    Some(c) => {
                        log.damage.push((p, why, true));
                        log.rewrite.insert(stem.to_string());
                        all.insert(stem.to_string(), c);
                    }
                    None => log.damage.push((
                        p,
                        format!("{why}; no data file carries it: its replicas are pending"),
                        false,
                    )),
                }
            }
        }
    }
    // published files whose record is gone: a published file was committed
    for t in DataTable::ALL {
        let Ok(rd) = fs::read_dir(data_dir(out, t.name())) else {
            continue;
        };
        for e in rd.filter_map(Result::ok) {
            let name = e.file_name().to_string_lossy().to_string();
            let Some(stem) = name
                .strip_prefix("part-")
                .and_then(|n| n.strip_suffix(".parquet"))
                .filter(|s| valid_stem(s))
            else {
                continue;
            };
            if all.contains_key(stem) || record_path(out, stem).exists() {
                continue;
            }
            if let Some(c) = rebuild(out, stem, true) {
                log.damage
                    .push((record_path(out, stem), "missing".into(), true));
                log.rewrite.insert(stem.to_string());
                all.insert(stem.to_string(), c);
            }
        }
    }
    // merges: complete ones replace what they supersede, incomplete ones count for nothing
    let mut parts: BTreeMap<String, (usize, BTreeSet<usize>)> = BTreeMap::new();
    for c in all.values() {
        if let Some(m) = &c.merge {
            let e = parts
                .entry(m.id.clone())
                .or_insert((m.parts, BTreeSet::new()));
            e.1.insert(m.part);
        }
    }
    // complete: every part recorded, or none of the records it supersedes left (they are removed
    // only after the merge was complete)
    let mut complete: BTreeSet<String> = parts
        .iter()
        .filter(|(_, (n, got))| got.len() == *n && got.iter().all(|p| p < n))
        .map(|(id, _)| id.clone())
        .collect();
    for c in all.values() {
        if let Some(m) = &c.merge
            && m.supersedes.iter().all(|s| !record_path(out, s).exists())
        {
            complete.insert(m.id.clone());
        }
    }
    let mut superseded = BTreeSet::new();
    for c in all.values() {
        if let Some(m) = &c.merge
            && complete.contains(&m.id)
        {
            superseded.extend(m.supersedes.iter().cloned());
        }
    }
    for (stem, c) in all {
        let unfinished = c.merge.as_ref().is_some_and(|m| !complete.contains(&m.id));
        if unfinished {
            log.unfinished.insert(stem, c);
        } else if superseded.contains(&stem) {
            log.superseded.insert(stem, c);
        } else {
            log.commits.insert(stem, c);
        }
    }
    Ok(log)
}

/// Every live commit of `out`, sorted by stem.
pub fn commits(out: &Path) -> Result<Vec<Commit>, IoError> {
    Ok(read_log(out)?.commits.into_values().collect())
}

fn zstd_props(provenance: &str, core: &str, sorted_rows: usize) -> WriterProperties {
    WriterProperties::builder()
        .set_compression(Compression::ZSTD(
            ZstdLevel::try_new(1).expect("valid level"),
        ))
        .set_max_row_group_row_count(Some(sorted_rows.clamp(1, ROW_GROUP_ROWS)))
        .set_key_value_metadata(Some(vec![
            KeyValue::new("softgrain.provenance".to_string(), provenance.to_string()),
            KeyValue::new(COMMIT_KEY.to_string(), core.to_string()),
        ]))
        .set_created_by(format!("softgrain {}", env!("CARGO_PKG_VERSION")))
        .build()
}

/// The rows of replica `k` of a commit being written, in `table` (`None`: it has none there).
type RowsOf<'a> = dyn FnMut(usize, &str) -> Result<Option<RecordBatch>, IoError> + 'a;

/// Writes a commit's files under `_pending/<stem>/` (each synced, then the directory); with
/// `check_rows`, every replica's rows are checked against its recorded content hash on the way
/// (rows decoded from other Parquet files; staged rows come checked by their file checksums);
/// returns the commit with its files' sizes and schema hashes.
fn write_pending(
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
fn write_record(out: &Path, c: &Commit) -> Result<(), IoError> {
    let dir = commits_dir(out);
    ensure_dir(&dir)?;
    // the rename inside is the commit point
    write_file(&record_path(out, &c.stem), &seal::seal_json(c), true)
}

/// Renames a committed file set from `_pending/` into `data/` (what is already there is left);
/// then removes the emptied pending directory.
fn publish(out: &Path, c: &Commit) -> Result<usize, IoError> {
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
fn remove_pending(out: &Path, stem: &str) -> Result<(), IoError> {
    let dir = pending_dir(out, stem);
    if fs::symlink_metadata(&dir).is_ok() {
        fs::remove_dir_all(&dir).map_err(werr(&dir))?;
        sync_this_dir(&pending_root(out));
        crash::point("pending: directory removed");
    }
    Ok(())
}

/// A commit stem for replicas starting at plan index `first`.
fn stem_for(first: usize, ids: &[&str], salt: &str) -> String {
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
fn chunks(rows: impl Iterator<Item = BTreeMap<String, u64>>) -> Vec<std::ops::Range<usize>> {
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

fn commit_of(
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

fn compact_one(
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

/// Rewrites every live commit of `out` (and nothing staged) into as few commits as the row
/// budget allows, replicas in plan order; returns the commits written (0 when there is one
/// commit already). Crash-safe: the merge counts once its last part is recorded; before that
/// the old commits are the data, after it the recovery finishes the switch.
pub fn merge(out: &Path, plan: &Plan, provenance: &serde_json::Value) -> Result<usize, IoError> {
    let log = read_log(out)?;
    let old: Vec<&Commit> = log.commits.values().collect();
    if old.len() <= 1 {
        return Ok(0);
    }
    let supersedes: Vec<String> = old.iter().map(|c| c.stem.clone()).collect();
    let id = sha256(supersedes.join(",").as_bytes())[..12].to_string();
    // every replica of the old commits, in plan order
    let mut reps: Vec<(usize, usize)> = Vec::new(); // (old commit, k)
    let mut seen = BTreeSet::new();
    for (i, c) in old.iter().enumerate() {
        for (k, r) in c.replicas.iter().enumerate() {
            // a replica in two commits (a copied record) is merged once
            if seen.insert(r.replica_id.clone()) {
                reps.push((i, k));
            }
        }
    }
    reps.sort_by_key(|&(i, k)| (old[i].replicas[k].index, old[i].stem.clone()));
    let ranges = chunks(reps.iter().map(|&(i, k)| old[i].replicas[k].rows.clone()));
    // the old files, decoded once per table as the parts need them
    let mut cache: BTreeMap<(usize, String), RecordBatch> = BTreeMap::new();
    let mut written = Vec::new();
    for (part, range) in ranges.iter().enumerate() {
        let mine = &reps[range.clone()];
        let ids: Vec<&str> = mine
            .iter()
            .map(|&(i, k)| old[i].replicas[k].replica_id.as_str())
            .collect();
        let first = old[mine[0].0].replicas[mine[0].1].index;
        let stem = stem_for(first, &ids, &id);
        let c = commit_of(
            stem,
            &plan.hash,
            Some(MergePart {
                id: id.clone(),
                part,
                parts: ranges.len(),
                supersedes: supersedes.clone(),
            }),
            mine.iter()
                .map(|&(i, k)| old[i].replicas[k].clone())
                .collect(),
        );
        if record_path(out, &c.stem).exists() {
            continue; // recorded by an interrupted attempt of the same merge
        }
        let mut rows_of = |k: usize, t: &str| -> Result<Option<RecordBatch>, IoError> {
            let (i, kk) = mine[k];
            if !old[i].replicas[kk].rows.contains_key(t) {
                return Ok(None);
            }
            let key = (i, t.to_string());
            if !cache.contains_key(&key) {
                // one table at a time stays in memory
                cache.retain(|(_, tt), _| tt == t);
                let p = locate(out, old[i], t);
                cache.insert(key.clone(), read::read_table(&p)?);
            }
            let b = &cache[&key];
            let r = old[i].range(kk, t);
            if r.end > b.num_rows() {
                return Err(IoError::Format {
                    path: locate(out, old[i], t),
                    message: "fewer rows than its commit records".into(),
                });
            }
            Ok(Some(b.slice(r.start, r.len())))
        };
        let c = write_pending(out, c, provenance, &mut rows_of, true)?;
        write_record(out, &c)?;
        written.push(c);
    }
    cache.clear();
    finish_merges(out)?;
    Ok(ranges.len())
}

/// Finishes every complete merge: each table directory is switched in one exchange to the
/// merged files (the other files in it kept), the superseded records removed, the pending
/// directories removed. Returns a note per merge finished.
fn finish_merges(out: &Path) -> Result<Vec<String>, IoError> {
    let log = read_log(out)?;
    let mut notes = Vec::new();
    let merged: Vec<&Commit> = log.commits.values().filter(|c| c.merge.is_some()).collect();
    if merged.is_empty() && log.superseded.is_empty() {
        return Ok(notes);
    }
    let old_names: BTreeSet<String> = log.superseded.keys().map(|s| part_name(s)).collect();
    let mut changed = false;
    for t in DataTable::ALL {
        let dir = data_dir(out, t.name());
        let new: Vec<&Commit> = merged
            .iter()
            .copied()
            .filter(|c| c.files.contains_key(t.name()))
            .collect();
        let present: BTreeSet<String> = fs::read_dir(&dir)
            .map(|rd| {
                rd.filter_map(Result::ok)
                    .map(|e| e.file_name().to_string_lossy().to_string())
                    .collect()
            })
            .unwrap_or_default();
        let stale = present.iter().any(|n| old_names.contains(n));
        let missing = new.iter().any(|c| !present.contains(&part_name(&c.stem)));
        if !stale && !missing {
            continue;
        }
        changed = true;
        switch_dir(out, t.name(), &present, &old_names, &new)?;
    }
    for stem in log.superseded.keys() {
        let p = record_path(out, stem);
        if p.exists() {
            fs::remove_file(&p).map_err(werr(&p))?;
            sync_dir(&p);
            crash::point("merge: superseded record removed");
        }
    }
    for c in &merged {
        remove_pending(out, &c.stem)?;
    }
    // the merge is over: its parts become commits of their own
    for c in &merged {
        let mut c = (*c).clone();
        c.merge = None;
        write_record(out, &c)?;
    }
    if changed {
        notes.push(format!(
            "finished a merge of {} commits into {}",
            log.superseded.len(),
            merged.len()
        ));
    }
    Ok(notes)
}

/// Replaces `data/<table>` by a directory of the same files less the superseded ones plus the
/// merged ones (hard links, so nothing is copied), in one exchange of names.
fn switch_dir(
    out: &Path,
    table: &str,
    present: &BTreeSet<String>,
    old_names: &BTreeSet<String>,
    new: &[&Commit],
) -> Result<(), IoError> {
    let dir = data_dir(out, table);
    ensure_dir(&dir)?;
    let next = tmp_path(&dir);
    fs::create_dir(&next).map_err(werr(&next))?;
    for n in present {
        if old_names.contains(n) || own_temp(n).is_some() {
            continue;
        }
        let src = dir.join(n);
        if fs::symlink_metadata(&src).is_ok_and(|m| m.file_type().is_file()) {
            fs::hard_link(&src, next.join(n)).map_err(werr(&next))?;
        }
    }
    for c in new {
        let name = part_name(&c.stem);
        if present.contains(&name) {
            continue;
        }
        let src = pending_file(out, &c.stem, table);
        fs::hard_link(&src, next.join(&name)).map_err(werr(&src))?;
    }
    sync_this_dir(&next);
    crash::point("merge: next directory built");
    use rustix::fs::{CWD, RenameFlags, renameat_with};
    match renameat_with(CWD, &next, CWD, &dir, RenameFlags::EXCHANGE) {
        Ok(()) => {}
        Err(e) if e == rustix::io::Errno::INVAL || e == rustix::io::Errno::NOSYS => {
            // no exchange on this filesystem: readers may briefly find no directory, never a
            // partial one
            let aside = tmp_path(&dir);
            fs::rename(&dir, &aside).map_err(werr(&dir))?;
            fs::rename(&next, &dir).map_err(werr(&dir))?;
            fs::rename(&aside, &next).map_err(werr(&next))?;
        }
        Err(e) => return Err(werr(&dir)(e.into())),
    }
    sync_dir(&dir);
    crash::point("merge: table directory exchanged");
    // the old directory now sits at the temporary name
    fs::remove_dir_all(&next).map_err(werr(&next))?;
    crash::point("merge: old table directory removed");
    Ok(())
}

/// Finishes or undoes what killed writers left, then repairs damaged metadata from its
/// redundant copies. Never deletes a file that a commit record names. `mine`: the replicas of
/// the calling writer's selection; `sole`: no other writer is running (then uncommitted pending
/// directories, of dead writers only, are removed). Returns a note per repair.
pub fn recover(out: &Path, mine: &BTreeSet<&str>, sole: bool) -> Result<Vec<String>, IoError> {
    let mut notes = Vec::new();
    for d in super::layout_dirs(out) {
        super::fsx::check_dir(&d)?;
    }
    let log = read_log(out)?;
    // 1. merges: complete ones finished, incomplete ones undone (their records first)
    notes.extend(finish_merges(out)?);
    for (stem, c) in &log.unfinished {
        let p = record_path(out, stem);
        if p.exists() {
            fs::remove_file(&p).map_err(werr(&p))?;
            sync_dir(&p);
            crash::point("recover: unfinished merge record removed");
        }
        remove_pending(out, &c.stem)?;
        notes.push(format!("undid the unfinished merge part {stem}"));
    }
    let log = read_log(out)?;
    // 2. renames of committed files that did not all happen
    for c in log.commits.values() {
        let n = publish(out, c)?;
        if n > 0 {
            notes.push(format!("finished the commit {} ({n} files)", c.stem));
        }
    }
    // 3. records rebuilt from their files, or written without a checksum, are rewritten
    for stem in &log.rewrite {
        if let Some(c) = log.commits.get(stem).or_else(|| log.superseded.get(stem)) {
            let mut c = c.clone();
            if !c.unknown.is_empty() {
                continue; // lost tables: the commit is salvaged, not rewritten
            }
            let paths: BTreeMap<String, PathBuf> = c
                .files
                .keys()
                .map(|t| (t.clone(), locate(out, &c, t)))
                .collect();
            for (t, f) in c.files.iter_mut() {
                let p = &paths[t];
                if let Ok(s) = read::read_schema(p) {
                    f.schema = Some(schema_hash(&s));
                }
                if let Ok(m) = fs::metadata(p) {
                    f.bytes = m.len();
                }
            }
            write_record(out, &c)?;
            notes.push(format!("rewrote the record of commit {stem}"));
        }
    }
    // 4. pending directories of commits never recorded
    if sole && let Ok(rd) = fs::read_dir(pending_root(out)) {
        for e in rd.filter_map(Result::ok) {
            let name = e.file_name().to_string_lossy().to_string();
            if valid_stem(&name) && !record_path(out, &name).exists() {
                remove_pending(out, &name)?;
                notes.push(format!("removed the uncommitted files of {name}"));
            }
        }
    }
    // 5. the tool's own dead temporaries, in the dataset's own directories only
    for dir in temp_dirs(out) {
        let n = clean_temps(&dir);
        if n > 0 {
            notes.push(format!(
                "removed {n} stale temporary files in {}",
                dir.display()
            ));
        }
    }
    // 6. staged copies of replicas whose commit is whole go; damaged record copies are repaired
    let log = read_log(out)?;
    let mut whole = BTreeSet::new();
    for c in log.commits.values() {
        let intact = c.unknown.is_empty()
            && c.files.iter().all(|(t, f)| {
                fs::metadata(data_file(out, t, &f.file)).is_ok_and(|m| m.len() == f.bytes)
            });
        if intact {
            whole.extend(c.replicas.iter().map(|r| r.replica_id.clone()));
        }
    }
    for id in staged_ids(out) {
        if whole.contains(&id) {
            unstage(out, &id);
        } else if mine.contains(id.as_str()) {
            match super::staging::staged_record(out, &id) {
                Ok((rec, _)) if check_staged_files(out, &rec, false).is_err() => {
                    unstage(out, &id);
                    notes.push(format!("removed the unfinished staging of replica {id}"));
                }
                Ok(_) => notes.extend(repair_staged(out, &id)?),
                Err(_) if !super::staging::staged_data(out, &id).exists() => {
                    unstage(out, &id);
                    notes.push(format!("removed the unfinished staging of replica {id}"));
                }
                Err(_) => {}
            }
        }
    }
    Ok(notes)
}

/// Directories where temporary files of a writer can be.
fn temp_dirs(out: &Path) -> Vec<PathBuf> {
    let mut v = vec![
        out.to_path_buf(),
        out.join("data"),
        commits_dir(out),
        out.join("_locks"),
        super::staging::staging_root(out),
        pending_root(out),
        out.join("agg"),
    ];
    for t in DataTable::ALL {
        v.push(data_dir(out, t.name()));
    }
    v
}

/// Re-stages the intact replicas of a damaged commit (their rows decoded and checked, synced)
/// and removes the commit, so that its damaged replicas are pending again. Returns the
/// replicas re-staged.
pub fn salvage(out: &Path, c: &Commit) -> Result<Vec<String>, IoError> {
    let mut batches: BTreeMap<String, Option<RecordBatch>> = BTreeMap::new();
    for t in c.files.keys() {
        batches.insert(t.clone(), read::read_table(&locate(out, c, t)).ok());
    }
    let mut saved = Vec::new();
    if c.unknown.is_empty() {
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
                let table = DataTable::from_name(t).expect("validated");
                tables.push((table, b.slice(range.start, range.len())));
            }
            if ok {
                // an intact staged copy is kept; otherwise the rows are staged again
                let staged_ok = read_staged(out, &r.replica_id)
                    .is_some_and(|s| check_staged_files(out, &s, true).is_ok());
                if !staged_ok {
                    unstage(out, &r.replica_id);
                    stage(
                        out,
                        &r.replica_id,
                        r.index,
                        &r.status,
                        &r.stop,
                        &tables,
                        true,
                    )?;
                }
                saved.push(r.replica_id.clone());
            }
        }
    }
    remove_commit(out, c)?;
    Ok(saved)
}

/// Removes a commit: its data files first (renamed to the tool's temporary names, then
/// deleted), then its pending directory, then its record, so that no visible file is ever
/// without its record.
pub fn remove_commit(out: &Path, c: &Commit) -> Result<(), IoError> {
    for t in c.files.keys() {
        let p = data_file(out, t, &part_name(&c.stem));
        if fs::symlink_metadata(&p).is_ok() {
            let hidden = tmp_path(&p);
            fs::rename(&p, &hidden).map_err(werr(&p))?;
            sync_dir(&p);
            crash::point("remove commit: file hidden");
            let _ = fs::remove_file(&hidden);
        }
    }
    remove_pending(out, &c.stem)?;
    let rec = record_path(out, &c.stem);
    if rec.exists() {
        fs::remove_file(&rec).map_err(werr(&rec))?;
        sync_dir(&rec);
        crash::point("remove commit: record removed");
    }
    Ok(())
}

/// Moves files under `data/` that no commit lists (`foreign`, from [`super::scan()`]) to
/// `_quarantine/<table>/`, where no reader of `data/` counts their rows; nothing is deleted.
/// Returns where each went.
pub fn quarantine(out: &Path, foreign: &[PathBuf]) -> Result<Vec<PathBuf>, IoError> {
    let mut moved = Vec::new();
    for p in foreign {
        let (Some(table), Some(name)) = (p.parent().and_then(|d| d.file_name()), p.file_name())
        else {
            continue;
        };
        let dir = out.join("_quarantine").join(table);
        ensure_dir(&dir)?;
        let mut dest = dir.join(name);
        let mut k = 1;
        while fs::symlink_metadata(&dest).is_ok() {
            dest = dir.join(format!("{}.{k}", name.to_string_lossy()));
            k += 1;
        }
        fs::rename(p, &dest).map_err(werr(p))?;
        sync_dir(p);
        crash::point("quarantine: foreign file moved");
        moved.push(dest);
    }
    Ok(moved)
}
