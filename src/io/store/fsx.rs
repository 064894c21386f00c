//! File-system primitives of the store: the tool's own temporary names, atomic writes that never
//! follow a link, directory syncs, the dataset's directories checked for links, and the names
//! read from metadata validated before they become paths.

use super::crash;
use crate::io::IoError;
use sha2::{Digest, Sha256};
use std::fs::{self, File, OpenOptions};
use std::io::Write;
use std::path::{Path, PathBuf};
use std::time::{Duration, SystemTime};

/// A temporary file of another host is removed after this long without a change (its writer
/// cannot be asked whether it runs).
pub const STALE_AFTER: Duration = Duration::from_secs(600);

/// The prefix of every temporary name this tool creates: `.sgtmp-<16 hex>-<pid>-<8 hex of the
/// host name>-<final name>`. Nothing else is ever deleted as a temporary.
const TMP_PREFIX: &str = ".sgtmp-";

pub(crate) fn werr(p: &Path) -> impl FnOnce(std::io::Error) -> IoError + '_ {
    move |source| IoError::Write {
        path: p.to_path_buf(),
        source,
    }
}

pub(crate) fn rerr(p: &Path) -> impl FnOnce(std::io::Error) -> IoError + '_ {
    move |source| IoError::Read {
        path: p.to_path_buf(),
        source,
    }
}

/// This machine's name (for lock files and temporary names).
pub fn host() -> String {
    fs::read_to_string("/proc/sys/kernel/hostname")
        .ok()
        .or_else(|| std::env::var("HOSTNAME").ok())
        .map(|h| h.trim().to_string())
        .filter(|h| !h.is_empty())
        .unwrap_or_else(|| "unknown-host".into())
}

/// 8 hex digits naming this host in temporary names.
fn host_tag() -> String {
    Sha256::digest(host().as_bytes())[..4]
        .iter()
        .map(|b| format!("{b:02x}"))
        .collect()
}

/// Whether process `pid` runs on this machine (`None`: cannot tell here).
pub(crate) fn pid_alive(pid: u32) -> Option<bool> {
    Path::new("/proc/self")
        .exists()
        .then(|| Path::new(&format!("/proc/{pid}")).exists())
}

fn random_u64() -> u64 {
    getrandom::u64().unwrap_or_else(|_| {
        // no entropy source: time and address still make clashes implausible
        let t = SystemTime::now()
            .duration_since(SystemTime::UNIX_EPOCH)
            .map(|d| d.as_nanos() as u64)
            .unwrap_or(0);
        t ^ (&t as *const u64 as u64)
    })
}

/// A temporary name beside `path` that nobody can guess or plant in advance, in the tool's own
/// pattern (`.sgtmp-<16 hex>-<pid>-<host tag>-<name>`).
pub fn tmp_path(path: &Path) -> PathBuf {
    let dir = path.parent().unwrap_or(Path::new("."));
    let name = path.file_name().and_then(|n| n.to_str()).unwrap_or("file");
    dir.join(format!(
        "{TMP_PREFIX}{:016x}-{}-{}-{name}",
        random_u64(),
        std::process::id(),
        host_tag()
    ))
}

/// A temporary name of this tool: its process id and host tag (`None`: not one of ours).
pub(crate) fn own_temp(name: &str) -> Option<(u32, String)> {
    let rest = name.strip_prefix(TMP_PREFIX)?;
    let mut it = rest.splitn(4, '-');
    let rnd = it.next()?;
    let pid = it.next()?;
    let tag = it.next()?;
    it.next()?;
    let hex = |s: &str, n: usize| s.len() == n && s.bytes().all(|b| b.is_ascii_hexdigit());
    (hex(rnd, 16) && hex(tag, 8) && !pid.is_empty() && pid.bytes().all(|b| b.is_ascii_digit()))
        .then(|| Some((pid.parse().ok()?, tag.to_string())))
        .flatten()
}

/// Whether a temporary of this tool named `name` (modified `age` ago) belongs to no live writer:
/// a process of this host that is gone, or another host's file unchanged for [`STALE_AFTER`].
pub(crate) fn temp_is_dead(name: &str, age: Option<Duration>) -> bool {
    let Some((pid, tag)) = own_temp(name) else {
        return false;
    };
    if tag == host_tag() {
        pid != std::process::id() && pid_alive(pid) == Some(false)
    } else {
        age.is_none_or(|a| a > STALE_AFTER)
    }
}

/// Writes `bytes` to `path` through a new temporary file (created exclusively: an existing file
/// or a planted symbolic link makes it fail, never followed), then renames it into place (a
/// link at `path` is replaced, never written through). `durable`: sync the file and the
/// directory too.
pub fn write_file(path: &Path, bytes: &[u8], durable: bool) -> Result<(), IoError> {
    let tmp = tmp_path(path);
    let res = (|| {
        let mut f = OpenOptions::new()
            .write(true)
            .create_new(true)
            .open(&tmp)
            .map_err(werr(&tmp))?;
        f.write_all(bytes).map_err(werr(&tmp))?;
        if durable {
            f.sync_all().map_err(werr(&tmp))?;
        }
        drop(f);
        crash::point("write_file: temporary written");
        fs::rename(&tmp, path).map_err(werr(path))?;
        if durable {
            sync_dir(path);
        }
        crash::point("write_file: renamed into place");
        Ok(())
    })();
    if res.is_err() {
        let _ = fs::remove_file(&tmp);
    }
    res
}

/// Writes a picture or a report: through a fresh temporary beside it, renamed into place (a
/// link there is replaced, never written through; a full disk leaves the old file as it was);
/// refuses a destination that is a FIFO, a device or a directory ([`check_replaceable`]).
pub fn write_output(path: &Path, bytes: &[u8]) -> Result<(), IoError> {
    check_replaceable(path)?;
    write_file(path, bytes, false)
}

/// Writes an output that a library draws into a file it opens itself (a PNG, a GIF): `draw`
/// gets a fresh temporary path beside `path`, which is renamed into place when it succeeds
/// and removed when it fails, as [`write_output`] does with bytes.
pub fn draw_output<E: From<IoError>>(
    path: &Path,
    draw: impl FnOnce(&Path) -> Result<(), E>,
) -> Result<(), E> {
    check_replaceable(path)?;
    let tmp = tmp_path(path);
    let res = draw(&tmp).and_then(|()| fs::rename(&tmp, path).map_err(|e| werr(path)(e).into()));
    if res.is_err() {
        let _ = fs::remove_file(&tmp);
    }
    res
}

/// Refuses an output path that exists and is neither a regular file nor a symbolic link (which
/// is replaced by the new file, never followed).
pub fn check_replaceable(path: &Path) -> Result<(), IoError> {
    match fs::symlink_metadata(path) {
        Ok(m) if m.file_type().is_symlink() => Ok(()),
        _ => check_output(path),
    }
}

/// Refuses an output path that exists and is not a regular file (a link, a FIFO, a device, a
/// directory): for outputs named on the command line (`fit --out`).
pub fn check_output(path: &Path) -> Result<(), IoError> {
    match fs::symlink_metadata(path) {
        Ok(m) if !m.file_type().is_file() => Err(IoError::Format {
            path: path.to_path_buf(),
            message: format!(
                "exists and is {}, not a regular file: softgrain writes only regular files (give another path)",
                kind(&m)
            ),
        }),
        _ => Ok(()),
    }
}

fn kind(m: &fs::Metadata) -> &'static str {
    use std::os::unix::fs::FileTypeExt;
    let t = m.file_type();
    if t.is_symlink() {
        "a symbolic link"
    } else if t.is_dir() {
        "a directory"
    } else if t.is_fifo() {
        "a FIFO"
    } else if t.is_char_device() || t.is_block_device() {
        "a device"
    } else if t.is_socket() {
        "a socket"
    } else {
        "not a regular file"
    }
}

/// Makes a rename in `path`'s directory durable (not every filesystem can sync a directory).
pub(crate) fn sync_dir(path: &Path) {
    if let Some(d) = path.parent() {
        sync_this_dir(d);
    }
}

/// Syncs directory `d` itself.
pub(crate) fn sync_this_dir(d: &Path) {
    if let Ok(f) = File::open(d) {
        let _ = f.sync_all();
    }
}

/// Refuses `dir` when it is a symbolic link or not a directory: the store never follows a link
/// inside a dataset.
pub fn check_dir(dir: &Path) -> Result<(), IoError> {
    match fs::symlink_metadata(dir) {
        Err(_) => Ok(()),
        Ok(m) if m.file_type().is_dir() => Ok(()),
        Ok(m) => Err(IoError::Format {
            path: dir.to_path_buf(),
            message: format!(
                "is {} inside the dataset: softgrain follows no links inside a dataset (replace it by a directory)",
                kind(&m)
            ),
        }),
    }
}

/// Creates `dir` (and its parents inside the dataset), refusing a link on the way.
pub fn ensure_dir(dir: &Path) -> Result<(), IoError> {
    check_dir(dir)?;
    fs::create_dir_all(dir).map_err(werr(dir))?;
    check_dir(dir)
}

/// Removes the dead temporaries of this tool in `dir`: those of a process of this host that is
/// gone, and other hosts' unchanged for [`STALE_AFTER`]; files of any other name are never
/// touched. Returns how many it removed.
pub fn clean_temps(dir: &Path) -> usize {
    if check_dir(dir).is_err() {
        return 0;
    }
    let Ok(rd) = fs::read_dir(dir) else {
        return 0;
    };
    let mut n = 0;
    for e in rd.filter_map(Result::ok) {
        let name = e.file_name().to_string_lossy().to_string();
        let age = e
            .metadata()
            .and_then(|m| m.modified())
            .ok()
            .and_then(|t| t.elapsed().ok());
        if !temp_is_dead(&name, age) {
            continue;
        }
        let p = e.path();
        let gone = match e.file_type() {
            Ok(t) if t.is_dir() => fs::remove_dir_all(&p).is_ok(),
            _ => fs::remove_file(&p).is_ok(),
        };
        n += usize::from(gone);
    }
    n
}

/// A replica id as the plan writes it: 16 lowercase hex digits.
pub fn valid_id(s: &str) -> bool {
    s.len() == 16 && s.bytes().all(|b| matches!(b, b'0'..=b'9' | b'a'..=b'f'))
}

/// A commit stem: a plan index of at least 6 digits, `-`, 12 lowercase hex digits.
pub fn valid_stem(s: &str) -> bool {
    let Some((idx, h)) = s.split_once('-') else {
        return false;
    };
    (6..=20).contains(&idx.len())
        && idx.bytes().all(|b| b.is_ascii_digit())
        && h.len() == 12
        && h.bytes().all(|b| matches!(b, b'0'..=b'9' | b'a'..=b'f'))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn temporaries_are_recognised_by_their_own_pattern_only() {
        let t = tmp_path(Path::new("/x/part-000001-abc.parquet"));
        let name = t.file_name().unwrap().to_str().unwrap();
        assert_eq!(
            own_temp(name),
            Some((std::process::id(), host_tag())),
            "{name}"
        );
        assert!(!temp_is_dead(name, None), "our own temporary is alive");
        for other in [
            ".x.tmp",
            ".report.html.host.123.0123456789abcdef.tmp",
            ".sgtmp-xyz-1-00000000-a",
            ".sgtmp-0123456789abcdef-12-0000000-a",
            "sgtmp-0123456789abcdef-12-00000000-a",
        ] {
            assert_eq!(own_temp(other), None, "{other}");
            assert!(!temp_is_dead(other, Some(Duration::from_secs(1 << 30))));
        }
        let dead = format!(".sgtmp-0123456789abcdef-4194303-{}-f", host_tag());
        assert!(temp_is_dead(&dead, None));
    }

    #[test]
    fn names_from_metadata_are_validated() {
        assert!(valid_id("0123456789abcdef"));
        for bad in [
            "../../outside/x",
            "0123456789ABCDEF",
            "0123",
            "0123456789abcdef0",
        ] {
            assert!(!valid_id(bad), "{bad}");
        }
        assert!(valid_stem("000012-0123456789ab"));
        for bad in [
            "../x",
            "12-0123456789ab",
            "000012-0123456789a/",
            "000012_0123456789ab",
        ] {
            assert!(!valid_stem(bad), "{bad}");
        }
    }
}
