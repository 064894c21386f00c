//! Writer locks: an exclusive `flock` on `_locks/<writer>.lock`, held as long as the writer's
//! process holds the open file. The kernel releases it when the process dies, however it dies,
//! so a lock can never outlive its holder; what the file says (pid, host, plan, shard) only
//! names the holder in messages. A lock file that nobody holds is free, whatever it contains.
//!
//! On NFS, `flock` is carried by the server's byte-range locks (Linux 2.6.12 and later): a
//! client that dies loses its locks when its lease expires.

use super::fsx::{clean_temps, ensure_dir, host, rerr, werr};
use crate::io::IoError;
use crate::sweep::Plan;
use rustix::fs::{FlockOperation, flock};
use serde::{Deserialize, Serialize};
use std::fs::{self, File, OpenOptions};
use std::io::{Read, Seek, SeekFrom, Write};
use std::os::unix::fs::OpenOptionsExt;
use std::path::{Path, PathBuf};
use std::time::SystemTime;

/// A writer's lock on its selection of a dataset (released when dropped, or by the kernel
/// when the process dies).
#[derive(Debug)]
pub struct Lock {
    path: PathBuf,
    _file: File,
}

/// What a lock file says of its holder.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct LockInfo {
    /// Which selection: `shard-<i>-of-<n>`.
    pub writer: String,
    /// Process id.
    pub pid: u32,
    /// Host name.
    pub host: String,
    /// Plan hash of the sweep it writes.
    pub plan_hash: String,
    /// Shard `(i, n)`; `(0, 1)` for the whole plan.
    pub shard: (usize, usize),
    /// When the writer started (seconds since the Unix epoch).
    pub started: u64,
}

/// Why a lock cannot be taken.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum LockError {
    /// Another live writer holds an overlapping selection or writes another plan.
    #[error("{dir}: {what} ({holder}); wait for it, or stop it: the lock goes with its process")]
    Busy {
        /// Dataset directory.
        dir: String,
        /// What the other writer does.
        what: String,
        /// Who holds it, as its lock file says (`pid P on H, started S s ago`).
        holder: String,
    },
    /// The lock file cannot be written.
    #[error(transparent)]
    Io(#[from] IoError),
}

fn now_secs() -> u64 {
    SystemTime::now()
        .duration_since(SystemTime::UNIX_EPOCH)
        .map(|d| d.as_secs())
        .unwrap_or(0)
}

/// Whether two selections share replicas.
pub(crate) fn overlap(a: (usize, usize), b: (usize, usize)) -> bool {
    if a.1 == b.1 {
        return a.0 == b.0;
    }
    // different shard counts: shards i mod n and j mod m meet unless gcd(n, m) separates them
    let g = gcd(a.1, b.1);
    a.0 % g == b.0 % g
}

fn gcd(a: usize, b: usize) -> usize {
    if b == 0 { a } else { gcd(b, a % b) }
}

/// Opens a lock file without following a link.
fn open_lock(p: &Path) -> std::io::Result<File> {
    OpenOptions::new()
        .read(true)
        .write(true)
        .create(true)
        .truncate(false)
        .custom_flags(rustix::fs::OFlags::NOFOLLOW.bits() as i32)
        .open(p)
}

/// The holder of a lock file: `None` when nobody holds it; `Some(info)` (what the file says,
/// if it says anything readable) when a live process does.
fn holder(p: &Path) -> Option<Option<LockInfo>> {
    let mut f = OpenOptions::new()
        .read(true)
        .custom_flags(rustix::fs::OFlags::NOFOLLOW.bits() as i32)
        .open(p)
        .ok()?;
    match flock(&f, FlockOperation::NonBlockingLockShared) {
        Ok(()) => {
            let _ = flock(&f, FlockOperation::Unlock);
            None
        }
        Err(_) => {
            let mut s = String::new();
            let _ = f.read_to_string(&mut s);
            Some(serde_json::from_str::<LockInfo>(&s).ok())
        }
    }
}

fn describe(info: &Option<LockInfo>) -> String {
    match info {
        Some(i) => format!(
            "pid {} on {}, started {} s ago",
            i.pid,
            i.host,
            now_secs().saturating_sub(i.started)
        ),
        None => "a live process whose lock file says nothing readable".into(),
    }
}

impl Lock {
    /// Takes the lock of `shard` of `plan` in `out`; refuses when a live writer holds an
    /// overlapping selection or writes another plan.
    pub fn acquire(out: &Path, plan: &Plan, shard: (usize, usize)) -> Result<Lock, LockError> {
        let dir = out.join("_locks");
        ensure_dir(&dir)?;
        clean_temps(&dir);
        let writer = format!("shard-{}-of-{}", shard.0, shard.1);
        let path = dir.join(format!("{writer}.lock"));
        let busy = |what: String, info: &Option<LockInfo>| LockError::Busy {
            dir: out.display().to_string(),
            what,
            holder: describe(info),
        };
        let mut file = open_lock(&path).map_err(werr(&path))?;
        // a reader (`status`) may hold a shared lock for an instant while it asks
        let mut tries = 0;
        while flock(&file, FlockOperation::NonBlockingLockExclusive).is_err() {
            tries += 1;
            if tries == 5 {
                let info = holder(&path).flatten();
                return Err(busy(format!("{writer} is being written"), &info));
            }
            std::thread::sleep(std::time::Duration::from_millis(20));
        }
        // others: a held lock of an overlapping selection or another plan refuses this one
        // (two writers that lock at once both see each other and both refuse: never both run)
        let rd = fs::read_dir(&dir).map_err(rerr(&dir))?;
        for e in rd.filter_map(Result::ok) {
            let p = e.path();
            if p == path || p.extension().is_none_or(|x| x != "lock") {
                continue;
            }
            let Some(info) = holder(&p) else {
                continue; // nobody holds it: a dead writer's file
            };
            let what = match &info {
                None => Some("a writer whose lock file is unreadable is running".to_string()),
                Some(i) if i.plan_hash != plan.hash => Some(format!(
                    "another plan (hash {}) is being written into this directory",
                    i.plan_hash
                )),
                Some(i) if overlap(i.shard, shard) => {
                    Some(format!("{} is being written", i.writer))
                }
                Some(_) => None,
            };
            if let Some(what) = what {
                return Err(busy(what, &info));
            }
        }
        let info = LockInfo {
            writer,
            pid: std::process::id(),
            host: host(),
            plan_hash: plan.hash.clone(),
            shard,
            started: now_secs(),
        };
        let bytes = serde_json::to_vec_pretty(&info).expect("serialises");
        (|| {
            file.set_len(0)?;
            file.seek(SeekFrom::Start(0))?;
            file.write_all(&bytes)
        })()
        .map_err(werr(&path))?;
        Ok(Lock { path, _file: file })
    }

    /// The lock file.
    pub fn path(&self) -> &Path {
        &self.path
    }
}

impl Drop for Lock {
    fn drop(&mut self) {
        // emptied, not removed: removing would let a writer lock a file nobody else can see
        let _ = self._file.set_len(0);
    }
}

/// Live writers of `out` (for `status`): the lock files some process holds.
pub fn live_writers(out: &Path) -> Vec<LockInfo> {
    let dir = out.join("_locks");
    let Ok(rd) = fs::read_dir(&dir) else {
        return Vec::new();
    };
    let mut v: Vec<LockInfo> = rd
        .filter_map(Result::ok)
        .filter(|e| e.path().extension().is_some_and(|x| x == "lock"))
        .filter_map(|e| {
            holder(&e.path()).map(|i| {
                i.unwrap_or(LockInfo {
                    writer: e
                        .path()
                        .file_stem()
                        .map(|s| s.to_string_lossy().to_string())
                        .unwrap_or_default(),
                    pid: 0,
                    host: "?".into(),
                    plan_hash: String::new(),
                    shard: (0, 1),
                    started: 0,
                })
            })
        })
        .collect();
    v.sort_by(|a, b| a.writer.cmp(&b.writer));
    v
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn shard_selections_overlap_exactly_when_they_share_an_index() {
        for n in 1..7usize {
            for m in 1..7usize {
                for i in 0..n {
                    for j in 0..m {
                        let shared = (0..420).any(|k| k % n == i && k % m == j);
                        assert_eq!(overlap((i, n), (j, m)), shared, "{i}/{n} {j}/{m}");
                    }
                }
            }
        }
    }
}
