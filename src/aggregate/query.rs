//! Tail fits straight on data (`softgrain fit`): the rows of many sources (Parquet files,
//! directories of them, glob patterns, or a table of a softgrain dataset), filtered by
//! `--where` conditions, grouped by `--by` columns, one set of tail fits per group.
//!
//! A group's fit depends only on its own rows: samples are put in a canonical order (cluster
//! label, then value) before fitting and the bootstrap stream is a hash of the group's key, so
//! the rows do not depend on the order of the files, on other groups, or on the thread count.

use super::columns::{f64s, strings};
use super::fit::ValidFitSpec;
use crate::io::IoError;
use crate::io::agg_schema::{TailFits, TailFitsRow};
use crate::io::schema::DataTable;
use crate::progress::Meter;
use arrow_array::{Array, ArrayRef, Float64Array, Int64Array, RecordBatch, StringArray};
use arrow_schema::{DataType, Field, Schema};
use rayon::prelude::*;
use std::collections::{BTreeMap, HashMap};
use std::fmt;
use std::path::{Path, PathBuf};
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

/// Where rows come from.
#[derive(Clone, Debug, PartialEq)]
pub enum Source {
    /// A Parquet file (written by softgrain or anything else).
    File(PathBuf),
    /// A table of a softgrain dataset (`DIR/data/<table>`): its finished replicas, compacted and
    /// staged, each checked against the hash recorded when it was written.
    Table {
        /// The dataset directory.
        dataset: PathBuf,
        /// The table.
        table: DataTable,
    },
}

fn format_err(path: &Path, message: String) -> IoError {
    IoError::Format {
        path: path.to_path_buf(),
        message,
    }
}

/// The sources that `paths` name: a file; a directory (every `*.parquet` under it, in name
/// order); a dataset table directory `DIR/data/<table>`; or a glob pattern (`*`, `?`, `[..]`,
/// `**`). A dataset directory itself is refused with the names of its tables.
pub fn resolve(paths: &[PathBuf]) -> Result<Vec<Source>, IoError> {
    let mut out = Vec::new();
    for p in paths {
        if p.exists() {
            resolve_path(p, &mut out)?;
            continue;
        }
        let text = p.to_string_lossy();
        if !text.contains(['*', '?', '[']) {
            return Err(IoError::Read {
                path: p.clone(),
                source: std::io::Error::from(std::io::ErrorKind::NotFound),
            });
        }
        let matches =
            glob::glob(&text).map_err(|e| format_err(p, format!("not a valid pattern: {e}")))?;
        let mut found: Vec<PathBuf> = Vec::new();
        for m in matches {
            let m = m.map_err(|e| IoError::Read {
                path: e.path().to_path_buf(),
                source: std::io::Error::other(e.error().to_string()),
            })?;
            found.push(m);
        }
        if found.is_empty() {
            return Err(format_err(p, "no file matches this pattern".into()));
        }
        found.sort();
        for m in &found {
            resolve_path(m, &mut out)?;
        }
    }
    Ok(out)
}

fn dataset_table(dir: &Path) -> Option<(PathBuf, DataTable)> {
    let name = dir.file_name()?.to_str()?;
    let data = dir.parent()?;
    if data.file_name()? != "data" {
        return None;
    }
    let root = data.parent()?;
    if !root.join("_plan.json").is_file() {
        return None;
    }
    let table = DataTable::ALL.into_iter().find(|t| t.name() == name)?;
    Some((root.to_path_buf(), table))
}

fn resolve_path(p: &Path, out: &mut Vec<Source>) -> Result<(), IoError> {
    if p.is_file() {
        out.push(Source::File(p.to_path_buf()));
        return Ok(());
    }
    if p.join("_plan.json").is_file() {
        let names: Vec<String> = DataTable::ALL
            .iter()
            .map(|t| p.join("data").join(t.name()).display().to_string())
            .collect();
        return Err(format_err(
            p,
            format!(
                "a softgrain dataset: name one of its tables ({})",
                names.join(", ")
            ),
        ));
    }
    if let Some((dataset, table)) = dataset_table(p) {
        out.push(Source::Table { dataset, table });
        return Ok(());
    }
    let mut files = Vec::new();
    let mut stack = vec![p.to_path_buf()];
    while let Some(d) = stack.pop() {
        let rd = std::fs::read_dir(&d).map_err(|e| IoError::Read {
            path: d.clone(),
            source: e,
        })?;
        for e in rd {
            let e = e.map_err(|e| IoError::Read {
                path: d.clone(),
                source: e,
            })?;
            let path = e.path();
            if path.is_dir() {
                stack.push(path);
            } else if path.extension().is_some_and(|x| x == "parquet") {
                files.push(path);
            }
        }
    }
    if files.is_empty() {
        return Err(format_err(p, "no .parquet file in this directory".into()));
    }
    files.sort();
    out.extend(files.into_iter().map(Source::File));
    Ok(())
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

#[derive(Default)]
struct Acc {
    xs: Vec<f64>,
    labels: Vec<u32>,
    dropped: usize,
}

/// The values of one column of a batch, as its kind needs them.
enum Values {
    Num(Vec<f64>),
    Text(Vec<String>),
}

impl Values {
    fn of(b: &RecordBatch, name: &str, path: &Path) -> Result<(Values, DataType), IoError> {
        let c = b.column_by_name(name).ok_or_else(|| {
            let names: Vec<String> = b
                .schema()
                .fields()
                .iter()
                .map(|f| f.name().clone())
                .collect();
            format_err(
                path,
                format!("no column '{name}' (its columns: {})", names.join(", ")),
            )
        })?;
        let t = c.data_type().clone();
        if let Ok(v) = strings(b, name, path) {
            return Ok((Values::Text(v), t));
        }
        Ok((Values::Num(f64s(b, name, path)?), t))
    }

    fn key(&self, i: usize) -> Key {
        match self {
            Values::Num(v) => Key::Num(v[i]),
            Values::Text(v) => Key::Text(v[i].clone()),
        }
    }
}

fn kind_of(t: &DataType) -> Kind {
    match t {
        DataType::Utf8 | DataType::Dictionary(_, _) => Kind::Text,
        DataType::Float16 | DataType::Float32 | DataType::Float64 => Kind::Real,
        _ => Kind::Integer,
    }
}

/// Numbers equal to 12 significant digits (a sweep's computed grid values, such as 0.1 * 3,
/// match the value as written, 0.3).
fn same(a: f64, b: f64) -> bool {
    (a - b).abs() <= 1e-12 * a.abs().max(b.abs())
}

/// A condition compiled against one batch.
enum Test<'a> {
    Num(&'a [f64], Op, f64),
    Text(&'a [String], bool, &'a str),
}

impl Test<'_> {
    fn pass(&self, i: usize) -> bool {
        match *self {
            Test::Num(v, op, x) => {
                let y = v[i];
                match op {
                    Op::Eq => same(y, x),
                    Op::Ne => !same(y, x),
                    Op::Lt => y < x,
                    Op::Le => y <= x,
                    Op::Gt => y > x,
                    Op::Ge => y >= x,
                }
            }
            Test::Text(v, eq, s) => (v[i] == s) == eq,
        }
    }
}

struct Collector<'q> {
    q: &'q FitQuery,
    by: Option<Vec<ByColumn>>,
    cluster_column: Option<Option<String>>,
    groups: BTreeMap<Vec<Key>, Acc>,
    labels: HashMap<String, u32>,
    label_text: Vec<String>,
    rows_read: usize,
    rows_kept: usize,
}

impl Collector<'_> {
    /// Adds the rows of one batch that meet the conditions to their groups.
    fn add(&mut self, b: &RecordBatch, path: &Path) -> Result<(), IoError> {
        let q = self.q;
        let (samples, _) = Values::of(b, &q.column, path)?;
        let Values::Num(xs) = samples else {
            return Err(format_err(
                path,
                format!("column '{}' is text, not a number", q.column),
            ));
        };
        let cluster = self.cluster_of(b, path)?;
        let cluster_values = match &cluster {
            Some(c) => Some(Values::of(b, c, path)?.0),
            None => None,
        };
        // the conditions
        let mut cond_values = Vec::with_capacity(q.filters.len());
        for f in &q.filters {
            cond_values.push(Values::of(b, &f.column, path)?.0);
        }
        let parsed = tests(q, &cond_values, path)?;
        let by_values = self.by_columns(b, path)?;
        self.rows_read += b.num_rows();
        let mut key = Vec::with_capacity(q.by.len());
        for (i, &x) in xs.iter().enumerate() {
            if !parsed.iter().all(|t| t.pass(i)) {
                continue;
            }
            self.rows_kept += 1;
            key.clear();
            key.extend(by_values.iter().map(|v| v.key(i)));
            if !self.groups.contains_key(&key) {
                self.groups.insert(key.clone(), Acc::default());
            }
            if !x.is_finite() {
                self.groups.get_mut(&key).expect("inserted").dropped += 1;
                continue;
            }
            let label = self.label(cluster_values.as_ref(), i);
            let acc = self.groups.get_mut(&key).expect("inserted");
            acc.xs.push(x);
            acc.labels.push(label);
        }
        Ok(())
    }

    /// The cluster label of row `i` (one number per distinct value, in order of appearance).
    fn label(&mut self, cluster_values: Option<&Values>, i: usize) -> u32 {
        match cluster_values {
            None => u32::MAX,
            Some(v) => {
                let text = match v {
                    Values::Num(v) => v[i].to_string(),
                    Values::Text(v) => v[i].clone(),
                };
                let next = self.label_text.len() as u32;
                *self.labels.entry(text.clone()).or_insert_with(|| {
                    self.label_text.push(text);
                    next
                })
            }
        }
    }

    /// The cluster column of a batch, fixed by the first source.
    fn cluster_of(&mut self, b: &RecordBatch, path: &Path) -> Result<Option<String>, IoError> {
        let q = self.q;
        let cluster = match &q.clusters {
            Clusters::None => None,
            Clusters::Column(c) => Some(c.clone()),
            Clusters::Auto => match &self.cluster_column {
                Some(c) => c.clone(),
                None => b
                    .column_by_name("replica_id")
                    .map(|_| "replica_id".to_string()),
            },
        };
        match &self.cluster_column {
            None => self.cluster_column = Some(cluster.clone()),
            Some(c) if *c != cluster => {
                return Err(format_err(
                    path,
                    format!(
                        "no column '{}' here, though the first source has it (pass --cluster to name another, or --cluster none)",
                        c.as_deref().unwrap_or_default()
                    ),
                ));
            }
            Some(_) => {}
        }
        Ok(cluster)
    }

    /// The grouping columns of a batch, their kinds fixed by the first source.
    fn by_columns(&mut self, b: &RecordBatch, path: &Path) -> Result<Vec<Values>, IoError> {
        let q = self.q;
        let mut by_values = Vec::with_capacity(q.by.len());
        let mut by_defs = Vec::with_capacity(q.by.len());
        for name in &q.by {
            let (v, t) = Values::of(b, name, path)?;
            let field = b.schema().field_with_name(name).cloned().ok();
            by_defs.push(ByColumn {
                name: name.clone(),
                kind: kind_of(&t),
                metadata: field.map(|f| f.metadata().clone()).unwrap_or_default(),
            });
            by_values.push(v);
        }
        match &self.by {
            None => self.by = Some(by_defs),
            Some(first) => {
                for (a, b) in first.iter().zip(&by_defs) {
                    if (a.kind == Kind::Text) != (b.kind == Kind::Text) {
                        return Err(format_err(
                            path,
                            format!(
                                "column '{}' is {} here but {} in the first source",
                                a.name,
                                if b.kind == Kind::Text {
                                    "text"
                                } else {
                                    "numeric"
                                },
                                if a.kind == Kind::Text {
                                    "text"
                                } else {
                                    "numeric"
                                }
                            ),
                        ));
                    }
                }
            }
        }
        Ok(by_values)
    }
}

/// The `--where` conditions on their columns, checked against the columns' kinds.
fn tests<'a>(
    q: &'a FitQuery,
    cond_values: &'a [Values],
    path: &Path,
) -> Result<Vec<Test<'a>>, IoError> {
    let mut parsed = Vec::with_capacity(q.filters.len());
    for (f, v) in q.filters.iter().zip(cond_values) {
        parsed.push(match v {
            Values::Num(v) => {
                let x: f64 = f.value.parse().map_err(|_| {
                    format_err(
                        path,
                        format!(
                            "--where '{f}': column '{}' is numeric and '{}' is not a number",
                            f.column, f.value
                        ),
                    )
                })?;
                Test::Num(v, f.op, x)
            }
            Values::Text(v) => {
                let eq = match f.op {
                    Op::Eq => true,
                    Op::Ne => false,
                    _ => {
                        return Err(format_err(
                            path,
                            format!(
                                "--where '{f}': column '{}' is text; only = and != compare text",
                                f.column
                            ),
                        ));
                    }
                };
                Test::Text(v, eq, f.value.as_str())
            }
        });
    }
    Ok(parsed)
}

/// The rows of every source that meet the conditions, grouped; then every group's tail fits
/// (groups in parallel). `reading` advances by one per file or dataset replica, `fitting` by
/// one per sample fitted.
pub fn fit_sources(
    sources: &[Source],
    q: &FitQuery,
    spec: &ValidFitSpec,
    progress: crate::progress::Progress,
    interval: std::time::Duration,
) -> Result<QueryFit, IoError> {
    let mut c = Collector {
        q,
        by: None,
        cluster_column: None,
        groups: BTreeMap::new(),
        labels: HashMap::new(),
        label_text: Vec::new(),
        rows_read: 0,
        rows_kept: 0,
    };
    let damaged = c.read(sources, progress, interval)?;
    c.require_rows(sources)?;
    let prepared = c.prepare()?;
    drop(c.labels);
    let total: usize = prepared.iter().map(|p| p.1.len()).sum();
    let fitting = Meter::new("fit", total as u64, progress, interval);
    let groups: Vec<GroupFit> = prepared
        .into_par_iter()
        .map(|(key, xs, clusters, n_clusters, dropped)| {
            let text: Vec<String> = key.iter().map(|k| k.to_string()).collect();
            let stream = group_stream(&q.by, &text);
            let rows = spec.fit(&xs, &clusters, stream);
            fitting.inc(xs.len() as u64);
            GroupFit {
                key,
                n: xs.len(),
                dropped,
                clusters: n_clusters,
                rows,
            }
        })
        .collect();
    fitting.finish();
    Ok(QueryFit {
        by: c.by.unwrap_or_default(),
        cluster_column: c.cluster_column.flatten(),
        rows_read: c.rows_read,
        rows_kept: c.rows_kept,
        damaged_skipped: damaged,
        groups,
    })
}

/// One group ready to fit: its key, samples, dense cluster ids, cluster count and the
/// non-finite samples dropped.
type Prepared = (Vec<Key>, Vec<f64>, Vec<u32>, usize, usize);

impl Collector<'_> {
    /// Reads every source (files whole, dataset tables replica by replica); returns the
    /// damaged replicas skipped.
    fn read(
        &mut self,
        sources: &[Source],
        progress: crate::progress::Progress,
        interval: std::time::Duration,
    ) -> Result<usize, IoError> {
        let q = self.q;
        let c = self;
        let mut opened = Vec::with_capacity(sources.len());
        for s in sources {
            opened.push(match s {
                Source::File(_) => (s, None),
                Source::Table { dataset, .. } => (
                    s,
                    Some(crate::io::dataset::Dataset::open(
                        dataset,
                        crate::io::store::Verify::Quick,
                    )?),
                ),
            });
        }
        let units: usize = opened
            .iter()
            .map(|(_, d)| d.as_ref().map_or(1, |d| d.plan.replicas.len()))
            .sum();
        let read = Meter::new("fit: reading", units as u64, progress, interval);
        let mut damaged = 0;
        for (s, d) in &opened {
            match (s, d) {
                (Source::File(p), _) => {
                    let b = crate::io::read::read_table(p)?;
                    c.add(&b, p)?;
                    read.inc(1);
                }
                (Source::Table { dataset, table }, Some(d)) => {
                    let path = dataset.join("data").join(table.name());
                    let before = d.plan.replicas.len();
                    let mut seen = 0;
                    damaged += d.for_each(&[*table], q.skip_damaged, |_, batches| {
                        seen += 1;
                        read.inc(1);
                        match batches.get(table) {
                            Some(b) => c.add(b, &path),
                            None => Ok(()),
                        }
                    })?;
                    read.inc((before - seen) as u64);
                }
                (Source::Table { .. }, None) => unreachable!("every table source is opened"),
            }
        }
        read.finish();
        read.finish();
        Ok(damaged)
    }

    /// No rows read, or none meeting the conditions, is an error naming the sources.
    fn require_rows(&self, sources: &[Source]) -> Result<(), IoError> {
        let (c, q) = (self, self.q);
        if c.rows_read == 0 {
            let what: Vec<String> = sources
                .iter()
                .map(|s| match s {
                    Source::File(p) => p.display().to_string(),
                    Source::Table { dataset, table } => dataset
                        .join("data")
                        .join(table.name())
                        .display()
                        .to_string(),
                })
                .collect();
            return Err(format_err(
                Path::new(&what.join(", ")),
                "no rows here (no finished replica, or empty files)".into(),
            ));
        }
        if c.groups.is_empty() {
            let conds: Vec<String> = q.filters.iter().map(|f| f.to_string()).collect();
            return Err(format_err(
                Path::new(&q.column),
                format!(
                    "no row of the {} rows read meets {}",
                    c.rows_read,
                    conds.join(" and ")
                ),
            ));
        }
        Ok(())
    }

    /// The groups with canonical cluster ids (ranked by label text), optionally normalised by
    /// their means.
    fn prepare(&mut self) -> Result<Vec<Prepared>, IoError> {
        let q = self.q;
        let c = self;
        // canonical cluster ids: by label text
        let n_labels = c.label_text.len();
        let mut order: Vec<u32> = (0..n_labels as u32).collect();
        order.sort_by(|a, b| c.label_text[*a as usize].cmp(&c.label_text[*b as usize]));
        let mut rank = vec![0u32; n_labels];
        for (r, &l) in order.iter().enumerate() {
            rank[l as usize] = r as u32;
        }
        let mut prepared = Vec::with_capacity(c.groups.len());
        for (key, acc) in std::mem::take(&mut c.groups) {
            let mut pairs: Vec<(u32, f64)> = acc
                .xs
                .iter()
                .zip(&acc.labels)
                .map(|(&x, &l)| (if l == u32::MAX { 0 } else { rank[l as usize] }, x))
                .collect();
            pairs.sort_by(|a, b| a.0.cmp(&b.0).then(a.1.total_cmp(&b.1)));
            let mut xs: Vec<f64> = pairs.iter().map(|p| p.1).collect();
            // dense cluster ids of this group (every sample its own without a cluster column)
            let mut clusters = Vec::with_capacity(xs.len());
            let mut n_clusters = 0u32;
            for (i, p) in pairs.iter().enumerate() {
                if c.cluster_column.as_ref().is_some_and(|c| c.is_some()) {
                    if i == 0 || pairs[i - 1].0 != p.0 {
                        n_clusters += 1;
                    }
                    clusters.push(n_clusters - 1);
                } else {
                    clusters.push(i as u32);
                    n_clusters += 1;
                }
            }
            if q.normalize && !xs.is_empty() {
                let m = xs.iter().sum::<f64>() / xs.len() as f64;
                if !(m > 0.0) {
                    let k: Vec<String> = key.iter().map(|k| k.to_string()).collect();
                    return Err(format_err(
                        Path::new(&q.column),
                        format!(
                            "--normalize: the mean of group ({}) is {m}, not positive",
                            k.join(", ")
                        ),
                    ));
                }
                for x in &mut xs {
                    *x /= m;
                }
            }
            prepared.push((key, xs, clusters, n_clusters as usize, acc.dropped));
        }
        Ok(prepared)
    }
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
