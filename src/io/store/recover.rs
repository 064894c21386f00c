//! Recovery and repair: what killed writers left is finished or undone, damaged metadata is
//! rewritten from its copies, damaged commits are salvaged, foreign files are moved aside.

use super::commit::*;
use super::crash;
use super::fsx::{clean_temps, ensure_dir, sync_dir, tmp_path, valid_stem, werr};
use super::hash::{content_hash, schema_hash};
use super::log::read_log;
use super::merge::finish_merges;
use super::staging::{check_staged_files, read_staged, repair_staged, stage, staged_ids, unstage};
use crate::io::schema::DataTable;
use crate::io::{IoError, read};
use arrow_array::RecordBatch;
use std::collections::{BTreeMap, BTreeSet};
use std::fs;
use std::path::{Path, PathBuf};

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
pub(super) fn temp_dirs(out: &Path) -> Vec<PathBuf> {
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
