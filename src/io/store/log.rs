//! The commit log as readers snapshot it: every record checked against its checksum and its
//! names validated, damaged or missing records rebuilt from the data files' own metadata, and
//! merges resolved.

use super::commit::*;
use super::fsx::{own_temp, rerr, valid_stem};
use super::seal;
use crate::io::schema::DataTable;
use crate::io::{IoError, read};
use serde::{Deserialize, Serialize};
use std::collections::{BTreeMap, BTreeSet};
use std::fs;
use std::path::{Path, PathBuf};

/// What a compacted file carries of its commit (under [`COMMIT_KEY`]): enough to rebuild the
/// record from the files when the record is damaged or missing.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub(super) struct FileCore {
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
pub(super) struct CoreReplica {
    id: String,
    index: usize,
    status: String,
    stop: String,
    /// Rows and content hash in this file's table (absent: the replica did not write it).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    rows: Option<(u64, String)>,
}

pub(super) fn core_of(c: &Commit, table: &str) -> FileCore {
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
        read_record(out, &name, p, &mut log, &mut all)?;
    }
    published_without_record(out, &mut log, &mut all);
    resolve_merges(out, &mut log, all);
    Ok(log)
}

/// One file of `_commits/`: a valid record into `all`, a damaged one rebuilt from its data
/// files (or reported), anything else foreign.
fn read_record(
    out: &Path,
    name: &str,
    p: PathBuf,
    log: &mut Log,
    all: &mut BTreeMap<String, Commit>,
) -> Result<(), IoError> {
    if own_temp(name).is_some() {
        return Ok(());
    }
    let Some(stem) = name.strip_suffix(".json").filter(|s| valid_stem(s)) else {
        log.foreign.push(p);
        return Ok(());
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
    Ok(())
}

/// Published files whose record is gone: a published file was committed, so its record is
/// rebuilt from the file's own metadata.
fn published_without_record(out: &Path, log: &mut Log, all: &mut BTreeMap<String, Commit>) {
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
}

/// Merges: complete ones replace what they supersede, incomplete ones count for nothing; the
/// records sorted into live, superseded and unfinished commits.
fn resolve_merges(out: &Path, log: &mut Log, all: BTreeMap<String, Commit>) {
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
}

/// Every live commit of `out`, sorted by stem.
pub fn commits(out: &Path) -> Result<Vec<Commit>, IoError> {
    Ok(read_log(out)?.commits.into_values().collect())
}
