//! The commit protocol, proved by crashing at every step. The store marks a crash point after
//! every write, sync, rename and removal (`SOFTGRAIN_CRASH_AT=k` aborts the process at the k-th,
//! as a `kill -9` there); these tests count the points of a command (`SOFTGRAIN_CRASH_TRACE=1`)
//! and crash it at each one in turn. After every crash:
//!
//! - nothing is damaged, and every replica the store held finished before the next command
//!   still is after it (`compact`): no committed replica lost;
//! - a reader of `data/` (as pandas reads it: every `part-*.parquet`) sees each replica's rows
//!   whole and at most once, and after `compact` every finished replica exactly once;
//! - the resumed dataset holds the same rows as an uninterrupted run, bit for bit.

use arrow_array::RecordBatch;
use softgrain::io::dataset::Dataset;
use softgrain::io::schema::texts;
use softgrain::io::store::{ReplicaState, Verify, read_replica_batch};
use softgrain::io::{DataTable, read};
use std::collections::{BTreeMap, BTreeSet};
use std::path::Path;
use std::process::Command;

use crate::common;

use common::{TINY_SWEEP as SWEEP, copy_dir, replica_rows as contents};

fn bin() -> &'static str {
    env!("CARGO_BIN_EXE_softgrain")
}

/// Runs the binary; `crash_at`: abort at that crash point. Returns (exit code, stderr).
fn softgrain(args: &[&str], crash_at: Option<usize>, trace: bool) -> (Option<i32>, String) {
    let mut c = Command::new(bin());
    c.args(args)
        .env_remove("SOFTGRAIN_CRASH_AT")
        .env_remove("SOFTGRAIN_CRASH_TRACE");
    if let Some(k) = crash_at {
        c.env("SOFTGRAIN_CRASH_AT", k.to_string());
    }
    if trace {
        c.env("SOFTGRAIN_CRASH_TRACE", "1");
    }
    let o = c.output().unwrap();
    (
        o.status.code(),
        String::from_utf8_lossy(&o.stderr).to_string(),
    )
}

fn run_args<'a>(sweep: &'a str, out: &'a str, extra: &[&'a str]) -> Vec<&'a str> {
    let mut v = vec![
        "run",
        sweep,
        "--out",
        out,
        "--threads",
        "1",
        "--quiet",
        "--data-only",
    ];
    v.extend_from_slice(extra);
    v
}

/// How many crash points a command passes.
fn points(args: &[&str]) -> usize {
    let (code, err) = softgrain(args, None, true);
    assert!(code.is_some(), "{err}");
    err.lines()
        .filter(|l| l.starts_with("crash point "))
        .count()
}

/// The finished replicas of the store, with a check that none is damaged.
fn finished(out: &Path, ctx: &str) -> BTreeSet<String> {
    let ds = Dataset::open(out, Verify::Full).unwrap_or_else(|e| panic!("{ctx}: {e}"));
    let mut v = BTreeSet::new();
    for (id, s) in &ds.state.replicas {
        match s {
            ReplicaState::Damaged { file, reason } => {
                panic!("{ctx}: {id} damaged: {} {reason}", file.display())
            }
            ReplicaState::Staged { .. } | ReplicaState::Committed { .. } => {
                v.insert(id.clone());
            }
            ReplicaState::Pending => {}
        }
    }
    v
}

/// What a reader of `data/` sees: per table, the rows of each replica; panics when a replica's
/// rows are split or duplicated, or differ in number from what `want` (the rows of every
/// replica per table) says.
fn data_view(
    out: &Path,
    want: &BTreeMap<(String, DataTable), usize>,
    ctx: &str,
) -> BTreeMap<DataTable, BTreeSet<String>> {
    let mut seen = BTreeMap::new();
    for t in DataTable::ALL {
        let mut ids: BTreeMap<String, usize> = BTreeMap::new();
        for p in read::part_files(out, t).unwrap() {
            let b = read::read_table(&p).unwrap_or_else(|e| panic!("{ctx}: {e}"));
            let col = b.column_by_name("replica_id").unwrap();
            let mut in_file: BTreeMap<String, usize> = BTreeMap::new();
            for id in texts(col.as_ref()).unwrap() {
                *in_file.entry(id.to_string()).or_default() += 1;
            }
            for (id, n) in in_file {
                assert!(
                    !ids.contains_key(&id),
                    "{ctx}: replica {id} is in two files of data/{t}"
                );
                ids.insert(id, n);
            }
        }
        for (id, n) in &ids {
            assert_eq!(
                Some(n),
                want.get(&(id.clone(), t)),
                "{ctx}: data/{t} holds {n} rows of replica {id}"
            );
        }
        seen.insert(t, ids.into_keys().collect());
    }
    seen
}

/// Rows per replica and table of a finished dataset.
fn row_counts(out: &Path) -> BTreeMap<(String, DataTable), usize> {
    let ds = Dataset::open(out, Verify::Full).unwrap();
    let mut v = BTreeMap::new();
    for j in &ds.plan.replicas {
        for t in DataTable::ALL {
            if let Some(b) = read_replica_batch(out, &ds.state, j, &ds.plan.name, t).unwrap() {
                v.insert((j.id.clone(), t), b.num_rows());
            }
        }
    }
    v
}

fn status_code(out: &str) -> Option<i32> {
    softgrain(&["status", out], None, false).0
}

#[test]
fn every_crash_point_of_a_run_loses_no_finished_replica() {
    let dir = common::new_dir("crash", "run");
    let sweep = dir.join("tiny.toml");
    std::fs::write(&sweep, SWEEP).unwrap();
    let s = sweep.to_str().unwrap();
    let fresh = dir.join("fresh");
    let f = fresh.to_str().unwrap();
    assert_eq!(softgrain(&run_args(s, f, &[]), None, false).0, Some(0));
    let want = contents(&fresh);
    let rows = row_counts(&fresh);
    let all: BTreeSet<String> = want.keys().map(|(id, _)| id.clone()).collect();
    let n = points(&run_args(s, dir.join("trace").to_str().unwrap(), &[]));
    assert!(n >= 30, "{n} crash points");
    for k in 1..=n {
        let out = dir.join(format!("k{k}"));
        let o = out.to_str().unwrap();
        let ctx = format!("crash at point {k} of {n} of a run");
        let (code, err) = softgrain(&run_args(s, o, &[]), Some(k), false);
        assert_ne!(code, Some(0), "{ctx}: the run did not stop: {err}");
        assert!(err.contains(&format!("crash point {k}:")), "{ctx}: {err}");
        if !out.join("_plan.json").exists() {
            continue; // crashed before the dataset existed
        }
        let before = finished(&out, &ctx);
        data_view(&out, &rows, &ctx);
        // the next command finishes or undoes the dead writer's work
        let (code, err) = softgrain(&["compact", o], None, false);
        assert_eq!(code, Some(0), "{ctx}: compact: {err}");
        let after = finished(&out, &ctx);
        assert!(
            before.is_subset(&after),
            "{ctx}: lost {:?}",
            before.difference(&after).collect::<Vec<_>>()
        );
        let view = data_view(&out, &rows, &ctx);
        assert_eq!(
            view[&DataTable::Replicas],
            after,
            "{ctx}: readers of data/ see every finished replica after compact"
        );
        // resumed: the same rows as without the crash
        let (code, err) = softgrain(&run_args(s, o, &[]), None, false);
        assert_eq!(code, Some(0), "{ctx}: resume: {err}");
        assert_eq!(status_code(o), Some(0), "{ctx}: status after resume");
        assert!(contents(&out) == want, "{ctx}: resumed rows differ");
        assert_eq!(data_view(&out, &rows, &ctx)[&DataTable::Replicas], all);
        let _ = std::fs::remove_dir_all(&out);
    }
    let _ = std::fs::remove_dir_all(dir);
}

#[test]
fn every_crash_point_of_a_merge_keeps_every_replica_visible_once() {
    let dir = common::new_dir("crash", "merge");
    let sweep = dir.join("tiny.toml");
    std::fs::write(&sweep, SWEEP).unwrap();
    let s = sweep.to_str().unwrap();
    let fresh = dir.join("fresh");
    assert_eq!(
        softgrain(&run_args(s, fresh.to_str().unwrap(), &[]), None, false).0,
        Some(0)
    );
    let want = contents(&fresh);
    let rows = row_counts(&fresh);
    let all: BTreeSet<String> = want.keys().map(|(id, _)| id.clone()).collect();
    // two shards: two commits to merge
    let base = dir.join("base");
    let b = base.to_str().unwrap();
    for shard in ["0/2", "1/2"] {
        assert_eq!(
            softgrain(&run_args(s, b, &["--shard", shard]), None, false).0,
            Some(0)
        );
    }
    assert_eq!(read::part_files(&base, DataTable::Steps).unwrap().len(), 2);
    let trace = dir.join("trace");
    copy_dir(&base, &trace);
    let n = points(&["compact", trace.to_str().unwrap(), "--merge"]);
    assert!(n >= 10, "{n} crash points");
    for k in 1..=n {
        let out = dir.join(format!("k{k}"));
        copy_dir(&base, &out);
        let o = out.to_str().unwrap();
        let ctx = format!("crash at point {k} of {n} of a merge");
        let (code, err) = softgrain(&["compact", o, "--merge"], Some(k), false);
        assert_ne!(code, Some(0), "{ctx}: the merge did not stop: {err}");
        // every replica stays committed and visible exactly once to readers of data/
        assert_eq!(finished(&out, &ctx), all, "{ctx}");
        let view = data_view(&out, &rows, &ctx);
        for (t, ids) in &view {
            let expect: BTreeSet<String> = rows
                .keys()
                .filter(|(_, tt)| tt == t)
                .map(|(id, _)| id.clone())
                .collect();
            assert_eq!(*ids, expect, "{ctx}: data/{t}");
        }
        let (code, err) = softgrain(&["compact", o, "--merge"], None, false);
        assert_eq!(code, Some(0), "{ctx}: merge again: {err}");
        assert_eq!(status_code(o), Some(0), "{ctx}: status");
        assert_eq!(
            read::part_files(&out, DataTable::Steps).unwrap().len(),
            1,
            "{ctx}: one file per table"
        );
        assert!(contents(&out) == want, "{ctx}: merged rows differ");
        let _ = std::fs::remove_dir_all(&out);
    }
    let _ = std::fs::remove_dir_all(dir);
}

#[test]
fn every_crash_point_of_a_repair_keeps_the_intact_replicas() {
    // one replica's rows damaged in a compacted file: `run` re-stages the others, removes the
    // commit and runs the damaged one again; a crash anywhere in that loses no intact replica
    let dir = common::new_dir("crash", "salvage");
    let sweep = dir.join("tiny.toml");
    std::fs::write(&sweep, SWEEP).unwrap();
    let s = sweep.to_str().unwrap();
    let base = dir.join("base");
    let b = base.to_str().unwrap();
    assert_eq!(softgrain(&run_args(s, b, &[]), None, false).0, Some(0));
    let want = contents(&base);
    let rows = row_counts(&base);
    // one value of the first replica changed (the file keeps its metadata): exactly that
    // replica is damaged
    let p = &read::part_files(&base, DataTable::Replicas).unwrap()[0];
    let t = read::read_table(p).unwrap();
    let mut cols = t.columns().to_vec();
    let k = t.schema().index_of("wall_time_s").unwrap();
    let v = cols[k]
        .as_any()
        .downcast_ref::<arrow_array::Float64Array>()
        .unwrap();
    let mut w: Vec<f64> = v.values().to_vec();
    w[0] += 1.0;
    cols[k] = std::sync::Arc::new(arrow_array::Float64Array::from(w));
    let t2 = RecordBatch::try_new(t.schema(), cols).unwrap();
    common::rewrite_parquet(p, &t2);
    let ds = Dataset::open(&base, Verify::Full).unwrap();
    let damaged: Vec<&String> = ds
        .state
        .replicas
        .iter()
        .filter(|(_, s)| matches!(s, ReplicaState::Damaged { .. }))
        .map(|(id, _)| id)
        .collect();
    assert_eq!(damaged.len(), 1, "{:?}", ds.state.replicas);
    let intact: BTreeSet<String> = rows
        .keys()
        .map(|(id, _)| id.clone())
        .filter(|id| id != damaged[0])
        .collect();
    let trace = dir.join("trace");
    copy_dir(&base, &trace);
    let n = points(&run_args(s, trace.to_str().unwrap(), &[]));
    for k in 1..=n {
        let out = dir.join(format!("k{k}"));
        copy_dir(&base, &out);
        let o = out.to_str().unwrap();
        let ctx = format!("crash at point {k} of {n} of a repair");
        let (code, _) = softgrain(&run_args(s, o, &[]), Some(k), false);
        assert_ne!(code, Some(0), "{ctx}: did not stop");
        let ds = Dataset::open(&out, Verify::Full).unwrap();
        for id in &intact {
            assert!(
                matches!(
                    ds.state.replicas[id],
                    ReplicaState::Staged { .. } | ReplicaState::Committed { .. }
                ),
                "{ctx}: intact replica {id} is {:?}",
                ds.state.replicas[id]
            );
        }
        let (code, err) = softgrain(&run_args(s, o, &[]), None, false);
        assert_eq!(code, Some(0), "{ctx}: resume: {err}");
        assert_eq!(status_code(o), Some(0), "{ctx}: status");
        let got = contents(&out);
        for ((id, t), v) in &want {
            if intact.contains(id) {
                assert!(got[&(id.clone(), *t)] == *v, "{ctx}: {id} {t} differs");
            }
        }
        data_view(&out, &rows, &ctx);
        let _ = std::fs::remove_dir_all(&out);
    }
    let _ = std::fs::remove_dir_all(dir);
}
