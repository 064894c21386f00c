//! The rows of every source that meet the conditions, read into groups with their cluster
//! labels, then each group's tail fits.

use super::*;
use crate::aggregate::columns::{f64s, strings};
use crate::aggregate::fit::ValidFitSpec;
use crate::io::IoError;
use crate::progress::Meter;
use arrow_array::{Array, RecordBatch};
use arrow_schema::DataType;
use rayon::prelude::*;
use std::collections::{BTreeMap, HashMap};
use std::path::Path;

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
