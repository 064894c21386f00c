//! Staged replicas: a finished replica's tables in `_staging/` until a commit takes them.
//!
//! `<id>.data` holds each table's own columns as an Arrow IPC file, one after another, then the
//! replica's record (sealed JSON), its length (8 bytes, little endian) and `SGSTAGE1`. It is
//! written under a temporary name and renamed: a data file under its final name is whole, and
//! marks the replica finished. `<id>.done.json` is a second copy of the record (sealed), so
//! that either copy repairs the other.

use super::fsx::{ensure_dir, rerr, valid_id, write_file};
use super::hash::{content_hash, sha256};
use super::{crash, seal};
use crate::io::IoError;
use crate::io::schema::{DataTable, own_columns, with_parameters};
use crate::sweep::ReplicaJob;
use arrow_array::RecordBatch;
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::fs::{self, File};
use std::path::{Path, PathBuf};

const MAGIC: &[u8; 8] = b"SGSTAGE1";

/// One staged table of a replica: an Arrow IPC file at `offset` in the replica's data file.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct StagedFile {
    /// Rows.
    pub rows: u64,
    /// Where its bytes start in the data file.
    pub offset: u64,
    /// Bytes.
    pub bytes: u64,
    /// SHA-256 of the file.
    pub sha256: String,
    /// [`content_hash`] of its rows.
    pub content: String,
}

/// The record of a staged replica: what it wrote and how it ended.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct StagedReplica {
    /// Replica id.
    pub replica_id: String,
    /// Plan index.
    pub index: usize,
    /// `done` or `failed`.
    pub status: String,
    /// Stop reason.
    pub stop: String,
    /// Its tables by name.
    pub tables: BTreeMap<String, StagedFile>,
}

impl StagedReplica {
    /// Bytes of the tables in the data file.
    fn blob_bytes(&self) -> u64 {
        self.tables.values().map(|f| f.bytes).sum()
    }

    /// Whether its fields are possible (ids, table names, offsets in order).
    fn plausible(&self, id: &str) -> bool {
        let mut at = 0;
        self.replica_id == id
            && valid_id(id)
            && self.tables.iter().all(|(t, f)| {
                let ok = DataTable::from_name(t).is_some() && f.offset == at;
                at += f.bytes;
                ok
            })
    }
}

pub(crate) fn staging_root(out: &Path) -> PathBuf {
    out.join("_staging")
}

/// The data file of a staged replica.
pub(crate) fn staged_data(out: &Path, id: &str) -> PathBuf {
    staging_root(out).join(format!("{id}.data"))
}

/// The second copy of a staged replica's record.
pub(crate) fn staged_done(out: &Path, id: &str) -> PathBuf {
    staging_root(out).join(format!("{id}.done.json"))
}

/// Removes a replica's staged files (its record first: a data file alone is still whole).
pub fn unstage(out: &Path, id: &str) {
    if !valid_id(id) {
        return;
    }
    let _ = fs::remove_file(staged_done(out, id));
    let _ = fs::remove_file(staged_data(out, id));
    crash::point("unstage");
}

/// An Arrow IPC file of one batch.
fn ipc_bytes(b: &RecordBatch, path: &Path) -> Result<Vec<u8>, IoError> {
    let perr = |e: arrow_schema::ArrowError| IoError::Format {
        path: path.to_path_buf(),
        message: format!("arrow ipc: {e}"),
    };
    let mut w = arrow_ipc::writer::FileWriter::try_new(Vec::new(), &b.schema()).map_err(perr)?;
    w.write(b).map_err(perr)?;
    w.finish().map_err(perr)?;
    w.into_inner().map_err(perr)
}

/// The batch of the bytes of an Arrow IPC file (`path`: for errors).
fn read_ipc_bytes(bytes: Vec<u8>, path: &Path) -> Result<RecordBatch, IoError> {
    let perr = |e: arrow_schema::ArrowError| IoError::Format {
        path: path.to_path_buf(),
        message: format!("arrow ipc: {e}"),
    };
    let r =
        arrow_ipc::reader::FileReader::try_new(std::io::Cursor::new(bytes), None).map_err(perr)?;
    let schema = r.schema();
    let batches = r.collect::<Result<Vec<_>, _>>().map_err(perr)?;
    arrow_select::concat::concat_batches(&schema, &batches).map_err(perr)
}

/// The bytes of a staged table.
pub(crate) fn staged_bytes(out: &Path, id: &str, f: &StagedFile) -> Result<Vec<u8>, IoError> {
    use std::io::{Read, Seek, SeekFrom};
    let p = staged_data(out, id);
    let mut file = File::open(&p).map_err(rerr(&p))?;
    let len = file.metadata().map_err(rerr(&p))?.len();
    if f.offset.checked_add(f.bytes).is_none_or(|e| e > len) {
        return Err(IoError::Format {
            path: p,
            message: "shorter than its record says".into(),
        });
    }
    file.seek(SeekFrom::Start(f.offset)).map_err(rerr(&p))?;
    let mut buf = vec![0u8; f.bytes as usize];
    file.read_exact(&mut buf).map_err(rerr(&p))?;
    Ok(buf)
}

/// A staged table's full batch (identity and parameter columns rebuilt from `job`), checked
/// against its checksum.
pub(crate) fn read_staged_table(
    out: &Path,
    job: &ReplicaJob,
    sweep: &str,
    f: &StagedFile,
) -> Result<RecordBatch, IoError> {
    let p = staged_data(out, &job.id);
    let bytes = staged_bytes(out, &job.id, f)?;
    if sha256(&bytes) != f.sha256 {
        return Err(IoError::Format {
            path: p,
            message: format!(
                "replica {}: its staged file differs from what was written; `softgrain run` redoes it",
                job.id
            ),
        });
    }
    let own = read_ipc_bytes(bytes, &p)?;
    Ok(with_parameters(job, sweep, &own))
}

/// Stages a finished replica: each table's own columns and the record, in one data file
/// (temporary name, then renamed: the replica is finished), then the record's second copy.
/// `durable`: sync both (a re-staged committed replica must survive a power loss before its
/// commit is removed).
pub fn stage(
    out: &Path,
    id: &str,
    index: usize,
    status: &str,
    stop: &str,
    tables: &[(DataTable, RecordBatch)],
    durable: bool,
) -> Result<(), IoError> {
    let root = staging_root(out);
    ensure_dir(&root)?;
    let data_path = staged_data(out, id);
    // blobs in the order of the record's keys, so that offsets follow one another
    let mut blobs: BTreeMap<String, (Vec<u8>, &RecordBatch)> = BTreeMap::new();
    for (t, batch) in tables {
        let bytes = ipc_bytes(&own_columns(batch), &data_path)?;
        blobs.insert(t.name().to_string(), (bytes, batch));
    }
    let mut files = BTreeMap::new();
    let mut data = Vec::new();
    for (name, (bytes, batch)) in &blobs {
        files.insert(
            name.clone(),
            StagedFile {
                rows: batch.num_rows() as u64,
                offset: data.len() as u64,
                bytes: bytes.len() as u64,
                sha256: sha256(bytes),
                content: content_hash(batch, 0..batch.num_rows()),
            },
        );
        data.extend_from_slice(bytes);
    }
    let done = StagedReplica {
        replica_id: id.to_string(),
        index,
        status: status.to_string(),
        stop: stop.to_string(),
        tables: files,
    };
    let trailer = seal::seal_json_compact(&done);
    data.extend_from_slice(&trailer);
    data.extend_from_slice(&(trailer.len() as u64).to_le_bytes());
    data.extend_from_slice(MAGIC);
    write_file(&data_path, &data, durable)?;
    write_file(&staged_done(out, id), &seal::seal_json(&done), durable)
}

/// The record in a data file's trailer.
fn trailer_record(out: &Path, id: &str) -> Result<StagedReplica, String> {
    use std::io::{Read, Seek, SeekFrom};
    let p = staged_data(out, id);
    let mut f = File::open(&p).map_err(|e| format!("unreadable ({e})"))?;
    let len = f.metadata().map_err(|e| e.to_string())?.len();
    if len < 16 {
        return Err("too short".into());
    }
    let mut tail = [0u8; 16];
    f.seek(SeekFrom::Start(len - 16))
        .map_err(|e| e.to_string())?;
    f.read_exact(&mut tail).map_err(|e| e.to_string())?;
    if &tail[8..] != MAGIC {
        return Err("no record at its end".into());
    }
    let n = u64::from_le_bytes(tail[..8].try_into().expect("8 bytes"));
    if n > len - 16 || n > 1 << 26 {
        return Err("impossible record length".into());
    }
    let mut rec = vec![0u8; n as usize];
    f.seek(SeekFrom::Start(len - 16 - n))
        .map_err(|e| e.to_string())?;
    f.read_exact(&mut rec).map_err(|e| e.to_string())?;
    let r: StagedReplica = seal::open_json(&rec)?;
    if !r.plausible(id) || r.blob_bytes() + n + 16 != len {
        return Err("its record does not describe it".into());
    }
    Ok(r)
}

/// The record copy in `done.json`.
fn done_record(out: &Path, id: &str) -> Result<StagedReplica, String> {
    let bytes = fs::read(staged_done(out, id)).map_err(|e| format!("unreadable ({e})"))?;
    let r: StagedReplica = seal::open_json(&bytes)?;
    if !r.plausible(id) {
        return Err(format!("records replica {}", r.replica_id));
    }
    Ok(r)
}

/// A file and what is wrong with it.
pub(crate) type Fault = (PathBuf, String);

/// A staged replica's record and, when one of its two copies is damaged or missing, what is
/// wrong with it (`Err`: neither copy is intact).
pub(crate) fn staged_record(out: &Path, id: &str) -> Result<(StagedReplica, Option<Fault>), Fault> {
    let data = staged_data(out, id);
    let done = staged_done(out, id);
    match (trailer_record(out, id), done_record(out, id)) {
        (Ok(a), Ok(b)) if a == b => Ok((a, None)),
        (Ok(a), Ok(_)) => Ok((
            a,
            Some((done, "differs from the data file's record".into())),
        )),
        (Ok(a), Err(e)) => Ok((a, Some((done, e)))),
        (Err(e), Ok(b)) if data.exists() => Ok((b, Some((data, format!("its record: {e}"))))),
        (Err(e), _) => Err((data, e)),
    }
}

/// A staged replica's record when it is finished (`None`: not staged, or neither copy intact).
pub(crate) fn read_staged(out: &Path, id: &str) -> Option<StagedReplica> {
    staged_record(out, id).ok().map(|(r, _)| r)
}

/// Rewrites a staged replica's damaged record copy from the intact one.
pub(crate) fn repair_staged(out: &Path, id: &str) -> Result<Option<String>, IoError> {
    let Ok((rec, Some((bad, why)))) = staged_record(out, id) else {
        return Ok(None);
    };
    if bad == staged_done(out, id) {
        write_file(&bad, &seal::seal_json(&rec), false)?;
        return Ok(Some(format!(
            "rewrote {} from its data file ({why})",
            bad.display()
        )));
    }
    // the data file's trailer is damaged: its tables still carry their checksums; the file is
    // rewritten whole when its tables check
    let mut data = Vec::new();
    for f in rec.tables.values() {
        let b = staged_bytes(out, id, f)?;
        if sha256(&b) != f.sha256 {
            return Ok(None);
        }
        data.extend_from_slice(&b);
    }
    let trailer = seal::seal_json_compact(&rec);
    data.extend_from_slice(&trailer);
    data.extend_from_slice(&(trailer.len() as u64).to_le_bytes());
    data.extend_from_slice(MAGIC);
    write_file(&bad, &data, false)?;
    Ok(Some(format!(
        "rewrote the record of {} from its copy ({why})",
        bad.display()
    )))
}

/// The replica ids with staged files, sorted (names that are not ids are never read).
pub(crate) fn staged_ids(out: &Path) -> Vec<String> {
    let Ok(rd) = fs::read_dir(staging_root(out)) else {
        return Vec::new();
    };
    let mut ids: Vec<String> = rd
        .filter_map(Result::ok)
        .filter_map(|e| {
            let n = e.file_name().to_string_lossy().to_string();
            n.strip_suffix(".done.json")
                .or_else(|| n.strip_suffix(".data"))
                .filter(|id| valid_id(id))
                .map(str::to_string)
        })
        .collect();
    ids.sort();
    ids.dedup();
    ids
}

/// Checks a staged replica's decoded batches against its record; returns the first file whose
/// rows differ.
pub fn check_staged(
    out: &Path,
    id: &str,
    batches: &BTreeMap<DataTable, RecordBatch>,
) -> Option<PathBuf> {
    let Some(done) = read_staged(out, id) else {
        return Some(staged_data(out, id));
    };
    for (t, b) in batches {
        let want = done
            .tables
            .get(t.name())
            .map(|f| f.content.as_str())
            .unwrap_or("");
        if content_hash(b, 0..b.num_rows()) != want {
            return Some(staged_data(out, id));
        }
    }
    None
}

/// Whether a staged replica's data file holds what its record says (sizes; `full`: every
/// table's checksum too). The error names the file and what is wrong.
pub(crate) fn check_staged_files(
    out: &Path,
    rec: &StagedReplica,
    full: bool,
) -> Result<(), (PathBuf, String)> {
    let data = staged_data(out, &rec.replica_id);
    let m = fs::metadata(&data).map_err(|_| (data.clone(), "missing".to_string()))?;
    if m.len() < rec.blob_bytes() + 16 {
        return Err((
            data,
            format!(
                "{} bytes, at least {} recorded",
                m.len(),
                rec.blob_bytes() + 16
            ),
        ));
    }
    if full {
        for f in rec.tables.values() {
            match staged_bytes(out, &rec.replica_id, f) {
                Ok(b) if sha256(&b) == f.sha256 => {}
                _ => return Err((data, "checksum mismatch".into())),
            }
        }
    }
    Ok(())
}
