//! Data on disk: the dataset schema ([`schema`]), writing a replica's tables ([`tables`]),
//! reading them back ([`read`]), the dataset directory with its plan and manifest
//! ([`dataset`]), atomic writes and provenance.
//!
//! Layout: `<out>/data/<table>/part-<replica_id>.parquet` for the tables `replicas`, `steps`,
//! `membranes`, `contacts`, `snapshots`; `<out>/_plan.json` (the expanded plan) and
//! `<out>/_manifest.json` (plan hash and the status of every replica). Every file is written to a
//! dot-prefixed temporary name in the same directory, synced, renamed, and the directory synced:
//! a crash leaves either the old state or the complete new file, never a partial one. Readers
//! (pandas, Polars, DuckDB, and [`read`]) ignore dot- and underscore-prefixed names.

pub mod agg_schema;
pub mod dataset;
pub mod read;
pub mod schema;
pub mod store;
pub mod tables;

use std::fs;
use std::path::{Path, PathBuf};

/// A data-layer failure, naming the file.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum IoError {
    /// Creating, writing, syncing or renaming a file failed.
    #[error("{}: {source}", path.display())]
    Write {
        /// The file or directory.
        path: PathBuf,
        /// Cause (a full disk shows up here as "No space left on device").
        source: std::io::Error,
    },
    /// Reading a file failed.
    #[error("{}: {source}", path.display())]
    Read {
        /// The file.
        path: PathBuf,
        /// Cause.
        source: std::io::Error,
    },
    /// Encoding or decoding Parquet failed.
    #[error("{}: parquet: {message}", path.display())]
    Parquet {
        /// The file.
        path: PathBuf,
        /// Cause.
        message: String,
    },
    /// A dataset written at another physics version (never read as this one's, never mixed).
    #[error(
        "{}: this dataset was written at physics version {}; this softgrain is version {}, whose replicas start and compress differently and have other ids: read it with the softgrain that wrote it (its commit is in _schema.json), or run the sweep into a new directory",
        path.display(),
        if *found == 0 { "5 or earlier".to_string() } else { found.to_string() },
        crate::PHYSICS_VERSION
    )]
    OtherVersion {
        /// Its `_plan.json`.
        path: PathBuf,
        /// Its physics version (0: 5 or earlier).
        found: u64,
    },
    /// A file does not have the expected shape.
    #[error("{}: {message}", path.display())]
    Format {
        /// The file.
        path: PathBuf,
        /// What is wrong.
        message: String,
    },
}

/// Writes `bytes` to `path` atomically and durably: a new temporary file with an unguessable
/// name (never following a planted link), synced, renamed, the directory synced
/// ([`store::write_file`]).
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<(), IoError> {
    store::write_file(path, bytes, true)
}

/// Checks that `dir` can be created and written, by writing and removing a probe file (created
/// exclusively under an unguessable name).
pub fn check_writable(dir: &Path) -> Result<(), IoError> {
    fs::create_dir_all(dir).map_err(|source| IoError::Write {
        path: dir.to_path_buf(),
        source,
    })?;
    let probe = dir.join(".write-probe");
    let r = store::write_file(&probe, &[0u8; 4096], true);
    let _ = fs::remove_file(&probe);
    r.map_err(|e| match e {
        IoError::Write { source, .. } => IoError::Write {
            path: dir.to_path_buf(),
            source,
        },
        other => other,
    })
}

/// The commit of the source tree this binary was built from (`<commit>`, `<commit>-dirty`, or
/// a note that it was built outside a git checkout), captured when it was built.
pub fn git_commit() -> String {
    env!("SOFTGRAIN_GIT_COMMIT").to_string()
}

pub use schema::DataTable;
