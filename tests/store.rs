//! The dataset store under damage and faults: every damaged replica is named, `aggregate`
//! refuses it (or skips and counts it), `run` redoes exactly what is lost, nothing finished is
//! lost, and no reader sees a partial file. Covers truncated, zero-length, garbage, bit-flipped,
//! edited, swapped and missing files, staged and compacted; leftover temporary files; writer
//! locks (busy, stale); a directory of another sweep; a real `kill -9` mid-run; a full disk
//! during compaction.

use crate::common;

use arrow_array::RecordBatch;
use softgrain::aggregate::{AggregateOptions, aggregate};
use softgrain::io::dataset::{Dataset, status};
use softgrain::io::schema::Table;
use softgrain::io::store::{self, Lock, ReplicaState, Verify, read_replica_batch};
use softgrain::io::{DataTable, read};
use softgrain::runner::{Progress, RunError, RunOptions, run_plan};
use softgrain::sweep::Plan;
use std::path::{Path, PathBuf};
use std::process::Command;

const SWEEP: &str = r#"
name = "tiny"
seed = 5
seeds = 3
[scene]
n_membranes = 4
n_points = 12
box = 5.2
eps_l0 = 300.0
[protocol]
p_l0 = [0.0, 30.0, 60.0]
[axes]
friction = ["high", "zero"]
"#;

fn plan() -> Plan {
    Plan::from_str(SWEEP, Path::new("tiny.toml")).unwrap()
}

fn run_into(
    out: &Path,
    shard: Option<(usize, usize)>,
) -> Result<softgrain::runner::RunReport, RunError> {
    let mut o = RunOptions::new(out);
    o.threads = 2;
    o.shard = shard;
    o.progress = Progress::Quiet;
    run_plan(&plan(), &o)
}

fn run(out: &Path) -> softgrain::runner::RunReport {
    run_into(out, None).unwrap()
}

/// The visible data files of a table.
fn files(out: &Path, t: DataTable) -> Vec<PathBuf> {
    let mut v: Vec<PathBuf> = std::fs::read_dir(out.join("data").join(t.name()))
        .map(|rd| rd.map(|e| e.unwrap().path()).collect())
        .unwrap_or_default();
    // the part files (every table directory also holds its zero-row schema.parquet)
    v.retain(|p| {
        p.file_name()
            .unwrap()
            .to_string_lossy()
            .starts_with("part-")
    });
    v.sort();
    v
}

/// Every replica's rows (timing columns aside) of every table, in plan order.
fn contents(out: &Path) -> Vec<(String, DataTable, Vec<arrow_array::ArrayRef>)> {
    let ds = Dataset::open(out, Verify::Full).unwrap();
    let mut v = Vec::new();
    for j in &ds.plan.replicas {
        for t in DataTable::ALL {
            if let Some(b) = read_replica_batch(out, &ds.state, j, &ds.plan.name, t).unwrap() {
                v.push((j.id.clone(), t, data(&b)));
            }
        }
    }
    v
}

fn data(b: &RecordBatch) -> Vec<arrow_array::ArrayRef> {
    b.schema()
        .fields()
        .iter()
        .zip(b.columns())
        .filter(|(f, _)| f.name() != "wall_time_s" && f.name() != "finished_at")
        .map(|(_, c)| c.clone())
        .collect()
}

fn damaged(out: &Path) -> Vec<(String, PathBuf, String)> {
    status(out, Verify::Full).unwrap().damaged
}

fn agg_opts() -> AggregateOptions {
    let mut o = AggregateOptions::default();
    o.fit.n_boot = 0;
    o.fit.n_cluster_boot = 0;
    o.fit.min_tail = 5;
    o
}

/// Damage done to a file, and what must follow: `status` names the damaged replicas and the
/// file, `aggregate` refuses (naming the file) or skips and counts, `run` redoes them, and the
/// dataset ends equal to an undamaged one.
/// How many replicas a damage must hit.
#[derive(Clone, Copy, PartialEq)]
enum Hit {
    /// Every replica of the file (it no longer decodes).
    All,
    /// Exactly one (a value changed).
    One,
    /// At least one (decodes to other values, or not at all).
    Some,
}

fn damage_is_found_and_redone(tag: &str, damage: impl Fn(&Path), hit: Hit) {
    let (out, fresh) = (
        common::tmp_dir("store", &format!("{tag}-d")),
        common::tmp_dir("store", &format!("{tag}-f")),
    );
    run(&out);
    run(&fresh);
    let want = contents(&fresh);
    let victim = files(&out, DataTable::Contacts)[0].clone();
    damage(&victim);
    let bad = damaged(&out);
    assert!(!bad.is_empty(), "{tag}: damage not found");
    assert!(bad.iter().all(|(_, f, _)| *f == victim), "{tag}: {bad:?}");
    let with_contacts = plan().replicas.len();
    match hit {
        Hit::All => assert_eq!(bad.len(), with_contacts, "{tag}: every replica of the file"),
        Hit::One => assert_eq!(bad.len(), 1, "{tag}: exactly the edited replica: {bad:?}"),
        Hit::Some => assert!(
            bad.len() == 1 || bad.len() == with_contacts,
            "{tag}: {bad:?}"
        ),
    }
    let e = aggregate(&out, &agg_opts()).unwrap_err().to_string();
    assert!(
        e.contains(&victim.display().to_string()) && e.contains("--skip-damaged"),
        "{tag}: {e}"
    );
    let skipping = AggregateOptions {
        skip_damaged: true,
        ..agg_opts()
    };
    if bad.len() < with_contacts {
        let r = aggregate(&out, &skipping).unwrap();
        assert_eq!(r.damaged, bad.len(), "{tag}");
    } else {
        // nothing left to aggregate is an error, not empty tables
        let e = aggregate(&out, &skipping).unwrap_err().to_string();
        assert!(
            e.contains("could be read") && e.contains("damaged"),
            "{tag}: {e}"
        );
    }
    let r = run(&out);
    assert_eq!(r.damaged, bad.len(), "{tag}");
    assert_eq!(
        r.done + r.failed,
        bad.len(),
        "{tag}: redoes exactly the damaged replicas"
    );
    assert!(damaged(&out).is_empty(), "{tag}");
    assert!(
        contents(&out) == want,
        "{tag}: the repaired dataset differs from an undamaged one"
    );
    for d in [out, fresh] {
        let _ = std::fs::remove_dir_all(d);
    }
}

#[test]
fn truncated_file() {
    damage_is_found_and_redone(
        "trunc",
        |p| {
            let b = std::fs::read(p).unwrap();
            std::fs::write(p, &b[..b.len() / 2]).unwrap();
        },
        Hit::All,
    );
}

#[test]
fn zero_length_file() {
    damage_is_found_and_redone("zero", |p| std::fs::write(p, b"").unwrap(), Hit::All);
}

#[test]
fn garbage_file_of_the_same_size() {
    damage_is_found_and_redone(
        "garbage",
        |p| {
            let n = std::fs::metadata(p).unwrap().len() as usize;
            std::fs::write(p, vec![0x5a; n]).unwrap();
        },
        Hit::All,
    );
}

#[test]
fn flipped_bytes_anywhere_in_the_file() {
    // a flip in compressed pages or in the footer: the file no longer decodes, or decodes to
    // other values; either way every affected replica is found. (A flip that changes nothing a
    // reader gets back, e.g. in page statistics or bit padding, is harmless and not sought here:
    // see no_single_byte_flip_is_read_back_as_other_numbers.) The flip is the first at or after
    // the given fraction of the file that a plain reader sees.
    for at in [0.1, 0.5, 0.97] {
        damage_is_found_and_redone(
            &format!("flip{}", (at * 100.0) as u32),
            |p| {
                let b = std::fs::read(p).unwrap();
                let want = read::read_table(p).unwrap();
                let start = ((b.len() as f64) * at) as usize;
                for k in start..b.len() {
                    let mut c = b.clone();
                    c[k] ^= 0x10;
                    std::fs::write(p, &c).unwrap();
                    if read::read_table(p).map_or(true, |got| got != want) {
                        return;
                    }
                }
                panic!("no flip after {start} changes what a reader gets");
            },
            Hit::Some,
        );
    }
}

#[test]
fn a_file_rewritten_with_the_same_values_is_intact() {
    let out = common::tmp_dir("store", "same-values");
    run(&out);
    let p = &files(&out, DataTable::Contacts)[0];
    let before = std::fs::metadata(p).unwrap().len();
    let b = read::read_table(p).unwrap();
    common::rewrite_parquet(p, &b);
    assert_ne!(
        std::fs::metadata(p).unwrap().len(),
        before,
        "another encoding"
    );
    let s = status(&out, Verify::Full).unwrap();
    assert!(s.damaged.is_empty(), "{:?}", s.damaged);
    let r = run(&out);
    assert_eq!(
        (r.done + r.failed, r.damaged),
        (0, 0),
        "nothing is run again"
    );
    let _ = std::fs::remove_dir_all(out);
}

#[test]
fn one_edited_value_damages_exactly_its_replica() {
    // a file that decodes, with one number changed: only the replica that owns the row is
    // damaged; the others of its file are kept (re-staged) and not run again
    damage_is_found_and_redone(
        "edit",
        |p| {
            let b = read::read_table(p).unwrap();
            let mut cols = b.columns().to_vec();
            let k = b.schema().index_of("f").unwrap();
            let f = cols[k]
                .as_any()
                .downcast_ref::<arrow_array::Float64Array>()
                .unwrap();
            let mut v: Vec<f64> = f.values().to_vec();
            v[0] *= 1.0 + 1e-12;
            cols[k] = std::sync::Arc::new(arrow_array::Float64Array::from(v));
            let b = RecordBatch::try_new(b.schema(), cols).unwrap();
            // the same schema and key-value metadata (provenance, commit): only the value
            // differs (the file's size may change: its content hashes tell)
            common::rewrite_parquet(p, &b);
        },
        Hit::One,
    );
}

#[test]
fn missing_file_and_swapped_files() {
    damage_is_found_and_redone("missing", |p| std::fs::remove_file(p).unwrap(), Hit::All);
    // shards write separate commits: a file of one shard copied over another's
    let (out, fresh) = (
        common::tmp_dir("store", "swap-d"),
        common::tmp_dir("store", "swap-f"),
    );
    run_into(&out, Some((0, 2))).unwrap();
    run_into(&out, Some((1, 2))).unwrap();
    run(&fresh);
    let want = contents(&fresh);
    let f = files(&out, DataTable::Steps);
    assert_eq!(f.len(), 2);
    std::fs::copy(&f[0], &f[1]).unwrap();
    let bad = damaged(&out);
    assert!(
        !bad.is_empty() && bad.iter().all(|(_, p, _)| *p == f[1]),
        "{bad:?}"
    );
    run(&out);
    assert!(damaged(&out).is_empty());
    assert!(contents(&out) == want);
    for d in [out, fresh] {
        let _ = std::fs::remove_dir_all(d);
    }
}

#[test]
fn damaged_staged_replicas_are_found_and_redone() {
    let dir = common::tmp_dir("store", "staged");
    std::fs::create_dir_all(&dir).unwrap();
    let sweep = dir.join("tiny.toml");
    std::fs::write(&sweep, SWEEP).unwrap();
    let out = dir.join("out");
    let bin = env!("CARGO_BIN_EXE_softgrain");
    let killed = Command::new(bin)
        .args([
            "run",
            sweep.to_str().unwrap(),
            "--out",
            out.to_str().unwrap(),
        ])
        .args([
            "--threads",
            "1",
            "--quiet",
            "--data-only",
            "--stop-after",
            "3",
        ])
        .status()
        .unwrap();
    assert_eq!(killed.code(), Some(3));
    let ds = Dataset::open(&out, Verify::Full).unwrap();
    let staged: Vec<&String> = ds
        .state
        .replicas
        .iter()
        .filter(|(_, s)| matches!(s, ReplicaState::Staged { .. }))
        .map(|(id, _)| id)
        .collect();
    assert_eq!(staged.len(), 3);
    // flip a byte of one staged file's tables; truncate another replica's done.json (its
    // copy in the data file repairs it); garble both records of a third (truly lost)
    let f = out.join("_staging").join(format!("{}.data", staged[0]));
    let mut b = std::fs::read(&f).unwrap();
    let k = b.len() / 4;
    b[k] ^= 1;
    std::fs::write(&f, b).unwrap();
    let done1 = out
        .join("_staging")
        .join(format!("{}.done.json", staged[1]));
    std::fs::write(&done1, b"{").unwrap();
    let f2 = out.join("_staging").join(format!("{}.data", staged[2]));
    let mut b = std::fs::read(&f2).unwrap();
    let n = b.len();
    b[n - 20] ^= 1;
    std::fs::write(&f2, b).unwrap();
    std::fs::write(
        out.join("_staging")
            .join(format!("{}.done.json", staged[2])),
        b"",
    )
    .unwrap();
    let s = status(&out, Verify::Full).unwrap();
    assert_eq!(s.damaged.len(), 2, "{:?}", s.damaged);
    assert!(
        s.metadata.iter().any(|d| d.file == done1 && d.repairable),
        "{:?}",
        s.metadata
    );
    let r = run(&out);
    assert_eq!(
        (r.damaged, r.skipped),
        (2, 1),
        "only what is truly lost runs again"
    );
    let s = status(&out, Verify::Full).unwrap();
    assert!(s.damaged.is_empty() && s.metadata.is_empty(), "{s:?}");
    let fresh = dir.join("fresh");
    run(&fresh);
    assert!(contents(&out) == contents(&fresh));
    let _ = std::fs::remove_dir_all(dir);
}

#[test]
fn leftovers_of_killed_writes_are_removed_and_never_read() {
    let out = common::tmp_dir("store", "leftovers");
    run(&out);
    // temporary files a killed writer of this host left (pid 4194303 does not run)
    let dead = |p: PathBuf| {
        let t = store::tmp_path(&p);
        let name = t.file_name().unwrap().to_str().unwrap();
        t.with_file_name(name.replace(&format!("-{}-", std::process::id()), "-4194303-"))
    };
    let planted = [
        dead(out.join("data").join("steps").join("part-x.parquet")),
        dead(out.join("_manifest.json")),
        dead(out.join("_commits").join("x.json")),
    ];
    for p in &planted {
        std::fs::write(p, b"partial").unwrap();
    }
    // files of other programs that look temporary are never touched
    let others = [
        out.join("data")
            .join("steps")
            .join(".part-x.parquet.host.4194303.0123456789abcdef.tmp"),
        out.join(".notes.tmp"),
    ];
    for p in &others {
        std::fs::write(p, b"someone else's").unwrap();
    }
    // a replica's data file that is not whole (written by something else)
    let j = &plan().replicas[0];
    let half = out.join("_staging").join(format!("{}.data", j.id));
    std::fs::create_dir_all(half.parent().unwrap()).unwrap();
    std::fs::write(&half, b"partial").unwrap();
    assert_eq!(status(&out, Verify::Full).unwrap().temporaries, 1);
    let r = run(&out);
    assert!(!r.recovered.is_empty(), "{:?}", r.recovered);
    for p in &planted {
        assert!(!p.exists(), "{} survives", p.display());
    }
    for p in &others {
        assert!(p.exists(), "{} was deleted", p.display());
    }
    std::fs::remove_file(&others[0]).unwrap();
    assert!(!half.exists());
    let s = status(&out, Verify::Full).unwrap();
    assert_eq!((s.temporaries, s.pending, s.damaged.len()), (0, 0, 0));
    let _ = std::fs::remove_dir_all(out);
}

#[test]
fn writers_lock_their_selection_and_stale_locks_are_taken_over() {
    let out = common::tmp_dir("store", "locks");
    std::fs::create_dir_all(&out).unwrap();
    let p = plan();
    {
        let _held = Lock::acquire(&out, &p, (0, 1)).unwrap();
        let e = run_into(&out, None).unwrap_err();
        assert!(matches!(e, RunError::Locked(_)), "{e}");
        assert!(
            e.to_string().contains("shard-0-of-1 is being written"),
            "{e}"
        );
        // a shard of the same selection overlaps too; another plan is refused outright
        let e = run_into(&out, Some((1, 2))).unwrap_err();
        assert!(matches!(e, RunError::Locked(_)), "{e}");
    }
    {
        // disjoint shards run side by side
        let _a = Lock::acquire(&out, &p, (0, 2)).unwrap();
        run_into(&out, Some((1, 2))).unwrap();
    }
    // a lock whose process is gone does not hold the dataset forever
    let stale = serde_json::json!({
        "writer": "shard-0-of-1", "pid": 4194303u32, "host": store::host(),
        "plan_hash": p.hash, "shard": [0, 1], "started": 0
    });
    std::fs::write(
        out.join("_locks").join("shard-0-of-1.lock"),
        stale.to_string(),
    )
    .unwrap();
    let r = run_into(&out, None).unwrap();
    assert_eq!(r.done + r.failed + r.skipped, p.replicas.len());
    assert!(
        store::live_writers(&out).is_empty(),
        "the run released its lock"
    );
    let _ = std::fs::remove_dir_all(out);
}

#[test]
fn a_directory_belongs_to_one_sweep() {
    let out = common::tmp_dir("store", "owner");
    run(&out);
    let other = Plan::from_str(
        &SWEEP.replace("name = \"tiny\"", "name = \"other\""),
        Path::new("o.toml"),
    )
    .unwrap();
    let mut o = RunOptions::new(&out);
    o.progress = Progress::Quiet;
    let e = run_plan(&other, &o).unwrap_err().to_string();
    assert!(e.contains("holds sweep 'tiny', not 'other'"), "{e}");
    let _ = std::fs::remove_dir_all(out);
}

#[test]
fn kill_9_mid_run_loses_only_replicas_in_flight() {
    // a real SIGKILL at an arbitrary moment of a run: nothing visible is partial, nothing
    // damaged, and the resumed dataset equals one run without interruption
    let dir = common::tmp_dir("store", "kill9");
    std::fs::create_dir_all(&dir).unwrap();
    let sweep = dir.join("tiny.toml");
    std::fs::write(&sweep, SWEEP.replace("seeds = 3", "seeds = 24")).unwrap();
    let out = dir.join("out");
    let mut child = common::spawn_run(&sweep, &out, 2);
    // kill once some replicas are staged
    common::wait_until(300, || {
        std::fs::read_dir(out.join("_staging"))
            .map(|rd| {
                rd.filter_map(Result::ok)
                    .filter(|e| e.file_name().to_string_lossy().ends_with(".done.json"))
                    .count()
            })
            .unwrap_or(0)
            >= 2
    });
    assert!(
        child.try_wait().unwrap().is_none(),
        "the run ended before it could be killed"
    );
    common::kill(child);
    let s = status(&out, Verify::Full).unwrap();
    assert!(s.damaged.is_empty(), "{:?}", s.damaged);
    assert!(s.done + s.failed >= 2, "{s:?}");
    let p = Plan::from_file(&sweep).unwrap();
    let mut o = RunOptions::new(&out);
    o.progress = Progress::Quiet;
    run_plan(&p, &o).unwrap();
    let fresh = dir.join("fresh");
    let mut o = RunOptions::new(&fresh);
    o.progress = Progress::Quiet;
    run_plan(&p, &o).unwrap();
    assert!(contents(&out) == contents(&fresh));
    let _ = std::fs::remove_dir_all(dir);
}

/// A full disk while compacting: the run fails with the cause, every staged replica survives,
/// no visible file is partial, and the next run (with space again) completes the dataset.
/// Needs a small filesystem of its own: `.ci/run` mounts a tmpfs and names it in
/// `SOFTGRAIN_SMALL_FS`.
#[test]
#[ignore = "needs a small filesystem to fill: .ci/run mounts a tmpfs, names it in SOFTGRAIN_SMALL_FS and runs this with --ignored"]
fn a_full_disk_during_compaction_loses_nothing() {
    let fs = std::env::var_os("SOFTGRAIN_SMALL_FS")
        .expect("SOFTGRAIN_SMALL_FS names a small filesystem this test may fill");
    let fs = PathBuf::from(fs);
    let dir = fs.join(format!("softgrain-full-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    let sweep = dir.join("tiny.toml");
    std::fs::write(&sweep, SWEEP).unwrap();
    let out = dir.join("out");
    let bin = env!("CARGO_BIN_EXE_softgrain");
    // stage every replica without compacting: stop after the last one
    let n = plan().replicas.len();
    let st = Command::new(bin)
        .args([
            "run",
            sweep.to_str().unwrap(),
            "--out",
            out.to_str().unwrap(),
        ])
        .args([
            "--threads",
            "1",
            "--quiet",
            "--data-only",
            "--stop-after",
            &n.to_string(),
        ])
        .status()
        .unwrap();
    assert_eq!(st.code(), Some(3));
    // fill the disk to within a few KB
    let filler = dir.join("filler");
    {
        use std::io::Write;
        let mut f = std::fs::File::create(&filler).unwrap();
        let chunk = vec![0u8; 1 << 16];
        while f.write_all(&chunk).is_ok() {}
        let mut small = vec![0u8; 4096];
        while small.len() > 16 {
            if f.write_all(&small).is_err() {
                small.truncate(small.len() / 2);
            }
        }
        let _ = f.sync_all();
    }
    let e = run_into(&out, None).unwrap_err().to_string();
    assert!(
        e.contains("No space left") || e.contains("os error 28"),
        "{e}"
    );
    let s = status(&out, Verify::Full).unwrap();
    assert_eq!((s.staged, s.damaged.len(), s.pending), (n, 0, 0), "{s:?}");
    assert!(
        files(&out, DataTable::Contacts).is_empty(),
        "no partial file is visible"
    );
    std::fs::remove_file(&filler).unwrap();
    let r = run_into(&out, None).unwrap();
    assert_eq!((r.done + r.failed, r.commits), (0, 1), "compaction only");
    let fresh = dir.join("fresh");
    run(&fresh);
    assert!(contents(&out) == contents(&fresh));
    let _ = std::fs::remove_dir_all(dir);
}

#[test]
fn no_single_byte_flip_is_read_back_as_other_numbers() {
    // every 61st byte of a compacted file flipped in turn: each flip is either found (the replica
    // is damaged) or changes no value that a reader gets back
    let out = common::tmp_dir("store", "flips");
    run(&out);
    let f = files(&out, DataTable::Replicas)[0].clone();
    let original = std::fs::read(&f).unwrap();
    // the values as a reader gets them (the typed reader, independent of the store's hash)
    let values = |b: &RecordBatch| softgrain::io::schema::Replicas::from_batch(b, &f);
    let want = values(&read::read_table(&f).unwrap()).unwrap();
    let (mut found, mut harmless) = (0, 0);
    for k in (0..original.len()).step_by(61) {
        let mut b = original.clone();
        b[k] ^= 0x01;
        std::fs::write(&f, &b).unwrap();
        let st = store::scan(&out, &plan(), Verify::Full).unwrap();
        let damaged = st
            .replicas
            .values()
            .any(|s| matches!(s, ReplicaState::Damaged { .. }));
        if damaged {
            found += 1;
        } else {
            let got = read::read_table(&f).and_then(|b| values(&b));
            assert!(
                got.as_ref().is_ok_and(|g| *g == want),
                "a flip of byte {k} reads back as other values, unnoticed: {:?}",
                got.map(|g| g.stop_message)
            );
            harmless += 1;
        }
    }
    std::fs::write(&f, &original).unwrap();
    assert!(
        found > 0 && found + harmless > 50,
        "{found} found, {harmless} harmless"
    );
    eprintln!("{found} flips found, {harmless} changed no value read back");
    let _ = std::fs::remove_dir_all(out);
}
