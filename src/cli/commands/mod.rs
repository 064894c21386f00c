//! One handler per subcommand: convert the raw arguments into validated library options, call
//! the library, print. Nothing here computes results. One file per group of subcommands; the
//! helpers they share are here.

mod analysis;
mod pictures;
mod plan;
mod run;
mod scene;
mod status;

pub use analysis::{accuracy, aggregate, fit, schema};
pub use pictures::{movie, plot, render, report};
pub use plan::plan;
pub use run::{results, run, slurm};
pub use scene::scene;
pub use status::{compact, status};

use crate::aggregate::fit::{FitSpec, ValidFitSpec};
use crate::cli::args::FitArgs;
use crate::sweep::Plan;
use anyhow::Result;
use std::path::Path;

impl FitArgs {
    /// The checked fit specification.
    pub fn spec(&self) -> Result<ValidFitSpec> {
        Ok(FitSpec {
            cuts: self.f_min.clone(),
            ks_min_cut: !self.no_ks_cut,
            min_tail: self.min_tail,
            n_boot: self.n_boot,
            boot_exceed: self.boot_exceed,
            n_cluster_boot: self.n_cluster_boot,
            seed: self.seed,
        }
        .check()?)
    }
}

fn load_plan(sweep: Option<&Path>) -> Result<Plan> {
    Ok(match sweep {
        Some(p) => Plan::from_file(p)?,
        None => Plan::demo(),
    })
}

/// This process's peak resident memory (`VmHWM` of /proc/self/status), as `71 MB`.
fn peak_memory() -> String {
    std::fs::read_to_string("/proc/self/status")
        .ok()
        .and_then(|s| {
            s.lines()
                .find_map(|l| l.strip_prefix("VmHWM:"))
                .and_then(|v| v.trim().trim_end_matches("kB").trim().parse::<u64>().ok())
        })
        .map_or_else(|| "unknown".into(), |kb| format!("{} MB", kb / 1024))
}

fn human_secs(s: f64) -> String {
    if s < 120.0 {
        format!("{s:.0} s")
    } else if s < 7200.0 {
        format!("{:.1} min", s / 60.0)
    } else {
        format!("{:.1} h", s / 3600.0)
    }
}
