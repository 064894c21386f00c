//! The sweep runner on real files: bitwise determinism across thread counts and shard splits,
//! resume after an abrupt stop, failed replicas recorded and the sweep going on, the schema and
//! metadata read back with the parquet crate, and an unusable output directory rejected before
//! any work.

use arrow_array::Array;
use arrow_schema::DataType;
use softgrain::io::dataset::status;
use softgrain::io::{DataTable, read};
use softgrain::runner::{Progress, RunError, RunOptions, run_plan};
use softgrain::sweep::Plan;
use std::path::{Path, PathBuf};
use std::process::Command;

const SWEEP: &str = r#"
name = "tiny"
seed = 3
seeds = 2
[scene]
n_membranes = 4
n_points = 12
box = 6.0
eps_l0 = 300.0
[protocol]
p_l0 = [0.0, 15.0, 30.0]
compress = 0.02
[axes]
friction = ["high", "zero"]
pressure_law = ["l0", "area"]
[record]
snapshots_every = 2
"#;

fn tmp(tag: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("softgrain-run-{tag}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    d
}

fn plan() -> Plan {
    Plan::from_str(SWEEP, Path::new("tiny.toml")).unwrap()
}

fn run(out: &Path, threads: usize, shard: Option<(usize, usize)>) -> softgrain::runner::RunReport {
    let mut o = RunOptions::new(out);
    o.threads = threads;
    o.shard = shard;
    o.progress = Progress::Quiet;
    run_plan(&plan(), &o).unwrap()
}

const TIMING: &[&str] = &["wall_time_s", "finished_at"];

/// Every data column of every part file of `a` equals `b`'s, bit for bit (timing aside).
fn assert_same_dataset(a: &Path, b: &Path) {
    for t in DataTable::ALL {
        let fa = read::part_files(a, t).unwrap();
        let fb = read::part_files(b, t).unwrap();
        let names = |v: &Vec<PathBuf>| {
            v.iter()
                .map(|p| p.file_name().unwrap().to_owned())
                .collect::<Vec<_>>()
        };
        assert_eq!(names(&fa), names(&fb), "table {t}: different replica sets");
        for (pa, pb) in fa.iter().zip(&fb) {
            let (ba, bb) = (read::read_table(pa).unwrap(), read::read_table(pb).unwrap());
            assert_eq!(ba.schema(), bb.schema(), "{}: schema", pa.display());
            for (i, f) in ba.schema().fields().iter().enumerate() {
                if TIMING.contains(&f.name().as_str()) {
                    continue;
                }
                let (ca, cb) = (ba.column(i).to_data(), bb.column(i).to_data());
                assert!(
                    ca == cb,
                    "replica {}: table {t}, column {} differs",
                    read::part_id(pa).unwrap(),
                    f.name()
                );
            }
        }
    }
}

#[test]
fn threads_and_shards_give_bitwise_identical_data() {
    let (a, b, c) = (tmp("t1"), tmp("t2"), tmp("sh"));
    let r1 = run(&a, 1, None);
    assert_eq!(
        (r1.done, r1.failed),
        (8, 0),
        "every tiny replica must succeed, or the comparison proves little"
    );
    run(&b, 2, None);
    for i in 0..3 {
        let r = run(&c, 1, Some((i, 3)));
        assert_eq!(r.selected, [3, 3, 2][i]);
    }
    assert_same_dataset(&a, &b);
    assert_same_dataset(&a, &c);
    // rerun: nothing to do, data unchanged
    let r = run(&a, 2, None);
    assert_eq!((r.skipped, r.done, r.failed), (8, 0, 0));
    assert_same_dataset(&a, &b);
    let s = status(&c).unwrap();
    assert_eq!((s.planned, s.pending, s.temporaries), (8, 0, 0));
    for d in [a, b, c] {
        let _ = std::fs::remove_dir_all(d);
    }
}

#[test]
fn an_interrupted_run_resumes_to_the_same_dataset() {
    let dir = tmp("resume");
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
            "--threads",
            "1",
            "--quiet",
            "--stop-after",
            "3",
        ])
        .status()
        .unwrap();
    assert_eq!(killed.code(), Some(3), "the hook exits abruptly");
    assert_eq!(
        read::part_files(&out, DataTable::Replicas).unwrap().len(),
        3
    );
    let s = status(&out).unwrap();
    assert_eq!((s.done + s.failed, s.pending), (3, 5));
    let resumed = Command::new(bin)
        .args([
            "run",
            sweep.to_str().unwrap(),
            "--out",
            out.to_str().unwrap(),
            "--quiet",
        ])
        .output()
        .unwrap();
    assert!(
        resumed.status.success(),
        "{}",
        String::from_utf8_lossy(&resumed.stderr)
    );
    let msg = String::from_utf8_lossy(&resumed.stderr);
    assert!(msg.contains("3 skipped (already written)"), "{msg}");
    let fresh = dir.join("fresh");
    run(&fresh, 2, None);
    assert_same_dataset(&out, &fresh);
    // no partial or temporary file anywhere
    for t in DataTable::ALL {
        for e in std::fs::read_dir(out.join("data").join(t.name())).unwrap() {
            let n = e.unwrap().file_name().to_string_lossy().to_string();
            assert!(
                n.starts_with("part-") && n.ends_with(".parquet"),
                "stray file {n}"
            );
        }
    }
    let _ = std::fs::remove_dir_all(dir);
}

#[test]
fn files_read_back_with_schema_units_and_provenance() {
    let out = tmp("schema");
    let rep = run(&out, 2, None);
    let p = plan();
    let steps = read::part_files(&out, DataTable::Steps).unwrap();
    assert_eq!(steps.len(), 8);
    let b = &read::read_table(&steps[0]).unwrap();
    let sch = b.schema();
    let ty = |n: &str| {
        sch.field_with_name(n)
            .unwrap_or_else(|_| panic!("column {n}"))
            .data_type()
            .clone()
    };
    assert_eq!(ty("p_l0"), DataType::Float64);
    assert_eq!(ty("eps_l0"), DataType::Float64);
    assert_eq!(ty("n_membranes"), DataType::UInt32);
    assert!(matches!(ty("friction"), DataType::Dictionary(_, _)));
    assert!(matches!(ty("stop"), DataType::Dictionary(_, _)));
    assert_eq!(
        sch.field_with_name("f_wall")
            .unwrap()
            .metadata()
            .get("unit")
            .map(String::as_str),
        Some("F")
    );
    assert_eq!(
        sch.field_with_name("box")
            .unwrap()
            .metadata()
            .get("unit")
            .map(String::as_str),
        Some("r0")
    );
    for k in [
        "f_wall",
        "f_wall_left",
        "f_wall_right",
        "f_wall_bottom",
        "f_wall_top",
        "porosity",
        "z",
        "f_contact_mean",
        "residual",
        "relax_steps",
        "stop",
        "f_inflation_net_x",
    ] {
        assert!(sch.field_with_name(k).is_ok(), "steps lacks {k}");
    }
    // 3 inflation records + 2 compression records
    assert_eq!(b.num_rows(), 5);
    let reps = read::part_files(&out, DataTable::Replicas).unwrap();
    let rb = &read::read_table(&reps[0]).unwrap();
    assert_eq!(
        rb.schema()
            .field_with_name("finished_at")
            .unwrap()
            .data_type(),
        &<softgrain::io::schema::Utc as softgrain::io::schema::ColumnType>::data_type()
    );
    let prov = read::file_metadata(&steps[0], "softgrain.provenance")
        .unwrap()
        .expect("provenance");
    let v: serde_json::Value = serde_json::from_str(&prov).unwrap();
    assert_eq!(v["plan_hash"], p.hash.as_str());
    assert_eq!(v["replica_id"], read::part_id(&steps[0]).unwrap().as_str());
    assert!(v["scene"]["eps_l0"].as_f64() == Some(300.0));
    assert!(v["git_commit"].is_string() && v["engine_version"].is_string());
    // zstd-compressed
    let f = std::fs::File::open(&steps[0]).unwrap();
    let meta = parquet::file::reader::SerializedFileReader::new(f).unwrap();
    use parquet::file::reader::FileReader;
    assert_eq!(
        meta.metadata().row_group(0).column(0).compression(),
        parquet::basic::Compression::ZSTD(Default::default())
    );
    // the manifest knows every replica
    let m: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("_manifest.json")).unwrap())
            .unwrap();
    assert_eq!(m["n_replicas"], 8);
    assert_eq!(m["pending"], 0);
    assert_eq!(
        m["done"].as_u64().unwrap() + m["failed"].as_u64().unwrap(),
        8
    );
    assert_eq!(rep.done + rep.failed, 8);
    let _ = std::fs::remove_dir_all(out);
}

#[test]
fn failed_replicas_are_recorded_and_the_sweep_goes_on() {
    // law area with E = 60 and n = 12 bursts at P*l0 = 2 E tan(pi/12) = 32.2: replicas with
    // law area fail at P*l0 = 40 and keep their two finished records, flagged
    let text = SWEEP
        .replace("eps_l0 = 300.0", "eps_l0 = 60.0\ncontact_range = 1.5")
        .replace("box = 6.0", "box = 12.0")
        .replace("p_l0 = [0.0, 15.0, 30.0]", "p_l0 = [0.0, 15.0, 40.0]");
    let p = Plan::from_str(&text, Path::new("burst.toml")).unwrap();
    assert!(
        p.warnings.iter().any(|w| w.contains("bursts")),
        "{:?}",
        p.warnings
    );
    let out = tmp("burst");
    let mut o = RunOptions::new(&out);
    o.progress = Progress::Quiet;
    let r = run_plan(&p, &o).unwrap();
    assert_eq!((r.done, r.failed), (4, 4));
    let s = status(&out).unwrap();
    assert_eq!((s.done, s.failed, s.pending), (4, 4, 0));
    assert!(s.failures.iter().all(|(_, stop)| stop == "burst"));
    for f in read::part_files(&out, DataTable::Steps).unwrap() {
        let b = &read::read_table(&f).unwrap();
        let failed = b.column_by_name("replica_failed").unwrap();
        let failed = failed
            .as_any()
            .downcast_ref::<arrow_array::BooleanArray>()
            .unwrap();
        let law = softgrain::io::schema::texts(b.column_by_name("pressure_law").unwrap().as_ref())
            .unwrap()[0]
            .clone();
        assert_eq!(failed.value(0), law == "area");
        if law == "area" {
            assert_eq!(b.num_rows(), 2, "records before the burst are kept");
        }
        let res = b
            .column_by_name("residual")
            .unwrap()
            .as_any()
            .downcast_ref::<arrow_array::Float64Array>()
            .unwrap();
        assert!(res.iter().all(|x| x.unwrap().is_finite()));
    }
    let _ = std::fs::remove_dir_all(out);
}

#[test]
fn unusable_output_directory_is_an_error_before_any_work() {
    let base = tmp("unwritable");
    std::fs::create_dir_all(&base).unwrap();
    let file = base.join("a-file");
    std::fs::write(&file, b"x").unwrap();
    let mut o = RunOptions::new(file.join("out"));
    o.progress = Progress::Quiet;
    let e = run_plan(&plan(), &o).unwrap_err();
    assert!(matches!(e, RunError::Unwritable { .. }), "{e}");
    assert!(
        e.to_string().contains("not writable") && e.to_string().contains("nothing was run"),
        "{e}"
    );
    let _ = std::fs::remove_dir_all(base);
}
