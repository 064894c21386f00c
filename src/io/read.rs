//! Reading the dataset back: list part files (ignoring dot- and underscore-prefixed names) and
//! read them as typed tables ([`read`]) or as plain Arrow record batches ([`read_table`]); an
//! aggregate file as typed columns with their grid points ([`AggFile`]).

use super::IoError;
use super::schema::{DataTable, Table};
use arrow_array::{RecordBatch, RecordBatchReader};
use parquet::arrow::ProjectionMask;
use parquet::arrow::arrow_reader::ParquetRecordBatchReaderBuilder;
use std::fs::File;
use std::path::{Path, PathBuf};

/// Part files of `table` under `out`, sorted by name.
pub fn part_files(out: &Path, table: DataTable) -> Result<Vec<PathBuf>, IoError> {
    let dir = out.join("data").join(table.name());
    if !dir.exists() {
        return Ok(Vec::new());
    }
    let rd = std::fs::read_dir(&dir).map_err(|source| IoError::Read {
        path: dir.clone(),
        source,
    })?;
    let mut v = Vec::new();
    for e in rd {
        let e = e.map_err(|source| IoError::Read {
            path: dir.clone(),
            source,
        })?;
        let name = e.file_name().to_string_lossy().to_string();
        if name.starts_with('.')
            || name.starts_with('_')
            || !name.ends_with(".parquet")
            || name == super::store::EMPTY_FILE
        {
            continue;
        }
        v.push(e.path());
    }
    v.sort();
    Ok(v)
}

/// Replica id of a part file name (`part-<id>.parquet`).
pub fn part_id(p: &Path) -> Option<String> {
    let n = p.file_name()?.to_str()?;
    Some(
        n.strip_prefix("part-")?
            .strip_suffix(".parquet")?
            .to_string(),
    )
}

fn open(path: &Path) -> Result<ParquetRecordBatchReaderBuilder<File>, IoError> {
    let f = File::open(path).map_err(|source| IoError::Read {
        path: path.to_path_buf(),
        source,
    })?;
    ParquetRecordBatchReaderBuilder::try_new(f).map_err(|e| IoError::Parquet {
        path: path.to_path_buf(),
        message: e.to_string(),
    })
}

/// The Arrow schema of a Parquet file as a reader decodes it (footer only).
pub fn read_schema(path: &Path) -> Result<arrow_schema::SchemaRef, IoError> {
    guarded(path, || Ok(open(path)?.schema().clone()))
}

/// Runs a Parquet read, turning a panic of the reader (which a damaged file can cause: the
/// parquet crate asserts on impossible offsets) into an error that names the file.
fn guarded<T>(path: &Path, f: impl FnOnce() -> Result<T, IoError>) -> Result<T, IoError> {
    std::panic::catch_unwind(std::panic::AssertUnwindSafe(f)).unwrap_or_else(|p| {
        let why = p
            .downcast_ref::<&str>()
            .map(|s| s.to_string())
            .or_else(|| p.downcast_ref::<String>().cloned())
            .unwrap_or_default();
        Err(IoError::Parquet {
            path: path.to_path_buf(),
            message: format!("damaged file (the reader failed: {why})"),
        })
    })
}

/// A whole file as one batch (an empty batch with the file's schema when it has no rows).
pub fn read_table(path: &Path) -> Result<RecordBatch, IoError> {
    guarded(path, || collect(path, open(path)?))
}

fn collect(
    path: &Path,
    builder: ParquetRecordBatchReaderBuilder<File>,
) -> Result<RecordBatch, IoError> {
    let perr = |e: String| IoError::Parquet {
        path: path.to_path_buf(),
        message: e,
    };
    let reader = builder
        .with_batch_size(65_536)
        .build()
        .map_err(|e| perr(e.to_string()))?;
    let schema = reader.schema();
    let batches = reader
        .collect::<Result<Vec<_>, _>>()
        .map_err(|e| perr(e.to_string()))?;
    arrow_select::concat::concat_batches(&schema, &batches).map_err(|e| perr(e.to_string()))
}

/// The own columns of table `T` from a file (only those columns are decoded); the error names
/// the file and the first column that is missing or of another type.
pub fn read<T: Table>(path: &Path) -> Result<T, IoError> {
    guarded(path, || read_unguarded(path))
}

fn read_unguarded<T: Table>(path: &Path) -> Result<T, IoError> {
    let builder = open(path)?;
    let names: Vec<&str> = T::columns().iter().map(|c| c.name).collect();
    let fields = builder.schema().fields();
    let mut roots = Vec::with_capacity(names.len());
    for n in &names {
        match fields.iter().position(|f| f.name() == n) {
            Some(i) => roots.push(i),
            None => {
                return Err(IoError::Format {
                    path: path.to_path_buf(),
                    message: format!(
                        "no column '{n}' (a {} table has {})",
                        T::NAME,
                        names.join(", ")
                    ),
                });
            }
        }
    }
    let mask = ProjectionMask::roots(builder.parquet_schema(), roots);
    let b = collect(path, builder.with_projection(mask))?;
    T::from_batch(&b, path)
}

/// The key-value metadata `key` of a file.
pub fn file_metadata(path: &Path, key: &str) -> Result<Option<String>, IoError> {
    let b = guarded(path, || open(path))?;
    let kv = b.metadata().file_metadata().key_value_metadata();
    Ok(kv.and_then(|kv| {
        kv.iter()
            .find(|k| k.key == key)
            .and_then(|k| k.value.clone())
    }))
}

/// One aggregate table file under `agg/`, read once: its rows' grid points and its own columns
/// as the typed table that [`crate::table!`] declares (a renamed column fails to compile).
#[derive(Debug)]
pub struct AggFile {
    /// The file.
    pub path: PathBuf,
    batch: RecordBatch,
}

impl AggFile {
    /// Reads `table` of the dataset `dir`; `None` when the dataset has no such file.
    pub fn open(
        dir: &Path,
        table: super::agg_schema::AggTable,
    ) -> Result<Option<AggFile>, IoError> {
        let path = table.path(dir);
        if !path.exists() {
            return Ok(None);
        }
        let batch = read_table(&path)?;
        Ok(Some(AggFile { path, batch }))
    }

    /// Rows.
    pub fn len(&self) -> usize {
        self.batch.num_rows()
    }

    /// No rows.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// The grid point of every row.
    pub fn points(&self) -> Result<Vec<usize>, IoError> {
        let v = super::schema::column::<i32>(&self.batch, super::schema::POINT, &self.path)?;
        v.into_iter()
            .map(|p| {
                usize::try_from(p).map_err(|_| IoError::Format {
                    path: self.path.clone(),
                    message: format!("negative grid point {p}"),
                })
            })
            .collect()
    }

    /// What the file says of itself (its `softgrain.provenance` metadata), where it is JSON.
    pub fn provenance(&self) -> Option<serde_json::Value> {
        let text = file_metadata(&self.path, super::PROVENANCE_KEY).ok()??;
        serde_json::from_str(&text).ok()
    }

    /// The columns of `T` (the table's own, or [`super::agg_schema::FitGroups`] of a force
    /// table).
    pub fn read<T: Table>(&self) -> Result<T, IoError> {
        T::from_batch(&self.batch, &self.path)
    }
}
