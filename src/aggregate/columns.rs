//! Any numeric column of any Parquet file (written by softgrain, pandas, pyarrow, Spark, ...):
//! typed access with errors that name the file and column, and the tail fits of `softgrain
//! fit`.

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

/// The tail fits of one column of one file (`softgrain fit`).
#[derive(Clone, Debug, PartialEq)]
pub struct ColumnFit {
    /// Finite samples fitted.
    pub n: usize,
    /// Non-finite values dropped.
    pub dropped: usize,
    /// Distinct clusters.
    pub clusters: usize,
    /// The long-format rows.
    pub rows: Vec<crate::io::agg_schema::TailFitsRow>,
}

/// Fits every tail model to `column` of the Parquet file `path`. `cluster` names a column
/// (text or numeric) whose values group the samples for the cluster bootstrap (default: every
/// sample its own cluster); `normalize` divides by the mean first (f / <f>).
pub fn fit_column(
    path: &Path,
    column: &str,
    cluster: Option<&str>,
    normalize: bool,
    spec: &super::fit::ValidFitSpec,
) -> Result<ColumnFit, IoError> {
    let b = crate::io::read::read_table(path)?;
    let xs = f64s(&b, column, path)?;
    let labels: Vec<String> = match cluster {
        Some(c) => match strings(&b, c, path) {
            Ok(v) => v,
            Err(_) => f64s(&b, c, path)?.iter().map(|x| x.to_string()).collect(),
        },
        None => (0..xs.len()).map(|i| i.to_string()).collect(),
    };
    // cluster ids in order of first appearance
    let mut ids: std::collections::BTreeMap<&str, u32> = std::collections::BTreeMap::new();
    for c in &labels {
        let k = ids.len() as u32;
        ids.entry(c.as_str()).or_insert(k);
    }
    let (mut kept, mut cl) = (Vec::with_capacity(xs.len()), Vec::with_capacity(xs.len()));
    for (x, c) in xs.iter().zip(&labels) {
        if x.is_finite() {
            kept.push(*x);
            cl.push(ids[c.as_str()]);
        }
    }
    if normalize {
        let m = kept.iter().sum::<f64>() / kept.len().max(1) as f64;
        if !(m > 0.0) {
            return Err(IoError::Format {
                path: path.to_path_buf(),
                message: format!("--normalize: the mean of '{column}' is {m}, not positive"),
            });
        }
        for x in &mut kept {
            *x /= m;
        }
    }
    Ok(ColumnFit {
        n: kept.len(),
        dropped: xs.len() - kept.len(),
        clusters: ids.len(),
        rows: spec.fit(&kept, &cl, 0),
    })
}
