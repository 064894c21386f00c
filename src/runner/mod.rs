//! The sweep runner: rayon across replicas, each replica single-threaded and deterministic.
//!
//! For each selected replica (its shard, not yet done unless `force`): simulate, build its tables,
//! hand them to the store ([`crate::io::store`]: staged, then committed in batches, so that a
//! replica reported done survives any kill), and report progress. A replica that bursts,
//! tangles, diverges or cannot be placed is written with `status = failed` and its stop reason,
//! and the sweep goes on. A write error (full disk, permissions) stops the run at once with the
//! path and cause; everything committed before it stays. An interrupted run loses only the
//! replicas in flight: rerunning skips what is done.
//!
//! A run is four phases, one module each: [`select`] (check the directory, take the lock,
//! repair what an interrupted run left, decide what to run), [`schedule`] (the order and the
//! worker threads), [`execute`] (the workers, the progress lines and the heartbeat, compaction
//! as the run goes), then the closing compaction and manifest here. [`replica`] simulates one
//! replica into its tables; [`compact`] is `softgrain compact`. The runner knows the store only
//! through [`crate::io::store`]'s functions, and the physics only through
//! [`crate::protocol::run_replica`].

mod compact;
mod execute;
mod replica;
mod schedule;
mod select;

pub use compact::{CompactReport, compact_dataset};
pub use replica::{simulate, simulate_with, write_replica};
pub use schedule::expected_cost;

use crate::io::IoError;
use crate::io::dataset::write_manifest;
use crate::io::store::{self, LockError, ReplicaState, Verify};
use crate::sweep::{Plan, ReplicaJob};
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

pub use crate::progress::Progress;

/// Options of one run.
#[derive(Clone, Debug)]
pub struct RunOptions {
    /// Dataset directory.
    pub out: PathBuf,
    /// Worker threads (0: one per core).
    pub threads: usize,
    /// Shard `(i, n)`: replicas whose plan index is `i` modulo `n`.
    pub shard: Option<(usize, usize)>,
    /// Redo replicas that are already written.
    pub force: bool,
    /// Run again the replicas of the selection that are written with status failed.
    pub retry_failed: bool,
    /// Progress display.
    pub progress: Progress,
    /// Seconds between log lines when not on a terminal.
    pub log_interval: Duration,
    /// Called after each replica is written, with the number written so far by this run (from
    /// the worker thread that wrote it).
    pub on_written: Option<OnWritten>,
    /// Order in which replicas are started.
    pub schedule: Schedule,
}

/// Order in which the runner starts replicas (results do not depend on it).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Schedule {
    /// Longest expected first ([`expected_cost`]), the default.
    LongestFirst,
    /// Plan order.
    PlanOrder,
}

/// A callback of [`RunOptions::on_written`].
#[derive(Clone)]
pub struct OnWritten(pub std::sync::Arc<dyn Fn(usize) + Send + Sync>);

impl std::fmt::Debug for OnWritten {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str("OnWritten(..)")
    }
}

impl RunOptions {
    /// Defaults for `out`.
    pub fn new(out: impl Into<PathBuf>) -> Self {
        RunOptions {
            out: out.into(),
            threads: 0,
            shard: None,
            force: false,
            retry_failed: false,
            progress: Progress::Auto,
            log_interval: Duration::from_secs(30),
            on_written: None,
            schedule: Schedule::LongestFirst,
        }
    }
}

/// What a run did.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct RunReport {
    /// Replicas in the plan.
    pub planned: usize,
    /// Replicas in this shard.
    pub selected: usize,
    /// Skipped because already written.
    pub skipped: usize,
    /// Simulated and written with status done.
    pub done: usize,
    /// Simulated and written with status failed.
    pub failed: usize,
    /// Skipped replicas of the selection written earlier with status failed.
    pub failed_before: usize,
    /// Worker threads used.
    pub threads: usize,
    /// Wall-clock seconds of the run.
    pub wall_s: f64,
    /// Sum over replicas of simulation seconds.
    pub sim_s: f64,
    /// Sum over replicas of table building, encoding and writing seconds.
    pub write_s: f64,
    /// Point-steps simulated.
    pub point_steps: u64,
    /// Replicas in the dataset that are not in this plan.
    pub orphans: usize,
    /// Damaged replicas found at the start (run again).
    pub damaged: usize,
    /// Seconds spent compacting staged replicas into large files.
    pub compact_s: f64,
    /// Compacted file sets written.
    pub commits: usize,
    /// What the start of the run repaired after an earlier, interrupted one.
    pub recovered: Vec<String>,
}

/// Why a run stopped.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum RunError {
    /// The output directory cannot be used.
    #[error("output directory {}: not writable ({source}); nothing was run", dir.display())]
    Unwritable {
        /// The directory.
        dir: PathBuf,
        /// Cause.
        source: IoError,
    },
    /// Writing a replica failed.
    #[error(
        "stopped after a write error ({written} replicas written this run are complete and kept; rerun to resume): {source}"
    )]
    Write {
        /// Replicas written by this run before the error.
        written: usize,
        /// Cause.
        source: IoError,
    },
    /// Another data-layer failure.
    #[error(transparent)]
    Io(#[from] IoError),
    /// The thread pool could not start.
    #[error("cannot start {threads} worker threads: {message}")]
    Pool {
        /// Threads asked for.
        threads: usize,
        /// Cause.
        message: String,
    },
    /// Another writer holds the dataset.
    #[error(transparent)]
    Locked(#[from] LockError),
    /// A bad `--shard`.
    #[error("--shard {i}/{n}: need 0 <= i < n")]
    Shard {
        /// Index.
        i: usize,
        /// Count.
        n: usize,
    },
}

/// Runs the plan into `opts.out`.
pub fn run_plan(plan: &Plan, opts: &RunOptions) -> Result<RunReport, RunError> {
    let t0 = Instant::now();
    let session = select::open(plan, opts)?;
    let threads = schedule::threads(opts.threads);
    let pool = schedule::pool(threads)?;
    let queue = schedule::queue(&session.todo, opts.schedule);
    let mut report = session.report.clone();
    report.threads = threads;
    if opts.progress != Progress::Quiet {
        announce(plan, opts, &report, session.todo.len(), threads);
    }
    let run = execute::run(plan, opts, &session, &queue, &pool, threads, t0);
    report.done = run.done;
    report.failed = run.failed;
    report.sim_s = run.sim_s;
    report.write_s = run.write_s;
    report.point_steps = run.point_steps;
    report.compact_s += run.compact_s;
    report.commits += run.commits;
    // Compact what this writer's selection has staged (this run's replicas and any an
    // interrupted run left), then refresh the manifest from the store.
    let out = &opts.out;
    let tc = Instant::now();
    let compacted = if run.error.is_none() {
        compact_selection(out, plan, &session.selected, &session.git)
    } else {
        Ok(0)
    };
    report.compact_s += tc.elapsed().as_secs_f64();
    report.wall_s = t0.elapsed().as_secs_f64();
    let manifest = store::scan(out, plan, Verify::Quick)
        .and_then(|st| write_manifest(out, plan, &st, &session.git));
    drop(session);
    if let Some(e) = run.error {
        return Err(RunError::Write {
            written: run.written,
            source: e,
        });
    }
    report.commits += compacted.map_err(|source| RunError::Write {
        written: run.written,
        source,
    })?;
    manifest?;
    Ok(report)
}

/// The run's first line: the sweep, the selection, what is written and what runs where.
fn announce(plan: &Plan, opts: &RunOptions, report: &RunReport, todo: usize, threads: usize) {
    let shard = match opts.shard {
        Some((i, n)) => format!("shard {i} of {n} (0-based): {} replicas", report.selected),
        None => "no shard: all of them".to_string(),
    };
    crate::logln!(
        "[softgrain] sweep '{}': {} replicas planned; {shard}; {} already written, {todo} to run on {threads} thread{} -> {}",
        crate::progress::escape_controls(&plan.name),
        report.planned,
        report.skipped,
        if threads == 1 { "" } else { "s" },
        crate::progress::escape_controls(&opts.out.display().to_string())
    );
}

/// Compacts the staged replicas of `selected` into large files; returns the commits written.
fn compact_selection(
    out: &Path,
    plan: &Plan,
    selected: &[&ReplicaJob],
    git: &str,
) -> Result<usize, IoError> {
    let st = store::scan(out, plan, Verify::Quick)?;
    let staged: Vec<&ReplicaJob> = selected
        .iter()
        .copied()
        .filter(|j| matches!(st.replicas.get(&j.id), Some(ReplicaState::Staged { .. })))
        .collect();
    if staged.is_empty() {
        return Ok(0);
    }
    Ok(store::compact(out, plan, &staged, &provenance(plan, git))?.len())
}

/// What every compacted file says of where it comes from.
fn provenance(plan: &Plan, git: &str) -> serde_json::Value {
    crate::io::provenance(serde_json::json!({
        "physics_version": crate::PHYSICS_VERSION,
        "git_commit": git,
        "sweep": plan.name,
        "plan_hash": plan.hash,
    }))
}
