//! What scripts and schedulers rely on: exit codes of `run` and `status` (complete, failed,
//! pending, damaged), `status --json`, shards from Slurm's array variables (arrays that would
//! skip shards refused), errors printed once with control characters escaped, `run` naming the
//! next commands, completions and the version.

use crate::common;

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

const SWEEP: &str = r#"
name = "codes"
description = "exit codes"
seed = 3
seeds = 2
[scene]
n_membranes = 4
n_points = 12
box = 12.0
eps_l0 = 60.0
contact_range = 1.5
[protocol]
p_l0 = [0.0, 15.0, 40.0]
[axes]
pressure_law = ["l0", "area"]
"#;

fn bin() -> Command {
    let mut c = Command::new(env!("CARGO_BIN_EXE_softgrain"));
    for v in [
        "SLURM_ARRAY_TASK_ID",
        "SLURM_ARRAY_TASK_COUNT",
        "SLURM_ARRAY_TASK_MIN",
        "SLURM_ARRAY_TASK_MAX",
        "SLURM_ARRAY_TASK_STEP",
        "SLURM_CPUS_PER_TASK",
    ] {
        c.env_remove(v);
    }
    c
}

fn sweep(dir: &Path, text: &str) -> PathBuf {
    let p = dir.join("sweep.toml");
    std::fs::write(&p, text).unwrap();
    p
}

fn code(o: &Output) -> i32 {
    o.status.code().expect("exited")
}

fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).to_string()
}

fn status_json(out: &Path) -> (i32, serde_json::Value) {
    let o = bin().args(["status", "--json"]).arg(out).output().unwrap();
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).expect("one JSON object");
    (code(&o), v)
}

#[test]
fn run_and_status_exit_codes_say_complete_pending_failed_and_damaged() {
    let d = common::new_dir("codes", "status");
    // the area-law replicas burst at P*l0 = 40 (E = 60, n = 12): 2 done, 2 failed
    let s = sweep(&d, SWEEP);
    let out = d.join("burst");
    // shard 0 of 2 first: the other shard's replicas are pending
    let o = bin()
        .arg("run")
        .arg(&s)
        .arg("--out")
        .arg(&out)
        .args(["--shard", "0/2", "--quiet"])
        .output()
        .unwrap();
    let (c, v) = status_json(&out);
    assert_eq!(v["pending"], 2, "{v}");
    assert_eq!(v["pending_ids"].as_array().unwrap().len(), 2);
    assert_eq!(v["complete"], false);
    // shard 0 (plan indices 0 and 2) holds one replica of each law: one failed
    assert_eq!(code(&o), 10, "{}", stderr(&o));
    assert_eq!(c, 10, "failed outranks pending: {v}");
    let o = bin()
        .arg("run")
        .arg(&s)
        .arg("--out")
        .arg(&out)
        .args(["--shard", "1/2"])
        .output()
        .unwrap();
    assert_eq!(code(&o), 10);
    assert!(stderr(&o).contains("failed"), "{}", stderr(&o));
    let (c, v) = status_json(&out);
    assert_eq!(c, 10);
    assert_eq!(
        (v["done"].as_u64(), v["failed"].as_u64()),
        (Some(2), Some(2))
    );
    let failures = v["failures"].as_array().unwrap();
    assert!(failures.iter().all(|f| f["stop"] == "burst"), "{v}");
    assert_eq!(v["exit_code"], 10);
    // a rerun with nothing to run still holds the failed replicas: 10, and the results are
    // made from the done ones, the last line naming the report
    let o = bin()
        .arg("run")
        .arg(&s)
        .arg("--out")
        .arg(&out)
        .output()
        .unwrap();
    assert_eq!(code(&o), 10, "{}", stderr(&o));
    let err = stderr(&o);
    assert!(
        err.contains("2 replicas of this run are written with status failed (0 by this run)"),
        "{err}"
    );
    assert_eq!(
        err.lines().last(),
        Some(format!("[softgrain] report: {}", out.join("report.html").display()).as_str()),
        "{err}"
    );
    assert!(out.join("agg").join("tail_fits.parquet").is_file());
    // --retry-failed runs them again: a failure is deterministic, so they fail the same way
    let o = bin()
        .arg("run")
        .arg(&s)
        .arg("--out")
        .arg(&out)
        .args(["--retry-failed", "--data-only"])
        .output()
        .unwrap();
    assert_eq!(code(&o), 10, "{}", stderr(&o));
    assert!(
        stderr(&o).contains("0 done, 2 failed, 2 skipped"),
        "{}",
        stderr(&o)
    );
    let (c, v2) = status_json(&out);
    assert_eq!((c, &v2["failures"]), (10, &v["failures"]), "{v2}");

    // a complete dataset: 0, and `run` names the next commands
    let good = SWEEP.replace(
        "pressure_law = [\"l0\", \"area\"]",
        "pressure_law = [\"l0\"]",
    );
    let s2 = sweep(&common::new_dir("codes", "good"), &good);
    let out2 = d.join("good");
    let o = bin()
        .arg("run")
        .arg(&s2)
        .arg("--out")
        .arg(&out2)
        .args(["--log-every", "30"])
        .output()
        .unwrap();
    assert_eq!(code(&o), 0, "{}", stderr(&o));
    assert!(
        stderr(&o)
            .lines()
            .last()
            .is_some_and(|l| l.starts_with("[softgrain] report: ")),
        "{}",
        stderr(&o)
    );
    let (c, v) = status_json(&out2);
    assert_eq!((c, v["complete"].as_bool()), (0, Some(true)), "{v}");
    // pending only: a plan with more seeds
    let more = good.replace("seeds = 2", "seeds = 3");
    std::fs::write(&s2, &more).unwrap();
    let o = bin()
        .args(["slurm"])
        .arg(&s2)
        .arg("--out")
        .arg(&out2)
        .args(["--shards", "2"])
        .output()
        .unwrap();
    assert_eq!(code(&o), 0, "{}", stderr(&o));
    let (c, v) = status_json(&out2);
    assert_eq!((c, v["pending"].as_u64()), (11, Some(1)), "{v}");
    // damaged: a data file cut short
    let data = out2.join("data").join("steps");
    let f = std::fs::read_dir(&data)
        .unwrap()
        .map(|e| e.unwrap().path())
        .find(|p| {
            p.file_name()
                .is_some_and(|n| n.to_string_lossy().starts_with("part-"))
        })
        .expect("a compacted steps file");
    let bytes = std::fs::read(&f).unwrap();
    std::fs::write(&f, &bytes[..bytes.len() / 2]).unwrap();
    let (c, v) = status_json(&out2);
    assert_eq!(c, 12, "{v}");
    let _ = std::fs::remove_dir_all(&d);
}

#[test]
fn shards_come_from_the_array_and_gapped_arrays_are_refused() {
    let d = common::new_dir("codes", "array");
    let good = SWEEP.replace(
        "pressure_law = [\"l0\", \"area\"]",
        "pressure_law = [\"l0\"]",
    );
    let good = good.replace("seeds = 2", "seeds = 4");
    let s = sweep(&d, &good);
    let out = d.join("out");
    let task = |id: usize, count: usize, min: usize, max: usize, step: usize| {
        bin()
            .arg("run")
            .arg(&s)
            .arg("--out")
            .arg(&out)
            .args(["--quiet", "--array-shards", &count.to_string()])
            .env("SLURM_ARRAY_TASK_ID", id.to_string())
            .env("SLURM_ARRAY_TASK_COUNT", count.to_string())
            .env("SLURM_ARRAY_TASK_MIN", min.to_string())
            .env("SLURM_ARRAY_TASK_MAX", max.to_string())
            .env("SLURM_ARRAY_TASK_STEP", step.to_string())
            .env("SLURM_CPUS_PER_TASK", "1")
            .output()
            .unwrap()
    };
    // --array=1-2 runs shards 0 and 1 of 2: complete
    for id in [1, 2] {
        let o = task(id, 2, 1, 2, 1);
        assert_eq!(code(&o), 0, "{}", stderr(&o));
    }
    let (c, v) = status_json(&out);
    assert_eq!(c, 0, "{v}");
    // a list 0,2 (count 2, min 0, max 2, step 1) has gaps: refused, nothing run
    let out_gap = d.join("gap");
    let o = bin()
        .arg("run")
        .arg(&s)
        .arg("--out")
        .arg(&out_gap)
        .env("SLURM_ARRAY_TASK_ID", "2")
        .env("SLURM_ARRAY_TASK_COUNT", "2")
        .env("SLURM_ARRAY_TASK_MIN", "0")
        .env("SLURM_ARRAY_TASK_MAX", "2")
        .env("SLURM_ARRAY_TASK_STEP", "1")
        .output()
        .unwrap();
    assert_eq!(code(&o), 1);
    assert!(stderr(&o).contains("gaps"), "{}", stderr(&o));
    assert!(!out_gap.join("_plan.json").exists());
    // a task id without the count does not run every replica
    let o = bin()
        .arg("run")
        .arg(&s)
        .arg("--out")
        .arg(&out_gap)
        .env("SLURM_ARRAY_TASK_ID", "1")
        .output()
        .unwrap();
    assert_eq!(code(&o), 1);
    assert!(
        stderr(&o).contains("SLURM_ARRAY_TASK_COUNT"),
        "{}",
        stderr(&o)
    );
    assert!(!out_gap.join("_plan.json").exists());
    let _ = std::fs::remove_dir_all(&d);
}

#[test]
fn errors_once_controls_escaped_completions_and_version() {
    let d = common::new_dir("codes", "cli");
    // an OS error is said once
    let o = bin()
        .args(["status"])
        .arg(d.join("missing"))
        .output()
        .unwrap();
    assert_eq!(code(&o), 1);
    let e = stderr(&o);
    assert_eq!(e.lines().count(), 1, "{e}");
    assert_eq!(e.matches("No such file or directory").count(), 1, "{e}");
    // a name with an escape sequence reaches the terminal escaped
    let s = sweep(
        &d,
        &SWEEP
            .replace("name = \"codes\"", "name = \"evil\\u001b[2J\"")
            .replace(
                "pressure_law = [\"l0\", \"area\"]",
                "pressure_law = [\"l0\"]",
            ),
    );
    let o = bin().arg("plan").arg(&s).output().unwrap();
    let text = String::from_utf8_lossy(&o.stdout).to_string() + &stderr(&o);
    assert!(!text.contains('\u{1b}'), "{text:?}");
    // completions for bash name the subcommands
    let o = bin().args(["completions", "bash"]).output().unwrap();
    assert_eq!(code(&o), 0);
    let c = String::from_utf8_lossy(&o.stdout);
    assert!(c.contains("aggregate") && c.contains("slurm"), "{c}");
    // the version names the build commit
    let o = bin().arg("--version").output().unwrap();
    assert!(String::from_utf8_lossy(&o.stdout).contains("commit"));
    // a bad number is a usage error naming the flag
    let o = bin()
        .args(["aggregate", "x", "--log-every", "1e300"])
        .output()
        .unwrap();
    assert_eq!(code(&o), 2);
    assert!(stderr(&o).contains("--log-every"), "{}", stderr(&o));
    let _ = std::fs::remove_dir_all(&d);
}
