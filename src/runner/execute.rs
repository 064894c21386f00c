//! The workers of a run: each takes the next replica of the queue, simulates and stages it,
//! counts it, and compacts the store every [`store::COMPACT_EVERY`] replicas; beside them a
//! heartbeat thread writes the manifest and, in log mode, where each running replica is.

use super::select::Session;
use super::{Progress, RunOptions, compact_selection, simulate_with, write_replica};
use crate::io::IoError;
use crate::io::dataset::write_manifest;
use crate::io::store::{self, Verify};
use crate::progress::fmt_duration;
use crate::sweep::{Plan, ReplicaJob};
use indicatif::{ProgressBar, ProgressStyle};
use rayon::prelude::*;
use std::collections::BTreeMap;
use std::sync::Mutex;
use std::sync::atomic::{AtomicBool, AtomicU64, AtomicUsize, Ordering};
use std::time::{Duration, Instant};

/// What the workers did.
pub(super) struct Outcome {
    pub done: usize,
    pub failed: usize,
    pub written: usize,
    pub point_steps: u64,
    /// Sum over replicas of simulation seconds.
    pub sim_s: f64,
    /// Sum over replicas of staging seconds.
    pub write_s: f64,
    /// Seconds of compaction while the workers ran.
    pub compact_s: f64,
    /// Commits written while the workers ran.
    pub commits: usize,
    /// The first write error (the run stopped at it).
    pub error: Option<IoError>,
}

/// A replica running now: its id, the P*l0 it reached, its records so far, its start.
type Running = (String, f64, usize, Instant);

/// The state the workers and the heartbeat share.
struct Shared<'a> {
    plan: &'a Plan,
    opts: &'a RunOptions,
    session: &'a Session<'a>,
    queue: &'a [&'a ReplicaJob],
    t0: Instant,
    bar: Option<ProgressBar>,
    log: bool,
    next: AtomicUsize,
    done: AtomicUsize,
    failed: AtomicUsize,
    written: AtomicUsize,
    point_steps: AtomicU64,
    abort: AtomicBool,
    first_error: Mutex<Option<IoError>>,
    /// (simulation, staging) seconds.
    times: Mutex<(f64, f64)>,
    last_log: Mutex<Instant>,
    /// Plan index -> the replica running there.
    running_now: Mutex<BTreeMap<usize, Running>>,
    running: AtomicBool,
    compact_lock: Mutex<()>,
    since_compact: AtomicUsize,
    /// (seconds, commits) of compaction.
    compact_time: Mutex<(f64, usize)>,
}

/// A progress bar on a terminal in `Auto` mode.
fn bar(progress: Progress, n: usize) -> Option<ProgressBar> {
    if progress != Progress::Auto || !crate::progress::bar_terminal() {
        return None;
    }
    let b = ProgressBar::new(n as u64);
    b.set_style(
        ProgressStyle::with_template(
            "{elapsed_precise} [{bar:30}] {pos}/{len} replicas {msg} ETA {eta}",
        )
        .expect("valid template")
        .progress_chars("=> "),
    );
    Some(b)
}

/// Runs `queue` on `threads` workers of `pool`.
pub(super) fn run(
    plan: &Plan,
    opts: &RunOptions,
    session: &Session,
    queue: &[&ReplicaJob],
    pool: &rayon::ThreadPool,
    threads: usize,
    t0: Instant,
) -> Outcome {
    let tty = crate::progress::bar_terminal();
    let s = Shared {
        plan,
        opts,
        session,
        queue,
        t0,
        bar: bar(opts.progress, session.todo.len()),
        log: matches!(opts.progress, Progress::Log) || (opts.progress == Progress::Auto && !tty),
        next: AtomicUsize::new(0),
        done: AtomicUsize::new(0),
        failed: AtomicUsize::new(0),
        written: AtomicUsize::new(0),
        point_steps: AtomicU64::new(0),
        abort: AtomicBool::new(false),
        first_error: Mutex::new(None),
        times: Mutex::new((0.0, 0.0)),
        last_log: Mutex::new(Instant::now()),
        running_now: Mutex::new(BTreeMap::new()),
        running: AtomicBool::new(true),
        compact_lock: Mutex::new(()),
        since_compact: AtomicUsize::new(0),
        compact_time: Mutex::new((0.0, 0)),
    };
    std::thread::scope(|scope| {
        scope.spawn(|| s.heartbeat());
        pool.install(|| {
            (0..threads)
                .into_par_iter()
                .with_max_len(1)
                .for_each(|_| s.worker());
        });
        s.running.store(false, Ordering::SeqCst);
    });
    if let Some(b) = &s.bar {
        b.finish_and_clear();
    }
    let (sim_s, write_s) = *s.times.lock().expect("lock");
    let (compact_s, commits) = *s.compact_time.lock().expect("lock");
    Outcome {
        done: s.done.load(Ordering::SeqCst),
        failed: s.failed.load(Ordering::SeqCst),
        written: s.written.load(Ordering::SeqCst),
        point_steps: s.point_steps.load(Ordering::SeqCst),
        sim_s,
        write_s,
        compact_s,
        commits,
        error: s.first_error.lock().expect("lock").take(),
    }
}

impl Shared<'_> {
    fn total(&self) -> usize {
        self.session.todo.len()
    }

    fn progress_line(&self, n_done: usize, n_failed: usize, ps: u64) -> String {
        let el = self.t0.elapsed().as_secs_f64();
        let k = n_done + n_failed;
        let eta = if k > 0 {
            el / k as f64 * (self.total() - k) as f64
        } else {
            f64::NAN
        };
        format!(
            "{k}/{} replicas ({n_failed} failed), {:.2e} point-steps/s, elapsed {}, eta {}",
            self.total(),
            ps as f64 / el.max(1e-9),
            fmt_duration(el),
            if eta.is_finite() {
                fmt_duration(eta)
            } else {
                "?".into()
            }
        )
    }

    /// Every 200 ms while the workers run: in log mode, where each running replica is (every
    /// log interval); every store heartbeat, the manifest.
    fn heartbeat(&self) {
        let mut last = Instant::now();
        while self.running.load(Ordering::SeqCst) {
            std::thread::sleep(Duration::from_millis(200));
            if self.log {
                let mut l = self.last_log.lock().expect("lock");
                if l.elapsed() >= self.opts.log_interval {
                    *l = Instant::now();
                    crate::logln!("[softgrain] {}", self.inside_line());
                }
            }
            if last.elapsed() >= store::HEARTBEAT {
                last = Instant::now();
                if let Ok(st) = store::scan(&self.opts.out, self.plan, Verify::Quick) {
                    let _ = write_manifest(&self.opts.out, self.plan, &st, &self.session.git);
                }
            }
        }
    }

    /// The progress line with where each running replica is.
    fn inside_line(&self) -> String {
        let nd = self.done.load(Ordering::SeqCst);
        let nf = self.failed.load(Ordering::SeqCst);
        let ps = self.point_steps.load(Ordering::SeqCst);
        let now = self.running_now.lock().expect("lock");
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
        format!(
            "{}{}{}",
            self.progress_line(nd, nf, ps),
            if inside.is_empty() { "" } else { "; running: " },
            inside.join("; ")
        )
    }

    /// One worker: replicas from the queue until it is empty or a write failed.
    fn worker(&self) {
        loop {
            if self.abort.load(Ordering::SeqCst) {
                return;
            }
            let Some(job) = self
                .queue
                .get(self.next.fetch_add(1, Ordering::SeqCst))
                .copied()
            else {
                return;
            };
            self.running_now
                .lock()
                .expect("lock")
                .insert(job.index, (job.id.clone(), f64::NAN, 0, Instant::now()));
            let on_record = |p: f64, k: usize| {
                if let Some(e) = self.running_now.lock().expect("lock").get_mut(&job.index) {
                    (e.1, e.2) = (p, k);
                }
            };
            let o = simulate_with(job, &self.plan.name, &self.plan.record, &on_record);
            self.running_now.lock().expect("lock").remove(&job.index);
            let tw = Instant::now();
            if let Err(e) = write_replica(&self.opts.out, &o, &self.plan.record) {
                self.fail(e);
                return;
            }
            {
                let mut t = self.times.lock().expect("lock");
                t.0 += o.wall_time_s;
                t.1 += tw.elapsed().as_secs_f64();
            }
            let ps = o.summary.as_ref().map_or(0, |s| s.point_steps);
            self.count(job, &o, ps);
            let w = self.written.fetch_add(1, Ordering::SeqCst) + 1;
            if let Some(cb) = &self.opts.on_written {
                (cb.0)(w);
            }
            self.compact_now_and_then();
        }
    }

    /// Stops the run at a write error (the first one is reported).
    fn fail(&self, e: IoError) {
        self.abort.store(true, Ordering::SeqCst);
        self.first_error.lock().expect("lock").get_or_insert(e);
    }

    /// Counts a written replica and reports it: a failure at once, progress on the bar or
    /// every log interval.
    fn count(&self, job: &ReplicaJob, o: &crate::io::tables::ReplicaOutput, ps: u64) {
        let ps_total = self.point_steps.fetch_add(ps, Ordering::SeqCst) + ps;
        let (nd, nf) = if o.status() == "done" {
            (
                self.done.fetch_add(1, Ordering::SeqCst) + 1,
                self.failed.load(Ordering::SeqCst),
            )
        } else {
            let nf = self.failed.fetch_add(1, Ordering::SeqCst) + 1;
            if self.opts.progress != Progress::Quiet {
                let msg = format!(
                    "[softgrain] replica {} ({}) failed: {}",
                    job.id,
                    job.index,
                    o.stop_message()
                );
                match &self.bar {
                    Some(b) => b.println(msg),
                    None => crate::logln!("{msg}"),
                }
            }
            (self.done.load(Ordering::SeqCst), nf)
        };
        if let Some(b) = &self.bar {
            b.set_message(format!(
                "({nf} failed, {:.2e} pt-steps/s)",
                ps_total as f64 / self.t0.elapsed().as_secs_f64().max(1e-9)
            ));
            b.inc(1);
        } else if self.log {
            let mut l = self.last_log.lock().expect("lock");
            if l.elapsed() >= self.opts.log_interval || nd + nf == self.total() {
                *l = Instant::now();
                crate::logln!("[softgrain] {}", self.progress_line(nd, nf, ps_total));
            }
        }
    }

    /// Long runs compact as they go, so that readers see finished replicas and staging stays
    /// small: every [`store::COMPACT_EVERY`] replicas, by whichever worker gets the turn.
    fn compact_now_and_then(&self) {
        if self.since_compact.fetch_add(1, Ordering::SeqCst) + 1 < store::COMPACT_EVERY {
            return;
        }
        let Ok(_guard) = self.compact_lock.try_lock() else {
            return;
        };
        self.since_compact.store(0, Ordering::SeqCst);
        let tc = Instant::now();
        match compact_selection(
            &self.opts.out,
            self.plan,
            &self.session.selected,
            &self.session.git,
        ) {
            Ok(n) => {
                let mut c = self.compact_time.lock().expect("lock");
                c.0 += tc.elapsed().as_secs_f64();
                c.1 += n;
            }
            Err(e) => self.fail(e),
        }
    }
}
