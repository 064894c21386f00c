//! `softgrain compact`: finish interrupted commits, compact what is staged, merge commits.

use super::{RunError, compact_selection, provenance};
use crate::io::dataset::write_manifest;
use crate::io::git_commit;
use crate::io::store::{self, Lock, Verify};
use crate::sweep::ReplicaJob;
use std::collections::BTreeSet;
use std::path::Path;
use std::time::Instant;

/// What `softgrain compact` did.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct CompactReport {
    /// What it repaired after interrupted writers.
    pub recovered: Vec<String>,
    /// Replicas rewritten by a merge.
    pub merged: usize,
    /// Files under `data/` that no commit lists, moved to `_quarantine/`.
    pub quarantined: Vec<std::path::PathBuf>,
    /// Commits written.
    pub commits: usize,
    /// Seconds.
    pub wall_s: f64,
}

/// Compacts a dataset no writer is running on: finishes interrupted commits, compacts every
/// staged replica (those of dead writers too), and with `merge` rewrites all commits into as
/// few as the row budget allows (one file per table for most sweeps; crash-safe: replicas are
/// re-staged before their old files go).
pub fn compact_dataset(out: &Path, merge: bool) -> Result<CompactReport, RunError> {
    let t0 = Instant::now();
    let plan = crate::io::dataset::load_plan(out)?;
    let _lock = Lock::acquire(out, &plan, (0, 1))?;
    let everyone: BTreeSet<&str> = plan.replicas.iter().map(|j| j.id.as_str()).collect();
    // the lock on the whole plan overlaps every shard: no other writer runs
    let mut report = CompactReport {
        recovered: store::recover(out, &everyone, true)?,
        ..Default::default()
    };
    report
        .recovered
        .extend(crate::io::dataset::repair_metadata(out, &git_commit())?);
    let state = store::scan(out, &plan, Verify::Full)?;
    for stem in &state.damaged_commits {
        store::salvage(out, &state.commits[stem])?;
    }
    report.quarantined = store::quarantine(out, &state.foreign)?;
    store::write_empty_tables(out)?;
    let all: Vec<&ReplicaJob> = plan.replicas.iter().collect();
    report.commits = compact_selection(out, &plan, &all, &git_commit())?;
    // a replica in two commits is read once by the store's readers, twice by others: a merge
    // keeps one copy
    if merge || !state.duplicates.is_empty() {
        let before = store::commits(out)?;
        let n = store::merge(out, &plan, &provenance(&plan, &git_commit()))?;
        if n > 0 {
            report.merged = before.iter().map(|c| c.replicas.len()).sum();
            report.commits += n;
        }
    }
    let st = store::scan(out, &plan, Verify::Quick)?;
    write_manifest(out, &plan, &st, &git_commit())?;
    report.wall_s = t0.elapsed().as_secs_f64();
    Ok(report)
}
