//! Merges: every live commit rewritten into as few as the row budget allows, switched into
//! `data/` one table directory at a time in one exchange of names.

use super::commit::*;
use super::crash;
use super::fsx::{ensure_dir, own_temp, sync_dir, sync_this_dir, tmp_path, werr};
use super::hash::sha256;
use super::log::read_log;
use crate::io::schema::DataTable;
use crate::io::{IoError, read};
use crate::sweep::Plan;
use arrow_array::RecordBatch;
use std::collections::{BTreeMap, BTreeSet};
use std::fs;
use std::path::Path;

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
pub(super) fn finish_merges(out: &Path) -> Result<Vec<String>, IoError> {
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
pub(super) fn switch_dir(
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
