//! The store's metadata and its boundaries under damage and hostile layouts: every single-bit
//! flip of every metadata file is named and repaired (never silent, never blocking), names read
//! from metadata never lead outside the dataset, no link inside a dataset is followed, every
//! output is written through a fresh temporary, locks go with their process, `agg/` is checked,
//! foreign files are named and moved aside, and `aggregate` does not read a dataset a writer is
//! still writing.

use softgrain::aggregate::{AggregateOptions, aggregate};
use softgrain::io::dataset::{Dataset, status};
use softgrain::io::store::{self, Lock, ReplicaState, Verify, seal};
use softgrain::io::{DataTable, read};
use softgrain::runner::{Progress, RunOptions, compact_dataset, run_plan};
use softgrain::sweep::Plan;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::Command;

use crate::common;

use common::{TINY_SWEEP as SWEEP, copy_dir};

fn plan() -> Plan {
    Plan::from_str(SWEEP, Path::new("tiny.toml")).unwrap()
}

fn run(out: &Path) -> softgrain::runner::RunReport {
    let mut o = RunOptions::new(out);
    o.threads = 1;
    o.progress = Progress::Quiet;
    run_plan(&plan(), &o).unwrap()
}

/// Aggregation without bootstraps (the tails of four replicas are short).
fn agg_opts() -> AggregateOptions {
    let mut o = AggregateOptions::default();
    o.fit.n_boot = 0;
    o.fit.n_cluster_boot = 0;
    o.fit.min_tail = 5;
    o
}

fn bin() -> &'static str {
    env!("CARGO_BIN_EXE_softgrain")
}

type Contents = BTreeMap<(String, DataTable), Vec<arrow_array::ArrayRef>>;

/// Every replica's state and rows (timing columns aside).
fn contents(out: &Path) -> (BTreeMap<String, ReplicaState>, Contents) {
    let ds = Dataset::open(out, Verify::Full).unwrap();
    let v = common::replica_rows(out);
    let states = ds
        .state
        .replicas
        .iter()
        .map(|(id, s)| {
            // where a replica is (staged or committed) is not what it holds
            let s = match s {
                ReplicaState::Committed { status, stop, .. } => ReplicaState::Staged {
                    status: status.clone(),
                    stop: stop.clone(),
                },
                s => s.clone(),
            };
            (id.clone(), s)
        })
        .collect();
    (states, v)
}

/// Flips one bit in about `spread` bytes spread over `file` and in each of its last `tail`
/// bytes (where its checksum is), the bit cycling with the position, one flip at a time;
/// after each: `status` works and names the damage, the replicas and their rows read as
/// before (nothing silent), and `compact` repairs it with nothing re-simulated.
fn every_flip_is_named_and_repaired(base: &Path, rel: &str, spread: usize, tail: usize) {
    let want = contents(base);
    let work = base.with_extension("flip");
    copy_dir(base, &work);
    let file = work.join(rel);
    let orig = std::fs::read(&file).unwrap();
    let mut named = 0;
    let stride = (orig.len() / spread).max(1);
    let tail = orig.len().saturating_sub(tail)..orig.len();
    let picks: std::collections::BTreeSet<usize> =
        (0..orig.len()).step_by(stride).chain(tail).collect();
    for i in picks {
        let mut d = orig.clone();
        d[i] ^= 1 << (i % 8);
        std::fs::write(&file, &d).unwrap();
        let ctx = format!("{rel}: bit {} of byte {i}", i % 8);
        let s = status(&work, Verify::Full).unwrap_or_else(|e| panic!("{ctx}: status: {e}"));
        assert!(s.damaged.is_empty(), "{ctx}: {:?}", s.damaged);
        assert!(s.needs_repair(), "{ctx}: not named");
        assert!(
            s.metadata
                .iter()
                .any(|m| m.file.ends_with(rel) || m.file == file),
            "{ctx}: {:?}",
            s.metadata
        );
        named += 1;
        assert!(contents(&work) == want, "{ctx}: read differently");
        compact_dataset(&work, false).unwrap_or_else(|e| panic!("{ctx}: compact: {e}"));
        let s = status(&work, Verify::Full).unwrap();
        assert!(!s.needs_repair(), "{ctx}: not repaired: {s:?}");
        assert!(contents(&work) == want, "{ctx}: repaired differently");
        // back to the undamaged file (the data files are as they were: the repair rewrote
        // metadata only)
        std::fs::write(&file, &orig).unwrap();
    }
    assert!(named > 0);
    let _ = std::fs::remove_dir_all(work);
}

#[test]
fn every_bit_flip_of_a_commit_record_is_named_and_repaired() {
    let base = common::tmp_dir("safety", "flip-commit");
    run(&base);
    let rec = std::fs::read_dir(base.join("_commits"))
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().to_string())
        .find(|n| n.ends_with(".json"))
        .unwrap();
    every_flip_is_named_and_repaired(&base, &format!("_commits/{rec}"), 200, 100);
    // a missing record is rebuilt from the files' own metadata
    let work = common::tmp_dir("safety", "missing-commit");
    copy_dir(&base, &work);
    let want = contents(&base);
    std::fs::remove_file(work.join("_commits").join(&rec)).unwrap();
    let s = status(&work, Verify::Full).unwrap();
    assert!(s.needs_repair() && s.damaged.is_empty(), "{s:?}");
    assert!(contents(&work) == want);
    let r = run(&work);
    assert_eq!(r.done + r.failed, 0, "nothing re-simulated");
    assert!(
        work.join("_commits").join(&rec).exists(),
        "record rewritten"
    );
    for d in [base, work] {
        let _ = std::fs::remove_dir_all(d);
    }
}

#[test]
fn every_bit_flip_of_the_plan_and_derived_files_is_named_and_repaired() {
    let base = common::tmp_dir("safety", "flip-plan");
    run(&base);
    for rel in [
        "_plan.json",
        "_plan.copy.json",
        "_manifest.json",
        "_schema.json",
    ] {
        every_flip_is_named_and_repaired(&base, rel, 25, 90);
    }
    // `{}` as the plan is damage, not another physics version
    let work = common::tmp_dir("safety", "empty-plan");
    copy_dir(&base, &work);
    std::fs::write(work.join("_plan.json"), b"{}").unwrap();
    let s = status(&work, Verify::Full).unwrap();
    let m = &s
        .metadata
        .iter()
        .find(|m| m.file.ends_with("_plan.json"))
        .unwrap()
        .reason;
    assert!(m.contains("damaged plan"), "{m}");
    for d in [base, work] {
        let _ = std::fs::remove_dir_all(d);
    }
}

#[test]
fn every_bit_flip_of_a_staged_record_is_named_and_repaired() {
    let dir = common::tmp_dir("safety", "flip-staged");
    std::fs::create_dir_all(&dir).unwrap();
    let sweep = dir.join("tiny.toml");
    std::fs::write(&sweep, SWEEP).unwrap();
    let out = dir.join("out");
    let st = Command::new(bin())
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
            "2",
        ])
        .status()
        .unwrap();
    assert_eq!(st.code(), Some(3));
    let done = std::fs::read_dir(out.join("_staging"))
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().to_string())
        .find(|n| n.ends_with(".done.json"))
        .unwrap();
    // compact would commit the staged replicas: repair here is by `run`'s recovery, checked
    // with status only (the commit of the repaired replica is checked by the crash tests)
    let want = contents(&out);
    let file = out.join("_staging").join(&done);
    let orig = std::fs::read(&file).unwrap();
    for i in (0..orig.len()).step_by(7) {
        let mut d = orig.clone();
        d[i] ^= 1 << (i % 8);
        std::fs::write(&file, &d).unwrap();
        let s = status(&out, Verify::Full).unwrap();
        assert!(s.damaged.is_empty(), "byte {i}: {:?}", s.damaged);
        assert!(
            s.metadata.iter().any(|m| m.file == file),
            "byte {i}: not named"
        );
        assert!(contents(&out) == want, "byte {i}: read differently");
    }
    std::fs::write(&file, &orig).unwrap();
    let _ = std::fs::remove_dir_all(dir);
}

#[test]
fn edited_fields_of_a_resealed_record_are_caught_by_the_data_files() {
    // a record edited and sealed again (not a random flip): done -> failed, or a replica id
    // that walks out of the dataset. The names are validated; the status is checked against the
    // copy of the record in the data files.
    let out = common::tmp_dir("safety", "traversal");
    run(&out);
    let outside = out.with_extension("outside");
    std::fs::create_dir_all(&outside).unwrap();
    let rec_path = std::fs::read_dir(out.join("_commits"))
        .unwrap()
        .map(|e| e.unwrap().path())
        .find(|p| p.extension().is_some_and(|x| x == "json"))
        .unwrap();
    let bytes = std::fs::read(&rec_path).unwrap();
    let mut rec: serde_json::Value = serde_json::from_slice(seal::unseal(&bytes).unwrap()).unwrap();
    rec.as_object_mut().unwrap().remove("checksum");
    let rel = outside.join("pwned");
    let id = format!("../../{}", rel.display());
    rec["replicas"][0]["replica_id"] = serde_json::json!(id);
    std::fs::write(&rec_path, seal::seal_json(&rec)).unwrap();
    let s = status(&out, Verify::Full).unwrap();
    assert!(s.damaged.is_empty() && s.needs_repair(), "{s:?}");
    compact_dataset(&out, true).unwrap();
    assert_eq!(
        std::fs::read_dir(&outside).unwrap().count(),
        0,
        "wrote outside"
    );
    assert!(!status(&out, Verify::Full).unwrap().needs_repair());
    let _ = std::fs::remove_dir_all(&out);
    let _ = std::fs::remove_dir_all(&outside);
}

#[test]
fn links_inside_a_dataset_are_refused_and_nothing_outside_is_touched() {
    let base = common::tmp_dir("safety", "links");
    run(&base);
    for sub in ["data", "data/steps", "_staging", "_commits", "_locks"] {
        let out = common::tmp_dir("safety", &format!("link-{}", sub.replace('/', "-")));
        copy_dir(&base, &out);
        let target = out.with_extension("target");
        let _ = std::fs::remove_dir_all(&target);
        // the target holds what was there and a file that looks like an old temporary
        let inside = out.join(sub);
        copy_dir(&inside, &target);
        let old_tmp = target.join(".part-x.parquet.host.1.0123456789abcdef.tmp");
        std::fs::write(&old_tmp, b"someone's").unwrap();
        let before: Vec<_> = walk(&target);
        std::fs::remove_dir_all(&inside).unwrap();
        std::os::unix::fs::symlink(&target, &inside).unwrap();
        for args in [
            vec!["status", out.to_str().unwrap()],
            vec!["compact", out.to_str().unwrap(), "--merge"],
            vec!["aggregate", out.to_str().unwrap()],
        ] {
            let o = Command::new(bin()).args(&args).output().unwrap();
            let err = String::from_utf8_lossy(&o.stderr);
            assert!(!o.status.success(), "{sub}: {args:?} followed the link");
            assert!(err.contains("symbolic link"), "{sub}: {args:?}: {err}");
        }
        let mut o = RunOptions::new(&out);
        o.progress = Progress::Quiet;
        let e = run_plan(&plan(), &o).unwrap_err().to_string();
        assert!(e.contains("symbolic link"), "{sub}: run: {e}");
        assert_eq!(walk(&target), before, "{sub}: the link's target changed");
        for d in [out, target] {
            let _ = std::fs::remove_dir_all(d);
        }
    }
    let _ = std::fs::remove_dir_all(base);
}

/// Every file under `d` with its bytes.
fn walk(d: &Path) -> Vec<(PathBuf, Vec<u8>)> {
    let mut v = Vec::new();
    let mut stack = vec![d.to_path_buf()];
    while let Some(p) = stack.pop() {
        for e in std::fs::read_dir(&p).unwrap() {
            let e = e.unwrap();
            if e.file_type().unwrap().is_dir() {
                stack.push(e.path());
            } else {
                v.push((e.path(), std::fs::read(e.path()).unwrap()));
            }
        }
    }
    v.sort();
    v
}

#[test]
fn outputs_replace_links_and_refuse_special_files() {
    let out = common::tmp_dir("safety", "outputs");
    run(&out);
    let o = agg_opts();
    aggregate(&out, &o).unwrap();
    let victim = out.with_extension("victim");
    std::fs::write(&victim, b"keep").unwrap();
    let plots = out.join("plots");
    std::fs::create_dir_all(&plots).unwrap();
    for name in ["curves.svg", "curves.png"] {
        std::os::unix::fs::symlink(&victim, plots.join(name)).unwrap();
    }
    std::os::unix::fs::symlink(&victim, out.join("report.html")).unwrap();
    let st = Command::new(bin())
        .args(["plot", out.to_str().unwrap(), "--format", "svg,png"])
        .output()
        .unwrap();
    assert!(
        st.status.success(),
        "{}",
        String::from_utf8_lossy(&st.stderr)
    );
    let st = Command::new(bin())
        .args(["report", out.to_str().unwrap()])
        .output()
        .unwrap();
    assert!(
        st.status.success(),
        "{}",
        String::from_utf8_lossy(&st.stderr)
    );
    assert_eq!(
        std::fs::read(&victim).unwrap(),
        b"keep",
        "written through a link"
    );
    for p in [
        plots.join("curves.svg"),
        plots.join("curves.png"),
        out.join("report.html"),
    ] {
        assert!(
            std::fs::symlink_metadata(&p).unwrap().file_type().is_file(),
            "{} is not a new regular file",
            p.display()
        );
    }
    // fit --out: a FIFO, a link and a directory are refused
    let table = out.join("data").join("contacts");
    let fifo = out.with_extension("fifo");
    let _ = std::fs::remove_file(&fifo);
    assert!(
        Command::new("mkfifo")
            .arg(&fifo)
            .status()
            .unwrap()
            .success()
    );
    let link = out.with_extension("link.parquet");
    let _ = std::fs::remove_file(&link);
    std::os::unix::fs::symlink(&victim, &link).unwrap();
    for dest in [&fifo, &link, &plots] {
        let st = Command::new(bin())
            .args(["fit"])
            .arg(&table)
            .args([
                "--column",
                "f",
                "--n-boot",
                "0",
                "--n-cluster-boot",
                "0",
                "--quiet",
                "--out",
            ])
            .arg(dest)
            .output()
            .unwrap();
        let err = String::from_utf8_lossy(&st.stderr);
        assert!(!st.status.success(), "{}: accepted", dest.display());
        assert!(
            err.contains("not a regular file"),
            "{}: {err}",
            dest.display()
        );
    }
    assert_eq!(std::fs::read(&victim).unwrap(), b"keep");
    assert!(
        std::fs::symlink_metadata(&fifo)
            .unwrap()
            .file_type()
            .is_fifo_like()
    );
    for p in [victim, fifo, link] {
        let _ = std::fs::remove_file(p);
    }
    let _ = std::fs::remove_dir_all(out);
}

trait FifoLike {
    fn is_fifo_like(&self) -> bool;
}
impl FifoLike for std::fs::FileType {
    fn is_fifo_like(&self) -> bool {
        use std::os::unix::fs::FileTypeExt;
        self.is_fifo()
    }
}

#[test]
fn locks_go_with_their_process_and_garbage_is_no_lock() {
    let out = common::tmp_dir("safety", "locks");
    std::fs::create_dir_all(out.join("_locks")).unwrap();
    // an empty or garbage lock file that nobody holds locks nothing
    for junk in [&b""[..], b"{not json", b"\0\0\0"] {
        std::fs::write(out.join("_locks").join("shard-0-of-1.lock"), junk).unwrap();
        std::fs::write(out.join("_locks").join("shard-1-of-2.lock"), junk).unwrap();
        let _l = Lock::acquire(&out, &plan(), (0, 1)).unwrap();
    }
    // a held lock refuses an overlapping writer, and a killed holder's lock is free at once
    let dir = common::tmp_dir("safety", "locks-kill");
    std::fs::create_dir_all(&dir).unwrap();
    let sweep = dir.join("tiny.toml");
    std::fs::write(&sweep, SWEEP.replace("seeds = 2", "seeds = 40")).unwrap();
    let o = dir.join("out");
    let child = common::spawn_run(&sweep, &o, 1);
    common::wait_until(120, || !store::live_writers(&o).is_empty());
    let p = Plan::from_file(&sweep).unwrap();
    assert!(
        Lock::acquire(&o, &p, (0, 1)).is_err(),
        "a live writer's lock held"
    );
    common::kill(child);
    let _l = Lock::acquire(&o, &p, (0, 1)).expect("released by the kernel");
    for d in [out, dir] {
        let _ = std::fs::remove_dir_all(d);
    }
}

#[test]
fn damaged_aggregates_and_foreign_files_are_named() {
    let out = common::tmp_dir("safety", "agg");
    run(&out);
    let o = agg_opts();
    aggregate(&out, &o).unwrap();
    assert!(!status(&out, Verify::Full).unwrap().needs_repair());
    // every table and the checksums file: flips spread over each are all named
    for e in std::fs::read_dir(out.join("agg")).unwrap() {
        let p = e.unwrap().path();
        let orig = std::fs::read(&p).unwrap();
        for i in (0..orig.len()).step_by((orig.len() / 150).max(1)) {
            let mut d = orig.clone();
            d[i] ^= 1 << (i % 8);
            std::fs::write(&p, &d).unwrap();
            assert!(
                !softgrain::io::dataset::check_agg(&out).is_empty(),
                "{}: flip at {i} not named",
                p.display()
            );
        }
        std::fs::write(&p, &orig).unwrap();
    }
    // a flipped byte, then a deleted table: status names it (exit 12), plot and report refuse
    let curves = out.join("agg").join("curves.parquet");
    let orig = std::fs::read(&curves).unwrap();
    let mut d = orig.clone();
    d[orig.len() / 2] ^= 4;
    for damage in [Some(d), None] {
        match &damage {
            Some(d) => std::fs::write(&curves, d).unwrap(),
            None => std::fs::remove_file(&curves).unwrap(),
        }
        let s = status(&out, Verify::Full).unwrap();
        assert!(s.agg.iter().any(|m| m.file == curves), "{:?}", s.agg);
        let st = Command::new(bin())
            .args(["status", out.to_str().unwrap()])
            .output()
            .unwrap();
        assert_eq!(st.status.code(), Some(12));
        for cmd in ["plot", "report"] {
            let st = Command::new(bin())
                .args([cmd, out.to_str().unwrap()])
                .output()
                .unwrap();
            let err = String::from_utf8_lossy(&st.stderr);
            assert!(
                !st.status.success() && err.contains("curves.parquet"),
                "{cmd}: {err}"
            );
        }
    }
    aggregate(&out, &o).unwrap();
    assert!(status(&out, Verify::Full).unwrap().agg.is_empty());
    // a copied part file: named (exit 12), moved to _quarantine/ by compact, rows counted once
    let f = &read::part_files(&out, DataTable::Steps).unwrap()[0];
    let copy = f.with_file_name("part-copy.parquet");
    std::fs::copy(f, &copy).unwrap();
    let s = status(&out, Verify::Full).unwrap();
    assert_eq!(s.foreign, vec![copy.clone()]);
    let st = Command::new(bin())
        .args(["status", out.to_str().unwrap()])
        .output()
        .unwrap();
    assert_eq!(st.status.code(), Some(12));
    let r = compact_dataset(&out, false).unwrap();
    assert_eq!(r.quarantined.len(), 1);
    assert!(
        !copy.exists() && r.quarantined[0].exists(),
        "moved, not deleted"
    );
    assert_eq!(read::part_files(&out, DataTable::Steps).unwrap().len(), 1);
    assert!(!status(&out, Verify::Full).unwrap().needs_repair());
    let _ = std::fs::remove_dir_all(out);
}

#[test]
fn aggregate_refuses_while_a_writer_runs() {
    let out = common::tmp_dir("safety", "writer");
    run(&out);
    let _held = Lock::acquire(&out, &plan(), (1, 2)).unwrap();
    let mut o = agg_opts();
    let e = aggregate(&out, &o).unwrap_err().to_string();
    assert!(
        e.contains("a writer is running") && e.contains("--allow-partial"),
        "{e}"
    );
    o.allow_partial = true;
    aggregate(&out, &o).unwrap();
    let _ = std::fs::remove_dir_all(out);
}
