//! Output as a command-line tool writes it: a reader that closes the pipe early
//! (`softgrain status DIR | head -1`) ends the output quietly, and the command finishes with
//! the exit code it would have had. Any other write error on stdout (a full disk behind a
//! redirection) is kept and makes the command fail once it is done ([`take_error`]).

use std::io::Write;
use std::sync::Mutex;
use std::sync::atomic::{AtomicBool, Ordering};

/// Set once stdout can take no more (closed pipe or error): later writes are dropped.
static STDOUT_DONE: AtomicBool = AtomicBool::new(false);
/// A stdout error other than a closed pipe.
static STDOUT_ERROR: Mutex<Option<std::io::Error>> = Mutex::new(None);

/// Writes to stdout; a closed pipe silences stdout for the rest of the command.
pub fn stdout(args: std::fmt::Arguments) {
    stdout_bytes(args.to_string().as_bytes());
}

/// Writes bytes to stdout, as [`stdout`].
pub fn stdout_bytes(bytes: &[u8]) {
    if STDOUT_DONE.load(Ordering::Relaxed) {
        return;
    }
    let mut o = std::io::stdout().lock();
    if let Err(e) = o.write_all(bytes).and_then(|()| o.flush()) {
        STDOUT_DONE.store(true, Ordering::Relaxed);
        if e.kind() != std::io::ErrorKind::BrokenPipe {
            let mut slot = STDOUT_ERROR.lock().unwrap_or_else(|p| p.into_inner());
            slot.get_or_insert(e);
        }
    }
}

/// The first stdout error that was not a closed pipe.
pub fn take_error() -> Option<std::io::Error> {
    STDOUT_ERROR
        .lock()
        .unwrap_or_else(|p| p.into_inner())
        .take()
}

/// A whole line to stdout ([`stdout`]).
#[macro_export]
macro_rules! outln {
    () => { $crate::cli::out::stdout(format_args!("\n")) };
    ($($t:tt)*) => { $crate::cli::out::stdout(format_args!("{}\n", format_args!($($t)*))) };
}

/// Text to stdout ([`stdout`]).
#[macro_export]
macro_rules! out {
    ($($t:tt)*) => { $crate::cli::out::stdout(format_args!($($t)*)) };
}
