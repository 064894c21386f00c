//! The dataset store: how replicas reach disk, stay whole, and become a few large files; how a
//! killed writer's work is finished or undone; how damaged metadata heals.
//!
//! ```text
//! <out>/_plan.json                        the expanded plan (sealed)
//! <out>/_manifest.json                    status of every replica (sealed; derived, rewritten)
//! <out>/_schema.json                      the data dictionary with the dataset's provenance (sealed)
//! <out>/_locks/<writer>.lock              flock-ed by a running writer (a shard of a run)
//! <out>/_staging/<id>.data                a finished replica: its tables, then its record
//! <out>/_staging/<id>.done.json           the second copy of that record (sealed)
//! <out>/_pending/<stem>/<table>.parquet   a commit's files before they are published
//! <out>/_commits/<stem>.json              what a commit holds, with hashes (sealed)
//! <out>/data/<table>/part-<stem>.parquet  the compacted tables readers open
//! <out>/data/<table>/schema.parquet       the table's columns without rows ([`empty`])
//! ```
//!
//! "Sealed" files end with a SHA-256 of all their bytes ([`seal`]); every compacted file
//! carries its part of its commit's record in its Parquet key-value metadata
//! ([`commit::COMMIT_KEY`]), so a commit record is stored once per table file as well.
//!
//! # Commit protocol
//!
//! Every step below is followed by a crash point ([`crash`]); `tests/crash_points.rs` stops the
//! process at each one in turn and checks what a reader sees and what the next writer does.
//!
//! **Staging a replica.** Its tables and its record are written to `_staging/<id>.data` under
//! a temporary name and renamed (the replica is finished once the name exists); then the
//! record's copy `<id>.done.json`. Not synced: a killed process loses nothing the kernel holds;
//! after a power loss a staged replica whose bytes did not reach the disk fails its checksums
//! and runs again. Readers of `data/` never see staged replicas; the store's own readers do.
//!
//! **A commit** (compaction of staged replicas, in plan order):
//! 1. each table's file is written to `_pending/<stem>/<table>.parquet` and synced, then the
//!    directory. Invariant: nothing refers to these files; a recovering writer that is the only
//!    writer removes a pending directory that has no record.
//! 2. the record `_commits/<stem>.json` is written to a temporary, synced, renamed, and
//!    `_commits/` synced: **the commit point**. From here the replicas are committed: the
//!    files it names are never deleted while it exists, and the store's readers find them in
//!    `_pending/` or `data/`.
//! 3. each file is renamed from `_pending/<stem>/` to `data/<table>/`, and the directory
//!    synced. A reader of `data/<table>` sees a commit's file whole or not at all; a recovering
//!    writer finishes the renames (before it removes any temporary).
//! 4. the staged copies are removed. A recovering writer removes a staged copy only when its
//!    commit's files are all in `data/` with their recorded sizes.
//!
//! **A merge** (`compact --merge`, under a lock on the whole dataset) rewrites every live
//! commit into as few as the row budget allows, replicas in plan order:
//! 1. each part's files under `_pending/<stem>/` (synced), its rows checked against the old
//!    commits' hashes; then its record, whose `merge` field names the merge, the part, the
//!    number of parts and the commits it supersedes. A merge counts once **all its parts are
//!    recorded: the commit point**. Before it, readers see the old commits and a recovering
//!    writer removes the parts' records and files; after it, they see the merged commits.
//! 2. each `data/<table>` is replaced in one `renameat2(RENAME_EXCHANGE)` by a directory of
//!    hard links: its files less the superseded ones plus the merged ones. A reader of
//!    `data/<table>` sees every replica once before the exchange and once after it.
//! 3. the superseded records are removed, the pending directories, and the merged records are
//!    rewritten without their `merge` field (a merge whose superseded records are all gone is
//!    complete, whatever it says).
//!
//! **Removing a damaged commit** (salvage): its intact replicas are staged again, synced (an
//! intact staged copy is kept), then its files are renamed to temporary names and deleted, then
//! its record. A crash in between leaves the replicas both staged and committed; the store
//! reads the intact copy.
//!
//! **What the fsyncs guarantee.** After a power loss, every commit whose record reached the
//! disk has its files (synced before the record) and stays committed; renames of step 3 that
//! did not reach the disk are done again. Staged replicas and the derived files (manifest,
//! schema) may be lost or damaged by a power loss: damaged ones fail their checksums, the
//! replicas run again and the derived files are rewritten.
//!
//! # Integrity and repair
//!
//! A commit records, per replica and table, the row count and a hash of the rows' values
//! ([`content_hash`]); staged replicas record file checksums. [`scan()`] with [`Verify::Full`]
//! recomputes them: a replica whose rows were truncated, flipped, lost or copied from another
//! replica is reported damaged, with its file. A damaged or missing commit record is rebuilt
//! from its files' metadata (and rewritten by `run` or `compact`); a damaged copy of a staged
//! record from the other copy; a file rewritten with the same values (another size) is intact.
//! A writer re-stages the intact replicas of a damaged commit and runs only the damaged ones
//! again.
//!
//! # Nothing outside the dataset
//!
//! Every name read from metadata is validated before it becomes a path (replica ids are 16 hex
//! digits, stems `<index>-<12 hex>`, tables the store's own); a directory of the dataset that is
//! a symbolic link is refused; temporaries have one pattern, `.sgtmp-<random>-<pid>-<host>-<name>`,
//! and only those of dead writers are ever removed, only in the dataset's own directories.
//!
//! # Writers
//!
//! Each writer holds an exclusive `flock` on `_locks/shard-<i>-of-<n>.lock` ([`Lock`]), which
//! the kernel releases when the process dies. Shards of one plan run at the same time; a writer
//! of another plan, or of an overlapping selection, is refused.

pub mod commit;
pub mod crash;
pub mod empty;
pub mod fsx;
pub mod hash;
pub mod lock;
pub mod log;
pub mod merge;
pub mod recover;
pub mod scan;
pub mod seal;
pub mod staging;

pub use commit::{Commit, CommitFile, CommitReplica, MergePart, compact, locate};
pub use empty::{EMPTY_FILE, write_empty_tables};
pub(crate) use fsx::sync_dir;
pub use fsx::tmp_path;
pub use fsx::{
    STALE_AFTER, check_dir, check_output, check_replaceable, clean_temps, draw_output, ensure_dir,
    host, write_file, write_output,
};
pub use hash::{check_schema, content_hash, schema_hash};
pub use lock::{Lock, LockError, LockInfo, live_writers};
pub use log::{Log, commits, read_log};
pub use merge::merge;
pub use recover::{quarantine, recover, remove_commit, salvage};
pub use scan::{MetaDamage, ReplicaState, StoreState, Verify, read_replica_batch, scan};
pub use staging::{StagedFile, StagedReplica, check_staged, stage, unstage};

use std::path::{Path, PathBuf};

/// Staged replicas a writer accumulates before it compacts them.
pub const COMPACT_EVERY: usize = 4096;

/// Rows of the largest table above which a commit is closed and the next one started (bounds
/// the memory of readers, which read one commit's file at a time).
pub const ROWS_PER_COMMIT: usize = 1 << 22;

/// Rows per row group of a compacted file.
const ROW_GROUP_ROWS: usize = 1 << 17;

/// How often a writer refreshes the manifest.
pub const HEARTBEAT: std::time::Duration = std::time::Duration::from_secs(30);

/// The directories of a dataset that the store opens (none may be a link).
pub fn layout_dirs(out: &Path) -> Vec<PathBuf> {
    let mut v: Vec<PathBuf> = ["data", "_staging", "_commits", "_locks", "_pending", "agg"]
        .iter()
        .map(|d| out.join(d))
        .collect();
    for t in crate::io::DataTable::ALL {
        v.push(out.join("data").join(t.name()));
    }
    v
}
