//! Data on disk: the schema of the data tables ([`schema`]) and of the aggregate tables
//! ([`agg_schema`]), a replica's tables built from its records ([`tables`]), reading Parquet
//! back ([`read`]), the dataset directory with its plan, manifest and data dictionary
//! ([`dataset`]), and the crash-safe store that stages, commits and compacts replicas
//! ([`store`]; its protocol is `docs/store.md`, the directory layout `docs/layout.md`).
//!
//! Readers (pandas, Polars, DuckDB, and [`read`]) ignore dot- and underscore-prefixed names, so
//! the store's metadata and temporaries never show up as data. This layer knows the physics'
//! records and the plan, never the runner, the aggregation or the command line.

pub mod agg_schema;
pub mod dataset;
pub mod read;
pub mod schema;
pub mod store;
pub mod tables;

use std::fs;
use std::path::{Path, PathBuf};

/// The Parquet key-value metadata key of every file's provenance.
pub const PROVENANCE_KEY: &str = "softgrain.provenance";

/// The provenance of a file softgrain writes: `engine` and `engine_version` with the fields of
/// `what` (an object: what the file is of and how it was made). Every Parquet file carries one
/// under the key `softgrain.provenance`.
pub fn provenance(what: serde_json::Value) -> serde_json::Value {
    let mut v = serde_json::json!({
        "engine": "softgrain",
        "engine_version": env!("CARGO_PKG_VERSION"),
    });
    if let (Some(map), serde_json::Value::Object(extra)) = (v.as_object_mut(), what) {
        map.extend(extra);
    }
    v
}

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
        "{}: this dataset was written at physics version {}; this softgrain is version {}, whose replicas have other ids and other results or columns: read it with the softgrain that wrote it (its commit is in _schema.json), or run the sweep into a new directory",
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
    // a probe under the tool's own temporary name, created exclusively (nobody else's file)
    let probe = store::tmp_path(&dir.join("write-probe"));
    let r = (|| {
        use std::io::Write;
        let mut f = fs::OpenOptions::new()
            .write(true)
            .create_new(true)
            .open(&probe)?;
        f.write_all(&[0u8; 4096])?;
        f.sync_all()
    })()
    .map_err(|source| IoError::Write {
        path: probe.clone(),
        source,
    });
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

/// A directory written beside `dest` under a temporary name, that replaces `dest` as a whole
/// when [`StagedDir::commit`] is called: readers see the old directory or the complete new one,
/// never a mix. Dropped without a commit (an error, a full disk), it is removed and `dest` is
/// untouched.
pub struct StagedDir {
    tmp: PathBuf,
    dest: PathBuf,
    committed: bool,
}

impl StagedDir {
    /// Creates the temporary directory for `dest` (`.<name>.<host>.<pid>.<random>.tmp`), first
    /// removing those that processes of this machine which no longer run left behind.
    pub fn new(dest: &Path) -> Result<StagedDir, IoError> {
        let parent = dest.parent().unwrap_or(Path::new("."));
        store::check_dir(dest)?;
        // the tool's own temporaries of dead writers only ([`store::clean_temps`])
        store::clean_temps(parent);
        let tmp = store::tmp_path(dest);
        fs::create_dir(&tmp).map_err(|source| IoError::Write {
            path: tmp.clone(),
            source,
        })?;
        Ok(StagedDir {
            tmp,
            dest: dest.to_path_buf(),
            committed: false,
        })
    }

    /// Where to write the new directory's files.
    pub fn path(&self) -> &Path {
        &self.tmp
    }

    /// The path a file of the new directory will have once committed.
    pub fn final_path(&self, file: &Path) -> PathBuf {
        match file.strip_prefix(&self.tmp) {
            Ok(rel) => self.dest.join(rel),
            Err(_) => file.to_path_buf(),
        }
    }

    /// Replaces `dest` by the new directory: one atomic exchange of the two names
    /// (renameat2 RENAME_EXCHANGE) when `dest` exists, a rename when it does not; then the old
    /// directory is removed and the parent synced. Where the filesystem cannot exchange names,
    /// the old directory is renamed aside first (readers may then briefly find no directory,
    /// but never a partial one).
    pub fn commit(mut self) -> Result<(), IoError> {
        let werr = |path: &Path| {
            let path = path.to_path_buf();
            move |source| IoError::Write { path, source }
        };
        if self.dest.exists() {
            use rustix::fs::{CWD, RenameFlags, renameat_with};
            match renameat_with(CWD, &self.tmp, CWD, &self.dest, RenameFlags::EXCHANGE) {
                Ok(()) => {}
                Err(e) if e == rustix::io::Errno::INVAL || e == rustix::io::Errno::NOSYS => {
                    let aside = store::tmp_path(&self.dest);
                    fs::rename(&self.dest, &aside).map_err(werr(&self.dest))?;
                    fs::rename(&self.tmp, &self.dest).map_err(werr(&self.dest))?;
                    fs::rename(&aside, &self.tmp).map_err(werr(&self.tmp))?;
                }
                Err(e) => return Err(werr(&self.dest)(e.into())),
            }
        } else {
            fs::rename(&self.tmp, &self.dest).map_err(werr(&self.dest))?;
        }
        self.committed = true;
        // the old directory now sits at the temporary name
        let _ = fs::remove_dir_all(&self.tmp);
        store::sync_dir(&self.dest);
        Ok(())
    }
}

impl Drop for StagedDir {
    fn drop(&mut self) {
        if !self.committed {
            let _ = fs::remove_dir_all(&self.tmp);
        }
    }
}
