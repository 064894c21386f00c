//! Crash points: the fault-injection hook that proves the commit protocol.
//!
//! Every step of the store that changes the disk (a file written, synced, renamed or removed,
//! a directory exchanged) is followed by [`point`]. With `SOFTGRAIN_CRASH_AT=k` in the
//! environment, the process aborts at the k-th point it passes (SIGABRT, no destructor runs,
//! no lock is released by the process: as a `kill -9` there). With `SOFTGRAIN_CRASH_TRACE=1`
//! every point is printed to stderr as `crash point <k>: <what>`, so a test learns how many
//! points a command passes and enumerates them all (`tests/crash_points.rs`).
//!
//! Without these variables a point costs one relaxed atomic increment.

use std::sync::OnceLock;
use std::sync::atomic::{AtomicU64, Ordering};

static PASSED: AtomicU64 = AtomicU64::new(0);

struct Hook {
    at: Option<u64>,
    trace: bool,
}

fn hook() -> &'static Hook {
    static H: OnceLock<Hook> = OnceLock::new();
    H.get_or_init(|| Hook {
        at: std::env::var("SOFTGRAIN_CRASH_AT")
            .ok()
            .and_then(|v| v.parse().ok())
            .filter(|&k| k > 0),
        trace: std::env::var_os("SOFTGRAIN_CRASH_TRACE").is_some_and(|v| v == "1"),
    })
}

/// Marks a crash point after a step that changed the disk.
pub fn point(what: &str) {
    let k = PASSED.fetch_add(1, Ordering::Relaxed) + 1;
    let h = hook();
    if h.trace {
        crate::logln!("crash point {k}: {what}");
    }
    if h.at == Some(k) {
        crate::logln!("crash point {k}: {what}: aborting (SOFTGRAIN_CRASH_AT)");
        std::process::abort();
    }
}
