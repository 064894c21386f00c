//! Any numeric or text column of any Parquet file (written by softgrain, pandas, pyarrow, Spark,
//! ...): typed access with errors that name the file and column.

use crate::io::IoError;
use arrow_array::cast::AsArray;
use arrow_array::types::{
    Float32Type, Float64Type, Int8Type, Int16Type, Int32Type, Int64Type, UInt8Type, UInt16Type,
    UInt32Type, UInt64Type,
};
use arrow_array::{Array, RecordBatch};
use arrow_schema::DataType;
use std::path::Path;

fn missing(path: &Path, name: &str) -> IoError {
    IoError::Format {
        path: path.to_path_buf(),
        message: format!("no column '{name}'"),
    }
}

/// A numeric column as f64 (nulls become NaN).
pub fn f64s(b: &RecordBatch, name: &str, path: &Path) -> Result<Vec<f64>, IoError> {
    let c = b.column_by_name(name).ok_or_else(|| missing(path, name))?;
    macro_rules! conv {
        ($t:ty) => {{
            let a = c.as_primitive::<$t>();
            (0..a.len())
                .map(|i| {
                    if a.is_null(i) {
                        f64::NAN
                    } else {
                        a.value(i) as f64
                    }
                })
                .collect()
        }};
    }
    Ok(match c.data_type() {
        DataType::Float64 => conv!(Float64Type),
        DataType::Float32 => conv!(Float32Type),
        DataType::Int8 => conv!(Int8Type),
        DataType::Int16 => conv!(Int16Type),
        DataType::Int32 => conv!(Int32Type),
        DataType::Int64 => conv!(Int64Type),
        DataType::UInt8 => conv!(UInt8Type),
        DataType::UInt16 => conv!(UInt16Type),
        DataType::UInt32 => conv!(UInt32Type),
        DataType::UInt64 => conv!(UInt64Type),
        other => {
            return Err(IoError::Format {
                path: path.to_path_buf(),
                message: format!("column '{name}' has type {other}, not a number"),
            });
        }
    })
}

/// A text column (plain or dictionary-encoded) as strings.
pub fn strings(b: &RecordBatch, name: &str, path: &Path) -> Result<Vec<String>, IoError> {
    let c = b.column_by_name(name).ok_or_else(|| missing(path, name))?;
    crate::io::schema::texts(c.as_ref()).ok_or_else(|| IoError::Format {
        path: path.to_path_buf(),
        message: format!("column '{name}' is not text"),
    })
}
