//! Progress of long commands on stderr: a bar with an ETA on a terminal, log lines with an ETA
//! otherwise (indicatif draws nothing when stderr is not a terminal), or nothing.

use indicatif::{ProgressBar, ProgressStyle};
use std::io::IsTerminal;
use std::sync::Mutex;
use std::sync::atomic::{AtomicU64, Ordering};
use std::time::{Duration, Instant};

/// How progress is shown.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Progress {
    /// A bar on a terminal, log lines otherwise.
    Auto,
    /// Log lines on stderr every `interval`.
    Log,
    /// Nothing.
    Quiet,
}

/// Progress over a known amount of work, safe to advance from any thread.
pub struct Meter {
    what: String,
    total: AtomicU64,
    done: AtomicU64,
    t0: Instant,
    bar: Option<ProgressBar>,
    log: Option<(Duration, Mutex<Instant>)>,
}

impl Meter {
    /// Progress of `what` (e.g. "aggregate"), `total` units of work, shown as `mode` says (log
    /// lines every `interval`).
    pub fn new(what: &str, total: u64, mode: Progress, interval: Duration) -> Meter {
        let tty = bar_terminal();
        let bar = (mode == Progress::Auto && tty).then(|| {
            let b = ProgressBar::new(total.max(1));
            b.set_style(
                ProgressStyle::with_template(&format!(
                    "{what} {{elapsed_precise}} [{{bar:30}}] {{percent}}% {{msg}} ETA {{eta}}"
                ))
                .expect("valid template")
                .progress_chars("=> "),
            );
            b
        });
        let log = (mode == Progress::Log || (mode == Progress::Auto && !tty))
            .then(|| (interval, Mutex::new(Instant::now())));
        Meter {
            what: what.to_string(),
            total: AtomicU64::new(total.max(1)),
            done: AtomicU64::new(0),
            t0: Instant::now(),
            bar,
            log,
        }
    }

    /// No display (for library callers that show nothing).
    pub fn quiet() -> Meter {
        Meter::new("", 0, Progress::Quiet, Duration::from_secs(3600))
    }

    /// Sets the amount of work (when it is known only after the meter is made).
    pub fn set_total(&self, total: u64) {
        self.total.store(total.max(1), Ordering::Relaxed);
        if let Some(b) = &self.bar {
            b.set_length(total.max(1));
        }
    }

    /// Adds `n` units of finished work.
    pub fn inc(&self, n: u64) {
        let k = self.done.fetch_add(n, Ordering::Relaxed) + n;
        if let Some(b) = &self.bar {
            b.set_position(k.min(self.total.load(Ordering::Relaxed)));
        }
        if let Some((every, last)) = &self.log {
            let mut l = last.lock().unwrap_or_else(|e| e.into_inner());
            if l.elapsed() >= *every {
                *l = Instant::now();
                crate::logln!("[softgrain] {}", self.line(k));
            }
        }
    }

    /// Shows `msg` beside the bar.
    pub fn message(&self, msg: String) {
        if let Some(b) = &self.bar {
            b.set_message(msg);
        }
    }

    /// `what: 45%, elapsed 12s, eta 15s`.
    fn line(&self, k: u64) -> String {
        let el = self.t0.elapsed().as_secs_f64();
        let f = (k as f64 / self.total.load(Ordering::Relaxed) as f64).min(1.0);
        let eta = if f > 0.0 {
            fmt_duration(el / f * (1.0 - f))
        } else {
            "?".into()
        };
        format!(
            "{}: {:.0}%, elapsed {}, eta {eta}",
            self.what,
            100.0 * f,
            fmt_duration(el)
        )
    }

    /// Removes the bar.
    pub fn finish(&self) {
        if let Some(b) = &self.bar {
            b.finish_and_clear();
        }
    }
}

/// `1h02m`, `3m05s`, `42s`.
pub fn fmt_duration(s: f64) -> String {
    let s = s.max(0.0) as u64;
    if s >= 3600 {
        format!("{}h{:02}m", s / 3600, (s % 3600) / 60)
    } else if s >= 60 {
        format!("{}m{:02}s", s / 60, s % 60)
    } else {
        format!("{s}s")
    }
}

/// Text for a terminal: control characters (other than newline and tab) escaped, so that a
/// sweep's name or a file's content cannot move the cursor or recolour the terminal.
pub fn escape_controls(s: &str) -> String {
    let bad = |c: char| c.is_control() && c != '\n' && c != '\t';
    if !s.chars().any(bad) {
        return s.to_string();
    }
    s.chars()
        .map(|c| {
            if bad(c) {
                c.escape_default().to_string()
            } else {
                c.to_string()
            }
        })
        .collect()
}

/// Whether stderr can show a progress bar: a terminal that is not `TERM=dumb` (where a bar
/// would draw nothing; log lines are used instead).
pub fn bar_terminal() -> bool {
    std::io::stderr().is_terminal() && std::env::var("TERM").map_or(true, |t| t != "dumb")
}

/// Writes a line to stderr; a closed or failing stderr is ignored (a log reader that went away
/// must not end a run).
pub fn log(args: std::fmt::Arguments) {
    use std::io::Write;
    let line = format!("{args}\n");
    let _ = std::io::stderr().lock().write_all(line.as_bytes());
}

/// A line to stderr ([`log`]).
#[macro_export]
macro_rules! logln {
    ($($t:tt)*) => { $crate::progress::log(format_args!($($t)*)) };
}
