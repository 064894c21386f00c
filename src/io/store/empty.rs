//! Every table's zero-row file, `data/<table>/schema.parquet`: the table's columns and types
//! and no rows. With it every table of the schema opens in every reader (pandas, Polars eager
//! and lazy, pyarrow.dataset, DuckDB), also a table the sweep does not record and a table no
//! replica has reached yet, where a directory without files would be an error for Polars and
//! DuckDB. Its bytes follow from the schema alone: `run` and `compact` write it when it is
//! missing or differs; no commit lists it, and the store's scans pass it by.

use super::commit::data_dir;
use super::fsx::{ensure_dir, write_file};
use crate::io::IoError;
use crate::io::schema::{ColumnDef, DataTable, replica_table_columns};
use std::path::{Path, PathBuf};
use std::sync::Arc;

/// The zero-row file's name in each table directory.
pub const EMPTY_FILE: &str = "schema.parquet";

/// Where table `t`'s zero-row file lives.
pub fn empty_path(out: &Path, t: DataTable) -> PathBuf {
    data_dir(out, t.name()).join(EMPTY_FILE)
}

/// The bytes of table `t`'s zero-row file.
pub fn empty_bytes(t: DataTable, path: &Path) -> Result<Vec<u8>, IoError> {
    let fields: Vec<_> = replica_table_columns(t.columns())
        .iter()
        .map(ColumnDef::field)
        .collect();
    let schema = Arc::new(arrow_schema::Schema::new(fields));
    let batch = arrow_array::RecordBatch::new_empty(schema);
    let prov = serde_json::json!({
        "engine": "softgrain",
        "table": t.name(),
        "rows": 0,
        "role": "the table's columns without rows, so that every reader opens the table",
    });
    crate::io::tables::encode(&batch, &prov.to_string(), path)
}

/// Writes every table's zero-row file that is missing or differs; returns how many were
/// written.
pub fn write_empty_tables(out: &Path) -> Result<usize, IoError> {
    let mut n = 0;
    for t in DataTable::ALL {
        let p = empty_path(out, t);
        let want = empty_bytes(t, &p)?;
        if std::fs::read(&p).is_ok_and(|have| have == want) {
            continue;
        }
        ensure_dir(&data_dir(out, t.name()))?;
        write_file(&p, &want, true)?;
        n += 1;
    }
    Ok(n)
}
