//! Tail fits straight on data (`softgrain fit`): the rows of many sources (Parquet files,
//! directories of them, glob patterns, or a table of a softgrain dataset), filtered by
//! `--where` conditions, grouped by `--by` columns, one set of tail fits per group.
//!
//! A group's fit depends only on its own rows: samples are put in a canonical order (cluster
//! label, then value) before fitting and the bootstrap stream is a hash of the group's key, so
//! the rows do not depend on the order of the files, on other groups, or on the thread count.

//!
//! Files: [`sources`] (files, directories, globs and dataset tables), [`collect`] (reading
//! the rows that meet the conditions into groups, then fitting each group).

mod collect;
mod sources;

pub use collect::fit_sources;
pub use sources::{Source, resolve};

use crate::io::IoError;
use crate::io::agg_schema::{TailFits, TailFitsRow};
use arrow_array::{ArrayRef, Float64Array, Int64Array, RecordBatch, StringArray};
use arrow_schema::{DataType, Field, Schema};
use std::fmt;
use std::path::Path;
use std::str::FromStr;
use std::sync::Arc;

/// A comparison of a `--where` condition.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Op {
    /// `=` (or `==`).
    Eq,
    /// `!=`.
    Ne,
    /// `<`.
    Lt,
    /// `<=`.
    Le,
    /// `>`.
    Gt,
    /// `>=`.
    Ge,
}

impl Op {
    fn symbol(self) -> &'static str {
        match self {
            Op::Eq => "=",
            Op::Ne => "!=",
            Op::Lt => "<",
            Op::Le => "<=",
            Op::Gt => ">",
            Op::Ge => ">=",
        }
    }
}

/// One `--where` condition: `column OP value`.
#[derive(Clone, Debug, PartialEq)]
pub struct Filter {
    /// The column.
    pub column: String,
    /// The comparison.
    pub op: Op,
    /// The value as written (a number for numeric columns, any text for text columns).
    pub value: String,
}

impl fmt::Display for Filter {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}{}{}", self.column, self.op.symbol(), self.value)
    }
}

impl FromStr for Filter {
    type Err = String;

    /// `friction=high`, `p_l0>=60`, `n_membranes!=4`, `eps_l0<0.2`.
    fn from_str(s: &str) -> Result<Filter, String> {
        let bad = || {
            format!(
                "'{s}' is not a condition: write COLUMN OP VALUE with OP one of = != < <= > >= (e.g. friction=high, p_l0>=60)"
            )
        };
        let at = s.find(['=', '!', '<', '>']).ok_or_else(bad)?;
        let rest = &s[at..];
        let (op, len) = if rest.starts_with("==") {
            (Op::Eq, 2)
        } else if rest.starts_with("!=") {
            (Op::Ne, 2)
        } else if rest.starts_with("<=") {
            (Op::Le, 2)
        } else if rest.starts_with(">=") {
            (Op::Ge, 2)
        } else if rest.starts_with('=') {
            (Op::Eq, 1)
        } else if rest.starts_with('<') {
            (Op::Lt, 1)
        } else if rest.starts_with('>') {
            (Op::Gt, 1)
        } else {
            return Err(bad());
        };
        let column = s[..at].trim();
        let value = rest[len..].trim();
        if column.is_empty() || value.is_empty() {
            return Err(bad());
        }
        Ok(Filter {
            column: column.to_string(),
            op,
            value: value.to_string(),
        })
    }
}

fn format_err(path: &Path, message: String) -> IoError {
    IoError::Format {
        path: path.to_path_buf(),
        message,
    }
}

/// Which column names the clusters of the cluster bootstrap.
#[derive(Clone, Debug, PartialEq)]
pub enum Clusters {
    /// `replica_id` where the data have it, else every sample its own cluster.
    Auto,
    /// Every sample its own cluster.
    None,
    /// This column (text or numeric).
    Column(String),
}

/// What to fit: the column, the rows and the groups.
#[derive(Clone, Debug)]
pub struct FitQuery {
    /// The column of samples.
    pub column: String,
    /// The clusters of the cluster bootstrap.
    pub clusters: Clusters,
    /// Divide each group's samples by the group's mean first (f / <f>).
    pub normalize: bool,
    /// Rows kept: those meeting every condition.
    pub filters: Vec<Filter>,
    /// Columns whose distinct values make the groups (none: one group).
    pub by: Vec<String>,
    /// Leave damaged replicas of a dataset out (and count them) instead of refusing.
    pub skip_damaged: bool,
}

/// One value of a grouping column.
#[derive(Clone, Debug)]
pub enum Key {
    /// A numeric column's value.
    Num(f64),
    /// A text column's value.
    Text(String),
}

impl PartialEq for Key {
    fn eq(&self, o: &Key) -> bool {
        self.cmp(o) == std::cmp::Ordering::Equal
    }
}
impl Eq for Key {}
impl PartialOrd for Key {
    fn partial_cmp(&self, o: &Key) -> Option<std::cmp::Ordering> {
        Some(self.cmp(o))
    }
}
impl Ord for Key {
    fn cmp(&self, o: &Key) -> std::cmp::Ordering {
        match (self, o) {
            (Key::Num(a), Key::Num(b)) => a.total_cmp(b),
            (Key::Text(a), Key::Text(b)) => a.cmp(b),
            (Key::Num(_), Key::Text(_)) => std::cmp::Ordering::Less,
            (Key::Text(_), Key::Num(_)) => std::cmp::Ordering::Greater,
        }
    }
}

impl fmt::Display for Key {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Key::Num(x) => write!(f, "{x}"),
            Key::Text(s) => write!(f, "{s}"),
        }
    }
}

/// The kind of a grouping column, fixed by the first source that has it.
#[derive(Clone, Debug, PartialEq)]
enum Kind {
    Integer,
    Real,
    Text,
}

/// A grouping column as the output table declares it.
#[derive(Clone, Debug)]
pub struct ByColumn {
    /// Its name.
    pub name: String,
    kind: Kind,
    /// Its metadata in the first source (unit and meaning in softgrain's tables).
    metadata: arrow_schema::Metadata,
}

/// The fits of one group.
#[derive(Clone, Debug)]
pub struct GroupFit {
    /// The group's values of the `--by` columns.
    pub key: Vec<Key>,
    /// Finite samples fitted.
    pub n: usize,
    /// Rows of the group whose sample was not finite (left out).
    pub dropped: usize,
    /// Distinct clusters.
    pub clusters: usize,
    /// The long-format rows.
    pub rows: Vec<TailFitsRow>,
}

/// What [`fit_sources`] found and fitted.
#[derive(Clone, Debug)]
pub struct QueryFit {
    /// The grouping columns.
    pub by: Vec<ByColumn>,
    /// The column naming the clusters (`None`: every sample its own cluster).
    pub cluster_column: Option<String>,
    /// Rows read from every source.
    pub rows_read: usize,
    /// Rows that met every condition.
    pub rows_kept: usize,
    /// Damaged replicas left out (with `skip_damaged`).
    pub damaged_skipped: usize,
    /// The groups in key order.
    pub groups: Vec<GroupFit>,
}

/// The bootstrap stream of a group: a hash of its columns and values (0 for the one group of a
/// fit without `--by`).
fn group_stream(by: &[String], values: &[String]) -> u64 {
    if by.is_empty() {
        return 0;
    }
    let text: Vec<String> = by
        .iter()
        .zip(values)
        .map(|(c, v)| format!("{c}={v}"))
        .collect();
    let h = crate::sweep::seed::sha256_hex(text.join("\u{1f}").as_bytes());
    u64::from_str_radix(&h[..16], 16).expect("hex")
}

/// The long-format table: the `--by` columns (integers as int64, reals as float64, text as
/// string, with the source's unit and meaning), then the tail_fits columns, groups in key order.
pub fn batch(f: &QueryFit) -> RecordBatch {
    let mut t = TailFits::default();
    let mut keys: Vec<&[Key]> = Vec::new();
    for g in &f.groups {
        for r in &g.rows {
            t.push(r.clone());
            keys.push(&g.key);
        }
    }
    let mut fields: Vec<Field> = Vec::new();
    let mut arrays: Vec<ArrayRef> = Vec::new();
    for (k, b) in f.by.iter().enumerate() {
        let num = |key: &[Key]| match &key[k] {
            Key::Num(x) => *x,
            Key::Text(_) => f64::NAN,
        };
        let (dt, a): (DataType, ArrayRef) = match b.kind {
            Kind::Integer => (
                DataType::Int64,
                Arc::new(Int64Array::from_iter_values(
                    keys.iter().map(|key| num(key) as i64),
                )),
            ),
            Kind::Real => (
                DataType::Float64,
                Arc::new(Float64Array::from_iter_values(
                    keys.iter().map(|key| num(key)),
                )),
            ),
            Kind::Text => (
                DataType::Utf8,
                Arc::new(StringArray::from_iter_values(keys.iter().map(
                    |key| match &key[k] {
                        Key::Text(s) => s.clone(),
                        Key::Num(x) => x.to_string(),
                    },
                ))),
            ),
        };
        fields.push(Field::new(&b.name, dt, false).with_metadata(b.metadata.clone()));
        arrays.push(a);
    }
    let own = crate::io::schema::plain_batch(&t);
    for (field, a) in own.schema().fields().iter().zip(own.columns()) {
        fields.push(field.as_ref().clone());
        arrays.push(a.clone());
    }
    RecordBatch::try_new(Arc::new(Schema::new(fields)), arrays)
        .expect("columns match their declarations")
}
