//! Aggregation benchmark: prints a table. Run with `cargo bench --bench aggregate` (about 25
//! minutes on 2 cores the first time, most of it simulating the datasets; about 2 minutes once
//! they exist).
//!
//! Runs `sweeps/demo.toml`, `sweeps/bench-ensemble.toml` and `sweeps/bench-inflation.toml` into
//! `target/bench-data/<sweep>` (kept between runs: `run` skips finished replicas), then times
//! `softgrain aggregate DIR --quiet` with default settings on each, as a separate process whose
//! peak memory it reports (from the command's summary line), against the targets: 20 s for the
//! demo, 60 s for each of the others. `BENCH_SWEEPS=demo,bench-ensemble` picks sweeps;
//! `BENCH_ROUNDS=3` aggregates each dataset that many times (median wall time).

use softgrain::runner::{Progress, RunOptions, run_plan};
use softgrain::sweep::Plan;
use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::Instant;

fn main() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let data = root.join("target").join("bench-data");
    let wanted: Option<Vec<String>> = std::env::var("BENCH_SWEEPS")
        .ok()
        .map(|s| s.split(',').map(|x| x.trim().to_string()).collect());
    let rounds: usize = std::env::var("BENCH_ROUNDS")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(1)
        .max(1);
    let bin = PathBuf::from(env!("CARGO_BIN_EXE_softgrain"));
    let mut rows = Vec::new();
    for (name, target) in [
        ("demo", 20.0),
        ("bench-ensemble", 60.0),
        ("bench-inflation", 60.0),
    ] {
        if wanted
            .as_ref()
            .is_some_and(|w| !w.iter().any(|x| x == name))
        {
            continue;
        }
        let sweep = root.join("sweeps").join(format!("{name}.toml"));
        let plan = Plan::from_file(&sweep).expect("the bench sweeps are valid");
        let out = data.join(name);
        let mut o = RunOptions::new(&out);
        o.progress = Progress::Log;
        o.log_interval = std::time::Duration::from_secs(60);
        let t = Instant::now();
        let r = run_plan(&plan, &o).expect("bench sweep runs");
        eprintln!(
            "{name}: {} replicas done ({} already), {:.0} s",
            r.done + r.skipped,
            r.skipped,
            t.elapsed().as_secs_f64()
        );
        let mut walls = Vec::new();
        let mut summary = String::new();
        for _ in 0..rounds {
            let t = Instant::now();
            let res = Command::new(&bin)
                .arg("aggregate")
                .arg(&out)
                .arg("--quiet")
                .output()
                .expect("softgrain runs");
            walls.push(t.elapsed().as_secs_f64());
            assert!(
                res.status.success(),
                "aggregate failed: {}",
                String::from_utf8_lossy(&res.stderr)
            );
            summary = String::from_utf8_lossy(&res.stderr).to_string();
        }
        walls.sort_by(f64::total_cmp);
        let wall = walls[walls.len() / 2];
        let field = |before: &str, after: &str| -> String {
            summary
                .split(after)
                .next()
                .and_then(|s| s.rsplit(before).next())
                .map(|s| s.trim().to_string())
                .unwrap_or_else(|| "?".into())
        };
        let contacts = field("),", "contacts (");
        let memory = summary
            .split("peak memory")
            .nth(1)
            .map(|s| s.trim().to_string())
            .unwrap_or_else(|| "?".into());
        rows.push(format!(
            "| {name} | {} | {contacts} | {wall:.1} s | {memory} | {target:.0} s | {} |",
            plan.replicas.len(),
            if wall <= target { "met" } else { "missed" }
        ));
    }
    println!("| dataset | replicas | contacts | aggregate wall time | peak memory | target | |");
    println!("|---|---|---|---|---|---|---|");
    for r in rows {
        println!("{r}");
    }
}
