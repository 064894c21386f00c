//! Pore-space benchmark: accuracy of `pore_open_fraction` against the grid spacing, and the
//! cost of one analysis. Run with `cargo bench --bench pores` (`-- --quick`: one friction,
//! every other pressure).
//!
//! Scenes: the first seed of each friction of `sweeps/open-channels.toml` (N = 36, n = 32,
//! E = 300, probe 0.05 r0), inflated through P*l0 = 0..56. At every record the open fraction is
//! computed at the default spacing (R / 6) and at R / 8 and R / 16 (R = (d_c + w) / 2; R / 16 is
//! the finest grid within the analysis's cell limit for this box). The table gives each value's
//! relative difference from the R / 16 one and the wall time of one analysis, single-threaded.

use softgrain::channels::{analyse, analyse_on_grid};
use softgrain::protocol::run_replica;
use softgrain::sweep::Plan;
use std::time::Instant;

fn main() {
    let quick = std::env::args().any(|a| a == "--quick");
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("sweeps/open-channels.toml");
    let text = std::fs::read_to_string(&path).expect("sweeps/open-channels.toml");
    let plan = Plan::from_str(&text, &path).expect("a valid sweep");
    let mut frictions = Vec::new();
    println!(
        "{:>8} {:>6} {:>10} {:>10} {:>10} {:>9} {:>9} {:>8} {:>8}",
        "friction",
        "P*l0",
        "default",
        "open R/8",
        "open R/16",
        "err dflt",
        "err R/8",
        "ms dflt",
        "ms R/16"
    );
    let mut worst: f64 = 0.0;
    for job in &plan.replicas {
        if job.seed_index != 0 || frictions.contains(&job.scene.friction) {
            continue;
        }
        if quick && !frictions.is_empty() {
            break;
        }
        frictions.push(job.scene.friction);
        let mut protocol = job.protocol.clone();
        if quick {
            protocol.schedule = protocol.schedule.iter().step_by(2).copied().collect();
        }
        let (dc, w) = (job.scene.dc(), 0.05 * job.scene.r0);
        let r = 0.5 * (dc + w);
        run_replica(&job.scene, &protocol, &job.relax, |rec, pack| {
            let t = Instant::now();
            let c4 = analyse(pack, dc, w, &[]);
            let ms4 = t.elapsed().as_secs_f64() * 1e3;
            let c8 = analyse_on_grid(pack, dc, w, &[], r / 8.0);
            let t = Instant::now();
            let c16 = analyse_on_grid(pack, dc, w, &[], r / 16.0);
            let ms16 = t.elapsed().as_secs_f64() * 1e3;
            let rel = |f: f64| (f - c16.open_fraction) / c16.open_fraction;
            worst = worst.max(rel(c4.open_fraction).abs());
            println!(
                "{:>8} {:>6.1} {:>10.5} {:>10.5} {:>10.5} {:>8.2}% {:>8.2}% {:>8.2} {:>8.1}",
                format!("{:?}", job.scene.friction).to_lowercase(),
                rec.p_l0,
                c4.open_fraction,
                c8.open_fraction,
                c16.open_fraction,
                100.0 * rel(c4.open_fraction),
                100.0 * rel(c8.open_fraction),
                ms4,
                ms16
            );
        })
        .expect("the scene runs");
    }
    println!(
        "largest |err| at the default spacing: {:.2}%",
        100.0 * worst
    );
}
