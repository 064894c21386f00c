//! Sweep-engine benchmark: prints a table. Run with `cargo bench --bench sweep`.
//!
//! Runs the built-in demo sweep with 1 thread, and with 2 threads both in plan order and
//! longest-expected-first (the default), into scratch directories and reports replicas per
//! second, the speed-up, and the share of CPU time spent staging and compacting the data.

use softgrain::runner::{Progress, RunOptions, Schedule, run_plan};
use softgrain::sweep::Plan;

fn main() {
    let plan = Plan::demo();
    let base = std::env::temp_dir().join(format!("softgrain-bench-sweep-{}", std::process::id()));
    let mut rows = Vec::new();
    for (threads, schedule) in [
        (1usize, Schedule::LongestFirst),
        (2, Schedule::PlanOrder),
        (2, Schedule::LongestFirst),
    ] {
        let out = base.join(format!("t{threads}-{schedule:?}"));
        let _ = std::fs::remove_dir_all(&out);
        let mut o = RunOptions::new(&out);
        o.threads = threads;
        o.schedule = schedule;
        o.progress = Progress::Quiet;
        let r = run_plan(&plan, &o).expect("demo sweep runs");
        let n = (r.done + r.failed) as f64;
        rows.push((
            threads,
            schedule,
            n,
            r.wall_s,
            n / r.wall_s,
            100.0 * (r.write_s + r.compact_s) / (r.sim_s + r.write_s + r.compact_s),
            r.point_steps as f64 / r.wall_s,
        ));
        eprintln!("{threads} thread(s), {schedule:?}: {:.1} s", r.wall_s);
    }
    let _ = std::fs::remove_dir_all(&base);
    println!(
        "| threads | order | replicas | wall time | replicas/s | speed-up | I/O share of CPU time | point-steps/s |"
    );
    println!("|---|---|---|---|---|---|---|---|");
    let r1 = rows[0].4;
    for (t, order, n, w, rps, pq, ps) in rows {
        let order = match order {
            Schedule::LongestFirst => "longest first",
            Schedule::PlanOrder => "plan order",
        };
        println!(
            "| {t} | {order} | {n} | {w:.1} s | {rps:.4} | {:.2}x | {pq:.2}% | {ps:.3e} |",
            rps / r1
        );
    }
}
