//! The sweep runner: rayon across replicas, each replica single-threaded and deterministic.
//!
//! For each selected replica (its shard, not yet done unless `force`): simulate, build its tables,
//! hand them to the store ([`crate::io::store`]: staged, then committed in batches, so that a
//! replica reported done survives any kill), and report progress. A replica that bursts,
//! tangles, diverges or cannot be placed is written with `status = failed` and its stop reason,
//! and the sweep goes on. A write error (full disk, permissions) stops the run at once with the
//! path and cause; everything committed before it stays. An interrupted run loses only the
//! replicas in flight: rerunning skips what is done.

use crate::io::dataset::{check_owner, tables_for, write_manifest, write_plan};
use crate::io::store::{self, Lock, LockError, ReplicaState, StoreState, Verify};
use crate::io::tables::{ReplicaOutput, batch};
use crate::io::{DataTable, IoError, check_writable, git_commit};
use crate::protocol::run_replica;
use crate::sweep::{Plan, RecordParams, ReplicaJob};
use indicatif::{ProgressBar, ProgressStyle};
use rayon::prelude::*;
use std::collections::BTreeSet;
use std::path::{Path, PathBuf};
use std::sync::Mutex;
use std::sync::atomic::{AtomicBool, AtomicU64, AtomicUsize, Ordering};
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

/// Runs one replica and collects everything its tables need.
pub fn simulate(job: &ReplicaJob, sweep: &str, record: &RecordParams) -> ReplicaOutput {
    simulate_with(job, sweep, record, &|_, _| {})
}

/// [`simulate`], calling `on_record(p_l0, records so far)` after each record (for progress).
pub fn simulate_with(
    job: &ReplicaJob,
    sweep: &str,
    record: &RecordParams,
    on_record: &(dyn Fn(f64, usize) + Sync),
) -> ReplicaOutput {
    let t = Instant::now();
    let mut records = Vec::new();
    let mut snapshots = Vec::new();
    let every = record.snapshots_every.max(1);
    let mut last: Option<(u32, f64, Vec<crate::Vec2>)> = None;
    let summary = run_replica(&job.scene, &job.protocol, &job.relax, |rec, pack| {
        let mut rec = rec.clone();
        if record.channels {
            let forces: Vec<f64> = rec.obs.contacts.iter().map(|c| c.f).collect();
            let pairs: Vec<(u32, u32, f64)> =
                rec.obs.contacts.iter().map(|c| (c.i, c.j, c.f)).collect();
            let closed = crate::channels::closed_pairs(&pairs, record.open_force);
            let mut ch = crate::channels::analyse(
                pack,
                job.scene.dc(),
                record.channel_probe * job.scene.r0,
                &closed,
            );
            ch.open_contacts = crate::channels::open_contact_fraction(&forces, record.open_force);
            rec.channels = Some(ch);
        }
        if !record.contacts {
            rec.obs.contacts.clear();
        }
        if !record.membranes {
            rec.obs.membranes.clear();
        }
        if job.snapshots {
            if rec.step % every == 0 {
                snapshots.push((rec.step, rec.p_l0, pack.pos.clone()));
                last = None;
            } else {
                last = Some((rec.step, rec.p_l0, pack.pos.clone()));
            }
        }
        let p_l0 = rec.p_l0;
        records.push(rec);
        on_record(p_l0, records.len());
    })
    .map_err(|e| e.to_string());
    if let Some(l) = last {
        snapshots.push(l);
    }
    let wall = t.elapsed().as_secs_f64();
    let now = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map(|d| d.as_micros() as i64)
        .unwrap_or(0);
    let curve: Vec<(f64, f64, f64)> = records
        .iter()
        .filter(|r| r.stage == crate::protocol::Stage::Inflate)
        .map(|r| (r.p_l0, r.obs.f_wall, r.obs.z))
        .collect();
    let onsets = crate::observables::wall_force_onsets(&curve, &record.onset);
    ReplicaOutput {
        job: job.clone(),
        sweep: sweep.to_string(),
        records,
        snapshots,
        onsets,
        summary,
        wall_time_s: wall,
        finished_at_us: now,
    }
}

/// Stages a finished replica's tables (see [`crate::io::store`]).
pub fn write_replica(out: &Path, o: &ReplicaOutput, record: &RecordParams) -> Result<(), IoError> {
    let tables: Vec<_> = tables_for(&o.job, record)
        .into_iter()
        .map(|t| (t, batch(t, o)))
        .collect();
    store::stage(
        out,
        &o.job.id,
        o.job.index,
        o.status(),
        o.stop_name(),
        &tables,
        false,
    )
}

use crate::progress::fmt_duration;

/// Cost of a friction `zero` replica relative to a `high` one of the same scene: on the demo
/// sweep (`softgrain run`, mean wall_time_s of its replicas, 2026-12-18) 1.8 at E = 300 and 2.3
/// at E = 1000 (1.65 per point-step; zero needs more steps there).
const ZERO_FRICTION_COST: f64 = 2.0;

/// A relative cost estimate for scheduling the longest replicas first: points x recorded
/// pressures x steps per unit time (1/dt_md grows with sqrt(k_max / m)) x the relative cost per
/// replica of the friction type. On the demo sweep it orders the four kinds of replica as
/// their measured wall times do.
pub fn expected_cost(j: &ReplicaJob) -> f64 {
    let friction = match j.scene.friction {
        crate::Friction::Zero | crate::Friction::Mixed => ZERO_FRICTION_COST,
        crate::Friction::High => 1.0,
    };
    j.scene.n_total() as f64
        * j.protocol.schedule.len() as f64
        * (j.scene.k_max() / j.scene.mass).sqrt()
        / j.relax.dt_frac
        * friction
}

/// Runs the plan into `opts.out`.
pub fn run_plan(plan: &Plan, opts: &RunOptions) -> Result<RunReport, RunError> {
    let t0 = Instant::now();
    if let Some((i, n)) = opts.shard
        && (n == 0 || i >= n)
    {
        return Err(RunError::Shard { i, n });
    }
    let out = &opts.out;
    for d in store::layout_dirs(out) {
        store::check_dir(&d)?;
    }
    for d in ["_staging", "_commits", "_locks"]
        .iter()
        .map(|d| out.join(d))
        .chain(
            DataTable::ALL
                .iter()
                .map(|t| out.join("data").join(t.name())),
        )
    {
        check_writable(&d).map_err(|source| RunError::Unwritable {
            dir: out.clone(),
            source,
        })?;
    }
    check_owner(out, plan)?;
    let (si, sn) = opts.shard.unwrap_or((0, 1));
    let lock = Lock::acquire(out, plan, (si, sn))?;
    let git = git_commit();
    write_plan(out, plan, &git)?;
    store::write_empty_tables(out)?;
    let selected: Vec<&ReplicaJob> = plan.shard(si, sn).collect();
    let mine: BTreeSet<&str> = selected.iter().map(|j| j.id.as_str()).collect();
    // this writer's own lock is one of the live writers
    let others_live = store::live_writers(out).len() > 1;
    let recovered = store::recover(out, &mine, !others_live)?;
    let mut state = store::scan(out, plan, Verify::Full)?;
    // Damaged replicas of this selection run again: a damaged staged copy is dropped; the
    // intact replicas of a damaged commit are re-staged and the commit removed (when no other
    // writer could be reading its replicas).
    let mut damaged = 0;
    let mut kept_damaged: BTreeSet<String> = BTreeSet::new();
    for stem in state.damaged_commits.clone() {
        let c = &state.commits[&stem];
        if !others_live
            || c.replicas
                .iter()
                .all(|r| mine.contains(r.replica_id.as_str()))
        {
            store::salvage(out, c)?;
        } else {
            // another writer may be reading it: leave it, and its damaged replicas, for later
            kept_damaged.extend(c.replicas.iter().map(|r| r.replica_id.clone()));
        }
    }
    for j in &selected {
        if matches!(
            state.replicas.get(&j.id),
            Some(ReplicaState::Damaged { .. })
        ) {
            damaged += 1;
            if !kept_damaged.contains(&j.id) {
                // a damaged staged copy is dropped (a committed one went with its commit)
                store::unstage(out, &j.id);
            }
        }
    }
    if opts.force {
        // redo every replica of the selection: take them out of their commits first
        for c in state.commits.values() {
            if c.replicas
                .iter()
                .any(|r| mine.contains(r.replica_id.as_str()))
            {
                store::salvage(out, c)?;
            }
        }
        for j in &selected {
            store::unstage(out, &j.id);
        }
    }
    let failed_ids: BTreeSet<&str> = selected
        .iter()
        .filter(|j| state.replicas.get(&j.id).and_then(|s| s.status()) == Some("failed"))
        .map(|j| j.id.as_str())
        .collect();
    let retry = opts.retry_failed && !opts.force && !failed_ids.is_empty();
    if retry {
        // take the failed replicas out of their commits (the others are staged again)
        for c in state.commits.values() {
            if c.replicas
                .iter()
                .any(|r| failed_ids.contains(r.replica_id.as_str()))
            {
                store::salvage(out, c)?;
            }
        }
        for id in &failed_ids {
            store::unstage(out, id);
        }
    }
    if damaged > 0 || opts.force || retry || !state.damaged_commits.is_empty() {
        state = store::scan(out, plan, Verify::Quick)?;
    }
    let finished = |j: &ReplicaJob| {
        matches!(
            state.replicas.get(&j.id),
            Some(ReplicaState::Staged { .. } | ReplicaState::Committed { .. })
        )
    };
    let todo: Vec<&ReplicaJob> = selected
        .iter()
        .copied()
        .filter(|j| !finished(j) && !kept_damaged.contains(&j.id))
        .collect();
    let failed_before = todo_failed_before(&selected, &todo, &state);
    let mut report = RunReport {
        threads: 0,
        planned: plan.replicas.len(),
        selected: selected.len(),
        skipped: selected.len() - todo.len(),
        failed_before,
        orphans: state.orphans,
        damaged,
        recovered,
        ..Default::default()
    };
    write_manifest(out, plan, &state, &git)?;
    let threads = if opts.threads == 0 {
        std::thread::available_parallelism()
            .map(|n| n.get())
            .unwrap_or(1)
    } else {
        opts.threads
    };
    report.threads = threads;
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build()
        .map_err(|e| RunError::Pool {
            threads,
            message: e.to_string(),
        })?;
    let tty = crate::progress::bar_terminal();
    let bar = match opts.progress {
        Progress::Auto if tty => {
            let b = ProgressBar::new(todo.len() as u64);
            b.set_style(
                ProgressStyle::with_template(
                    "{elapsed_precise} [{bar:30}] {pos}/{len} replicas {msg} ETA {eta}",
                )
                .expect("valid template")
                .progress_chars("=> "),
            );
            Some(b)
        }
        _ => None,
    };
    let log = matches!(opts.progress, Progress::Log) || (opts.progress == Progress::Auto && !tty);
    if opts.progress != Progress::Quiet {
        let shard = match opts.shard {
            Some((i, n)) => format!("shard {i} of {n} (0-based): {} replicas", report.selected),
            None => "no shard: all of them".to_string(),
        };
        crate::logln!(
            "[softgrain] sweep '{}': {} replicas planned; {shard}; {} already written, {} to run on {threads} thread{} -> {}",
            crate::progress::escape_controls(&plan.name),
            report.planned,
            report.skipped,
            todo.len(),
            if threads == 1 { "" } else { "s" },
            crate::progress::escape_controls(&out.display().to_string())
        );
    }
    let done = AtomicUsize::new(0);
    let failed = AtomicUsize::new(0);
    let written = AtomicUsize::new(0);
    let point_steps = AtomicU64::new(0);
    let abort = AtomicBool::new(false);
    let first_error: Mutex<Option<IoError>> = Mutex::new(None);
    let times = Mutex::new((0.0f64, 0.0f64));
    let last_log = Mutex::new(Instant::now());
    let total = todo.len();
    let progress_line = |n_done: usize, n_failed: usize, ps: u64| {
        let el = t0.elapsed().as_secs_f64();
        let k = n_done + n_failed;
        let eta = if k > 0 {
            el / k as f64 * (total - k) as f64
        } else {
            f64::NAN
        };
        format!(
            "{k}/{total} replicas ({n_failed} failed), {:.2e} point-steps/s, elapsed {}, eta {}",
            ps as f64 / el.max(1e-9),
            fmt_duration(el),
            if eta.is_finite() {
                fmt_duration(eta)
            } else {
                "?".into()
            }
        )
    };
    // Longest expected first, each worker taking the next replica when it is free (greedy
    // list scheduling): the expensive replicas do not run alone at the end of a sweep. The order
    // of work never reaches the data.
    let mut queue = todo.clone();
    if opts.schedule == Schedule::LongestFirst {
        queue.sort_by(|a, b| {
            expected_cost(b)
                .total_cmp(&expected_cost(a))
                .then(a.index.cmp(&b.index))
        });
    }
    let next = AtomicUsize::new(0);
    // replicas running now: plan index -> (id, P*l0 reached, records so far, started)
    let running_now: Mutex<std::collections::BTreeMap<usize, (String, f64, usize, Instant)>> =
        Mutex::new(Default::default());
    // Every STORE heartbeat: the lock says this writer is alive and the manifest is current.
    let running = AtomicBool::new(true);
    let compact_lock = Mutex::new(());
    let since_compact = AtomicUsize::new(0);
    let compact_time = Mutex::new((0.0f64, 0usize));
    std::thread::scope(|scope| {
        scope.spawn(|| {
            let mut last = Instant::now();
            while running.load(Ordering::SeqCst) {
                std::thread::sleep(Duration::from_millis(200));
                // inside long replicas: where each running replica is, every log interval
                if log {
                    let mut l = last_log.lock().expect("lock");
                    if l.elapsed() >= opts.log_interval {
                        *l = Instant::now();
                        let nd = done.load(Ordering::SeqCst);
                        let nf = failed.load(Ordering::SeqCst);
                        let ps = point_steps.load(Ordering::SeqCst);
                        let now = running_now.lock().expect("lock");
                        let inside: Vec<String> = now
                            .iter()
                            .map(|(ix, (id, p, k, t))| {
                                format!(
                                    "replica {ix} ({}) at P*l0 = {p} after {k} record{}, {}",
                                    &id[..id.len().min(12)],
                                    if *k == 1 { "" } else { "s" },
                                    fmt_duration(t.elapsed().as_secs_f64())
                                )
                            })
                            .collect();
                        crate::logln!(
                            "[softgrain] {}{}{}",
                            progress_line(nd, nf, ps),
                            if inside.is_empty() { "" } else { "; running: " },
                            inside.join("; ")
                        );
                    }
                }
                if last.elapsed() >= store::HEARTBEAT {
                    last = Instant::now();
                    if let Ok(st) = store::scan(out, plan, Verify::Quick) {
                        let _ = write_manifest(out, plan, &st, &git);
                    }
                }
            }
        });
        pool.install(|| {
            (0..threads).into_par_iter().with_max_len(1).for_each(|_| {
                loop {
                    if abort.load(Ordering::SeqCst) {
                        return;
                    }
                    let Some(job) = queue.get(next.fetch_add(1, Ordering::SeqCst)).copied() else {
                        return;
                    };
                    running_now
                        .lock()
                        .expect("lock")
                        .insert(job.index, (job.id.clone(), f64::NAN, 0, Instant::now()));
                    let on_record = |p: f64, k: usize| {
                        if let Some(e) = running_now.lock().expect("lock").get_mut(&job.index) {
                            (e.1, e.2) = (p, k);
                        }
                    };
                    let o = simulate_with(job, &plan.name, &plan.record, &on_record);
                    running_now.lock().expect("lock").remove(&job.index);
                    let tw = Instant::now();
                    if let Err(e) = write_replica(out, &o, &plan.record) {
                        abort.store(true, Ordering::SeqCst);
                        first_error.lock().expect("lock").get_or_insert(e);
                        return;
                    }
                    let wsec = tw.elapsed().as_secs_f64();
                    {
                        let mut t = times.lock().expect("lock");
                        t.0 += o.wall_time_s;
                        t.1 += wsec;
                    }
                    let ps = o.summary.as_ref().map_or(0, |s| s.point_steps);
                    let ps_total = point_steps.fetch_add(ps, Ordering::SeqCst) + ps;
                    let (nd, nf) = if o.status() == "done" {
                        (
                            done.fetch_add(1, Ordering::SeqCst) + 1,
                            failed.load(Ordering::SeqCst),
                        )
                    } else {
                        let nf = failed.fetch_add(1, Ordering::SeqCst) + 1;
                        if opts.progress != Progress::Quiet {
                            let msg = format!(
                                "[softgrain] replica {} ({}) failed: {}",
                                job.id,
                                job.index,
                                o.stop_message()
                            );
                            match &bar {
                                Some(b) => b.println(msg),
                                None => crate::logln!("{msg}"),
                            }
                        }
                        (done.load(Ordering::SeqCst), nf)
                    };
                    if let Some(b) = &bar {
                        b.set_message(format!(
                            "({nf} failed, {:.2e} pt-steps/s)",
                            ps_total as f64 / t0.elapsed().as_secs_f64().max(1e-9)
                        ));
                        b.inc(1);
                    } else if log {
                        let mut l = last_log.lock().expect("lock");
                        if l.elapsed() >= opts.log_interval || nd + nf == total {
                            *l = Instant::now();
                            crate::logln!("[softgrain] {}", progress_line(nd, nf, ps_total));
                        }
                    }
                    let w = written.fetch_add(1, Ordering::SeqCst) + 1;
                    if let Some(cb) = &opts.on_written {
                        (cb.0)(w);
                    }
                    // long runs compact as they go, so that readers see finished replicas and
                    // staging stays small
                    if since_compact.fetch_add(1, Ordering::SeqCst) + 1 >= store::COMPACT_EVERY
                        && let Ok(_guard) = compact_lock.try_lock()
                    {
                        since_compact.store(0, Ordering::SeqCst);
                        let tc = Instant::now();
                        match compact_selection(out, plan, &selected, &git) {
                            Ok(n) => {
                                let mut c = compact_time.lock().expect("lock");
                                c.0 += tc.elapsed().as_secs_f64();
                                c.1 += n;
                            }
                            Err(e) => {
                                abort.store(true, Ordering::SeqCst);
                                first_error.lock().expect("lock").get_or_insert(e);
                            }
                        }
                    }
                }
            });
        });
        running.store(false, Ordering::SeqCst);
    });
    {
        let c = compact_time.lock().expect("lock");
        report.compact_s += c.0;
        report.commits += c.1;
    }
    if let Some(b) = &bar {
        b.finish_and_clear();
    }
    let (sim_s, write_s) = *times.lock().expect("lock");
    report.done = done.load(Ordering::SeqCst);
    report.failed = failed.load(Ordering::SeqCst);
    report.sim_s = sim_s;
    report.write_s = write_s;
    report.point_steps = point_steps.load(Ordering::SeqCst);
    report.wall_s = t0.elapsed().as_secs_f64();
    // Compact what this writer's selection has staged (this run's replicas and any an
    // interrupted run left), then refresh the manifest from the store.
    let tc = Instant::now();
    let compacted = if first_error.lock().expect("lock").is_none() {
        compact_selection(out, plan, &selected, &git)
    } else {
        Ok(0)
    };
    report.compact_s += tc.elapsed().as_secs_f64();
    report.wall_s = t0.elapsed().as_secs_f64();
    let manifest =
        store::scan(out, plan, Verify::Quick).and_then(|st| write_manifest(out, plan, &st, &git));
    drop(lock);
    if let Some(e) = first_error.lock().expect("lock").take() {
        return Err(RunError::Write {
            written: written.load(Ordering::SeqCst),
            source: e,
        });
    }
    report.commits += compacted.map_err(|source| RunError::Write {
        written: written.load(Ordering::SeqCst),
        source,
    })?;
    manifest?;
    Ok(report)
}

/// Replicas of `selected` not to run now that are written with status failed.
fn todo_failed_before(selected: &[&ReplicaJob], todo: &[&ReplicaJob], state: &StoreState) -> usize {
    let run: BTreeSet<&str> = todo.iter().map(|j| j.id.as_str()).collect();
    selected
        .iter()
        .filter(|j| !run.contains(j.id.as_str()))
        .filter(|j| state.replicas.get(&j.id).and_then(|s| s.status()) == Some("failed"))
        .count()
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
