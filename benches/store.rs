//! Dataset benchmark: prints a table. Run with `cargo bench --bench store` (about 2 minutes).
//!
//! Runs `sweeps/bench-ensemble.toml` (2000 cheap replicas) into a scratch directory with 2
//! threads, then again as 4 shards one after another (the multi-file case of a cluster run),
//! and reports the run time, the share of CPU time spent staging and compacting, and the files
//! per table (also after `softgrain compact --merge` of the shards); then, when python3 with pandas, Polars and DuckDB is there, the read time of
//! every table against a one-file copy (`benches/readers.py`).

use softgrain::io::DataTable;
use softgrain::runner::{Progress, RunOptions, run_plan};
use softgrain::sweep::Plan;
use std::path::Path;

fn files(out: &Path, t: DataTable) -> usize {
    std::fs::read_dir(out.join("data").join(t.name()))
        .map(|rd| {
            rd.filter_map(Result::ok)
                .filter(|e| e.file_name().to_string_lossy().ends_with(".parquet"))
                .count()
        })
        .unwrap_or(0)
}

fn copy_dir(from: &Path, to: &Path) {
    std::fs::create_dir_all(to).unwrap();
    for e in std::fs::read_dir(from).unwrap() {
        let e = e.unwrap();
        let dest = to.join(e.file_name());
        if e.file_type().unwrap().is_dir() {
            copy_dir(&e.path(), &dest);
        } else {
            std::fs::copy(e.path(), dest).unwrap();
        }
    }
}

fn main() {
    let sweep = Path::new(env!("CARGO_MANIFEST_DIR")).join("sweeps/bench-ensemble.toml");
    let plan = Plan::from_file(&sweep).expect("the bench sweep is valid");
    let base = std::env::temp_dir().join(format!("softgrain-bench-store-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&base);
    println!(
        "| dataset | replicas | wall time | simulation (CPU s) | staging (CPU s) | compaction (s) | I/O share | files per table |"
    );
    println!("|---|---|---|---|---|---|---|---|");
    let mut dirs = Vec::new();
    for (name, shards) in [("one-run", 1usize), ("four-shards", 4)] {
        let out = base.join(name);
        let (mut wall, mut sim, mut write, mut compact, mut n) = (0.0, 0.0, 0.0, 0.0, 0);
        for i in 0..shards {
            let mut o = RunOptions::new(&out);
            o.threads = 2;
            o.progress = Progress::Quiet;
            o.shard = (shards > 1).then_some((i, shards));
            let r = run_plan(&plan, &o).expect("bench sweep runs");
            wall += r.wall_s;
            sim += r.sim_s;
            write += r.write_s;
            compact += r.compact_s;
            n += r.done + r.failed;
        }
        let per: Vec<String> = DataTable::ALL
            .iter()
            .filter(|t| files(&out, **t) > 0)
            .map(|t| format!("{t} {}", files(&out, *t)))
            .collect();
        println!(
            "| {name} | {n} | {wall:.1} s | {sim:.1} | {write:.2} | {compact:.2} | {:.2}% | {} |",
            100.0 * (write + compact) / (sim + write + compact),
            per.join(", ")
        );
        dirs.push(out.clone());
        if shards > 1 {
            // what a cluster run ends with: `softgrain compact --merge` after the shards
            let merged = base.join("four-shards-merged");
            copy_dir(&out, &merged);
            let r = softgrain::runner::compact_dataset(&merged, true).expect("compacts");
            println!(
                "| four-shards, then `compact --merge` | {n} | {:.1} s more | | | {:.2} | | {} |",
                r.wall_s,
                r.wall_s,
                DataTable::ALL
                    .iter()
                    .filter(|t| files(&merged, **t) > 0)
                    .map(|t| format!("{t} {}", files(&merged, *t)))
                    .collect::<Vec<_>>()
                    .join(", ")
            );
            dirs.push(merged);
        }
    }
    println!();
    let py = std::process::Command::new("python3")
        .arg(Path::new(env!("CARGO_MANIFEST_DIR")).join("benches/readers.py"))
        .args(&dirs)
        .status();
    if !py.is_ok_and(|s| s.success()) {
        println!("(reader timings need python3 with pandas, polars, pyarrow and duckdb)");
    }
    let _ = std::fs::remove_dir_all(&base);
}
