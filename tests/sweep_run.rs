//! The sweep runner on real files: bitwise determinism across thread counts and shard splits,
//! resume after an abrupt stop, failed replicas recorded and the sweep going on, the schema and
//! metadata read back with the parquet crate, and an unusable output directory rejected before
//! any work.

use crate::common;

use arrow_array::Array;
use arrow_schema::DataType;
use softgrain::io::dataset::{Dataset, status};
use softgrain::io::store::{Verify, read_replica_batch};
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

/// Every replica's rows of every table in `a` equal those in `b`, bit for bit (timing aside),
/// whatever files hold them.
fn assert_same_dataset(a: &Path, b: &Path) {
    let (da, db) = (
        Dataset::open(a, Verify::Full).unwrap(),
        Dataset::open(b, Verify::Full).unwrap(),
    );
    for j in &da.plan.replicas {
        assert_eq!(
            da.state(j).status(),
            db.state(j).status(),
            "replica {}: status",
            j.id
        );
        for t in DataTable::ALL {
            let ba = read_replica_batch(a, &da.state, j, &da.plan.name, t).unwrap();
            let bb = read_replica_batch(b, &db.state, j, &db.plan.name, t).unwrap();
            let (Some(ba), Some(bb)) = (ba, bb) else {
                continue;
            };
            assert_eq!(
                ba.schema(),
                bb.schema(),
                "replica {}: table {t} schema",
                j.id
            );
            for (i, f) in ba.schema().fields().iter().enumerate() {
                if TIMING.contains(&f.name().as_str()) {
                    continue;
                }
                let (ca, cb) = (ba.column(i).to_data(), bb.column(i).to_data());
                assert!(
                    ca == cb,
                    "replica {}: table {t}, column {} differs",
                    j.id,
                    f.name()
                );
            }
        }
    }
}

/// The visible data files of a table.
fn files(out: &Path, t: DataTable) -> Vec<PathBuf> {
    let mut v: Vec<PathBuf> = std::fs::read_dir(out.join("data").join(t.name()))
        .unwrap()
        .map(|e| e.unwrap().path())
        // the part files (every table directory also holds its zero-row schema.parquet)
        .filter(|p| {
            p.file_name()
                .unwrap()
                .to_string_lossy()
                .starts_with("part-")
        })
        .collect();
    v.sort();
    v
}

#[test]
fn threads_and_shards_give_bitwise_identical_data() {
    let (a, b, c) = (
        common::tmp_dir("run", "t1"),
        common::tmp_dir("run", "t2"),
        common::tmp_dir("run", "sh"),
    );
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
    let s = status(&c, Verify::Full).unwrap();
    assert_eq!((s.planned, s.pending, s.temporaries), (8, 0, 0));
    assert!(s.damaged.is_empty() && s.foreign.is_empty(), "{s:?}");
    // each shard compacted its replicas: one file per table and shard, not one per replica
    for t in [DataTable::Steps, DataTable::Replicas] {
        assert_eq!(files(&a, t).len(), 1, "{t}");
        assert_eq!(files(&c, t).len(), 3, "{t}");
    }
    for d in [a, b, c] {
        let _ = std::fs::remove_dir_all(d);
    }
}

#[test]
fn an_interrupted_run_resumes_to_the_same_dataset() {
    let dir = common::tmp_dir("run", "resume");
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
            "--data-only",
            "--stop-after",
            "3",
        ])
        .status()
        .unwrap();
    assert_eq!(killed.code(), Some(3), "the hook exits abruptly");
    // the three finished replicas are staged (a killed run compacts nothing), none visible
    assert!(files(&out, DataTable::Replicas).is_empty());
    let s = status(&out, Verify::Full).unwrap();
    assert_eq!((s.done + s.failed, s.pending, s.staged), (3, 5, 3));
    let resumed = Command::new(bin)
        .args([
            "run",
            sweep.to_str().unwrap(),
            "--out",
            out.to_str().unwrap(),
            "--quiet",
            "--data-only",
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
    // no partial or temporary file anywhere, nothing left in staging
    for t in DataTable::ALL {
        for e in std::fs::read_dir(out.join("data").join(t.name())).unwrap() {
            let n = e.unwrap().file_name().to_string_lossy().to_string();
            assert!(
                (n.starts_with("part-") && n.ends_with(".parquet")) || n == "schema.parquet",
                "stray file {n}"
            );
        }
    }
    assert_eq!(std::fs::read_dir(out.join("_staging")).unwrap().count(), 0);
    let _ = std::fs::remove_dir_all(dir);
}

#[test]
fn files_read_back_with_schema_units_and_provenance() {
    let out = common::tmp_dir("run", "schema");
    let rep = run(&out, 2, None);
    let p = plan();
    let steps = files(&out, DataTable::Steps);
    assert_eq!(steps.len(), 1, "one compacted file");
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
    assert_eq!(ty("n_membranes"), DataType::Int32);
    assert_eq!(ty("step"), DataType::Int32);
    assert_eq!(ty("relax_steps"), DataType::Int64);
    assert_eq!(ty("replica_id"), DataType::Utf8);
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
    // 3 inflation records + 4 compression records (strain ±dL/L and ±dL/2L), 8 replicas
    assert_eq!(b.num_rows(), 7 * 8);
    let reps = files(&out, DataTable::Replicas);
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
    assert_eq!(v["table"], "steps");
    assert_eq!(v["replicas"], 8);
    assert!(v["git_commit"].is_string() && v["engine_version"].is_string());
    // the data dictionary ships with the dataset
    let d: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("_schema.json")).unwrap()).unwrap();
    let cols = d["tables"]["data/steps"]["columns"].as_array().unwrap();
    let f_wall = cols.iter().find(|c| c["name"] == "f_wall").unwrap();
    assert_eq!(f_wall["unit"], "F");
    assert!(f_wall["doc"].as_str().unwrap().contains("wall force"));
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
    let out = common::tmp_dir("run", "burst");
    let mut o = RunOptions::new(&out);
    o.progress = Progress::Quiet;
    let r = run_plan(&p, &o).unwrap();
    assert_eq!((r.done, r.failed), (4, 4));
    let s = status(&out, Verify::Full).unwrap();
    assert_eq!((s.done, s.failed, s.pending), (4, 4, 0));
    assert!(s.failures.iter().all(|(_, stop)| stop == "burst"));
    let ds = Dataset::open(&out, Verify::Full).unwrap();
    for j in &ds.plan.replicas {
        let b = &read_replica_batch(&out, &ds.state, j, &ds.plan.name, DataTable::Steps)
            .unwrap()
            .unwrap();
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
    let base = common::tmp_dir("run", "unwritable");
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

/// A dataset of another physics version is never mixed with this one's: `run` into it,
/// `status` and `aggregate` of it refuse, naming the version, and leave it as it was.
#[test]
fn a_dataset_of_another_physics_version_is_refused() {
    let out = common::tmp_dir("run", "oldversion");
    run(&out, 1, None);
    // a plan as version 5 wrote it: no physics_version field
    let p = out.join("_plan.json");
    let mut v: serde_json::Value = serde_json::from_slice(&std::fs::read(&p).unwrap()).unwrap();
    v.as_object_mut().unwrap().remove("physics_version");
    std::fs::write(&p, serde_json::to_vec(&v).unwrap()).unwrap();
    let before = std::fs::read(&p).unwrap();
    let mut o = RunOptions::new(&out);
    o.progress = Progress::Quiet;
    let e = run_plan(&plan(), &o).unwrap_err().to_string();
    assert!(e.contains("physics version 5 or earlier"), "{e}");
    let e = status(&out, Verify::Quick).unwrap_err().to_string();
    assert!(e.contains("physics version 5 or earlier"), "{e}");
    let e = softgrain::aggregate::aggregate(&out, &Default::default())
        .unwrap_err()
        .to_string();
    assert!(e.contains("physics version 5 or earlier"), "{e}");
    assert_eq!(std::fs::read(&p).unwrap(), before);
    let _ = std::fs::remove_dir_all(out);
}
