//! What the store holds: every replica's state from the commit log and the staged replicas,
//! every damage named, and reading one replica's rows wherever they are.

use super::commit::{Commit, data_dir, locate, part_name};
use super::fsx::{check_dir, own_temp};
use super::hash::{check_schema, content_hash};
use super::log::read_log;
use super::staging::{
    check_staged_files, read_staged, read_staged_table, staged_ids, staged_record, staging_root,
};
use crate::io::schema::{DataTable, texts};
use crate::io::{IoError, read};
use crate::sweep::{Plan, ReplicaJob};
use arrow_array::RecordBatch;
use std::collections::{BTreeMap, BTreeSet};
use std::fs;
use std::path::{Path, PathBuf};

/// How thoroughly [`scan`] checks.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Verify {
    /// Files present with the recorded sizes (a file of another size is decoded and checked).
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

/// Damaged metadata: the file, what is wrong, and whether it is repaired from a copy (`run`
/// and `compact` rewrite it) or lost (its replicas are pending).
#[derive(Clone, Debug, PartialEq)]
pub struct MetaDamage {
    /// The file.
    pub file: PathBuf,
    /// What is wrong.
    pub reason: String,
    /// Whether an intact copy repairs it.
    pub repairable: bool,
}

/// What the store holds.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct StoreState {
    /// The state of every replica of the plan, by id.
    pub replicas: BTreeMap<String, ReplicaState>,
    /// The live commits, by stem.
    pub commits: BTreeMap<String, Commit>,
    /// Commits with a damaged replica (their intact replicas can be re-staged).
    pub damaged_commits: BTreeSet<String>,
    /// Replicas in the store that the plan does not have.
    pub orphans: usize,
    /// Files under `data/` that no commit lists (not written by this store, or copied).
    pub foreign: Vec<PathBuf>,
    /// Replicas held by more than one commit: the replica and the commit whose copy is not
    /// read.
    pub duplicates: Vec<(String, String)>,
    /// Damaged or missing metadata files.
    pub metadata: Vec<MetaDamage>,
    /// Commits or merges that killed writers did not finish (`run` or `compact` finishes them;
    /// readers of the store see them already).
    pub unfinished: usize,
    /// Temporary files of interrupted or running writes.
    pub temporaries: usize,
}

/// Reads the state of every replica of `plan` in `out` (never modifies anything): the commit
/// log and its damage, every committed replica against its files, the staged replicas, then
/// files no commit lists and temporaries.
pub fn scan(out: &Path, plan: &Plan, verify: Verify) -> Result<StoreState, IoError> {
    for d in super::layout_dirs(out) {
        check_dir(&d)?;
    }
    let mut st = StoreState::default();
    let wanted: BTreeSet<&str> = plan.replicas.iter().map(|j| j.id.as_str()).collect();
    let log = read_log(out)?;
    for (file, reason, repairable) in &log.damage {
        st.metadata.push(MetaDamage {
            file: file.clone(),
            reason: reason.clone(),
            repairable: *repairable,
        });
    }
    for p in &log.foreign {
        st.metadata.push(MetaDamage {
            file: p.clone(),
            reason: "not a commit record of this store (ignored; `softgrain compact` moves it to _quarantine/)".into(),
            repairable: true,
        });
    }
    st.unfinished = log.unfinished.len() + log.superseded.len();
    let mut listed: BTreeSet<PathBuf> = BTreeSet::new();
    for c in log.superseded.values().chain(log.unfinished.values()) {
        for t in c.files.keys() {
            listed.insert(data_dir(out, t).join(part_name(&c.stem)));
        }
    }
    let mut owner: BTreeMap<String, String> = BTreeMap::new();
    for c in log.commits.values() {
        for t in c.files.keys() {
            listed.insert(data_dir(out, t).join(part_name(&c.stem)));
        }
        let bad = damaged_in(out, c, verify);
        if !bad.is_empty() {
            st.damaged_commits.insert(c.stem.clone());
        }
        // committed, but not all its files renamed into data/ yet
        if c.files
            .keys()
            .any(|t| locate(out, c, t).starts_with(out.join("_pending")))
        {
            st.unfinished += 1;
        }
        committed(&mut st, c, &bad, &wanted, &mut owner);
    }
    st.commits = log.commits;
    for id in staged_ids(out) {
        staged(out, &mut st, id, &wanted, verify);
    }
    unlisted(out, &listed, &mut st);
    for j in &plan.replicas {
        st.replicas
            .entry(j.id.clone())
            .or_insert(ReplicaState::Pending);
    }
    Ok(st)
}

/// The damaged replicas of a commit, with the file and the reason: its files checked against
/// the record (sizes; with `Verify::Full` the content too). A fault that names a replica
/// damages that one; a file-level fault every replica with rows in the file.
fn damaged_in(out: &Path, c: &Commit, verify: Verify) -> BTreeMap<String, (PathBuf, String)> {
    let mut bad: BTreeMap<String, (PathBuf, String)> = BTreeMap::new();
    for (t, f) in &c.files {
        let p = locate(out, c, t);
        if c.unknown.contains(t) {
            for r in &c.replicas {
                bad.entry(r.replica_id.clone()).or_insert((
                    p.clone(),
                    "its file and its commit record are both lost".into(),
                ));
            }
            continue;
        }
        let problem = match fs::metadata(&p) {
            Err(_) => Some("missing".to_string()),
            // another size: damaged, or rewritten with the same values (then intact)
            Ok(m) if m.len() != f.bytes => verify_commit_file(&p, c, t, false)
                .err()
                .map(|e| format!("{} bytes, {} recorded: {e}", m.len(), f.bytes)),
            Ok(_) if verify == Verify::Full => verify_commit_file(&p, c, t, true).err(),
            Ok(_) => None,
        };
        if let Some(reason) = problem {
            let hit = reason
                .split_once("replica ")
                .and_then(|(_, r)| r.split(':').next())
                .filter(|id| c.replicas.iter().any(|r| r.replica_id == *id));
            match hit {
                Some(id) => {
                    bad.entry(id.to_string()).or_insert((p.clone(), reason));
                }
                None => {
                    // a file-level fault damages every replica with rows in it
                    for r in &c.replicas {
                        if r.rows.get(t).copied().unwrap_or(0) > 0 || f.rows == 0 {
                            bad.entry(r.replica_id.clone())
                                .or_insert((p.clone(), reason.clone()));
                        }
                    }
                }
            }
        }
    }
    bad
}

/// The replicas of commit `c` into the state: the first commit to hold a replica owns it.
fn committed(
    st: &mut StoreState,
    c: &Commit,
    bad: &BTreeMap<String, (PathBuf, String)>,
    wanted: &BTreeSet<&str>,
    owner: &mut BTreeMap<String, String>,
) {
    for r in &c.replicas {
        if let Some(first) = owner.get(&r.replica_id) {
            if first != &c.stem {
                st.duplicates.push((r.replica_id.clone(), c.stem.clone()));
            }
            continue;
        }
        owner.insert(r.replica_id.clone(), c.stem.clone());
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
}

/// A staged replica into the state (a committed copy that is intact wins).
fn staged(out: &Path, st: &mut StoreState, id: String, wanted: &BTreeSet<&str>, verify: Verify) {
    if st
        .replicas
        .get(&id)
        .is_some_and(|s| matches!(s, ReplicaState::Committed { .. }))
    {
        return;
    }
    if !wanted.contains(id.as_str()) {
        st.orphans += 1;
        return;
    }
    match staged_record(out, &id) {
        Ok((rec, damage)) => {
            if let Some((file, reason)) = damage {
                st.metadata.push(MetaDamage {
                    file,
                    reason,
                    repairable: true,
                });
            }
            match check_staged_files(out, &rec, verify == Verify::Full) {
                // a damaged committed copy and an intact staged one: the staged one holds it
                Ok(()) => {
                    st.replicas.insert(
                        id,
                        ReplicaState::Staged {
                            status: rec.status,
                            stop: rec.stop,
                        },
                    );
                }
                Err((file, reason)) => {
                    st.replicas
                        .entry(id)
                        .or_insert(ReplicaState::Damaged { file, reason });
                }
            }
        }
        Err((file, reason)) => {
            if file.exists() {
                st.metadata.push(MetaDamage {
                    file: file.clone(),
                    reason: reason.clone(),
                    repairable: false,
                });
                st.replicas
                    .entry(id)
                    .or_insert(ReplicaState::Damaged { file, reason });
            }
        }
    }
}

/// Files under `data/` that no commit lists (foreign) and the store's own temporaries.
fn unlisted(out: &Path, listed: &BTreeSet<PathBuf>, st: &mut StoreState) {
    for t in DataTable::ALL {
        let dir = data_dir(out, t.name());
        if let Ok(rd) = fs::read_dir(&dir) {
            for e in rd.filter_map(Result::ok) {
                let name = e.file_name().to_string_lossy().to_string();
                if own_temp(&name).is_some() {
                    st.temporaries += 1;
                } else if name != super::EMPTY_FILE && !listed.contains(&e.path()) {
                    st.foreign.push(e.path());
                }
            }
        }
    }
    if let Ok(rd) = fs::read_dir(staging_root(out)) {
        st.temporaries += rd
            .filter_map(Result::ok)
            .filter(|f| own_temp(&f.file_name().to_string_lossy()).is_some())
            .count();
    }
}

/// Decodes one compacted file and checks every replica's rows against its commit: row counts,
/// the replica id of every row, the content hash; `schema`: the recorded schema hash too.
fn verify_commit_file(p: &Path, c: &Commit, table: &str, schema: bool) -> Result<(), String> {
    let b = read::read_table(p).map_err(|e| format!("unreadable: {e}"))?;
    if schema && let Some(f) = c.files.get(table) {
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
            match read_staged(out, &job.id).and_then(|d| d.tables.get(table.name()).cloned()) {
                Some(f) => Ok(Some(read_staged_table(out, job, sweep, &f)?)),
                None => Ok(None),
            }
        }
        Some(ReplicaState::Committed { stem, .. }) => {
            let c = &state.commits[stem];
            if !c.files.contains_key(table.name()) {
                return Ok(None);
            }
            let k = c
                .replicas
                .iter()
                .position(|r| r.replica_id == job.id)
                .expect("a committed replica is in its commit");
            if !c.replicas[k].rows.contains_key(table.name()) {
                return Ok(None);
            }
            let b = read::read_table(&locate(out, c, table.name()))?;
            let r = c.range(k, table.name());
            if r.end > b.num_rows() {
                return Err(IoError::Format {
                    path: locate(out, c, table.name()),
                    message: format!("replica {}: fewer rows than recorded", job.id),
                });
            }
            Ok(Some(b.slice(r.start, r.len())))
        }
        _ => Ok(None),
    }
}
