//! The identity, parameter and grid-point columns that start every table, from the key
//! registry, and the record batches of replica and aggregate tables.

use super::*;
use crate::params::registry::{self, AnyKey, Kind, Value};
use crate::sweep::ReplicaJob;
use arrow_array::{
    Array, ArrayRef, BooleanArray, Float64Array, Int32Array, Int64Array, RecordBatch,
};
use arrow_schema::{DataType, Field, Schema};
use std::sync::Arc;

/// The column type of a registry key.
fn key_type(k: AnyKey) -> (DataType, bool) {
    match k.kind() {
        Kind::Int { hi, .. } | Kind::OptInt { hi, .. } => {
            let t = if hi <= i32::MAX as i64 {
                DataType::Int32
            } else {
                DataType::Int64
            };
            (t, matches!(k.kind(), Kind::OptInt { .. }))
        }
        Kind::Real { .. } => (DataType::Float64, false),
        Kind::OptReal { .. } => (DataType::Float64, true),
        Kind::Choice(_) => (Cat::data_type(), false),
        Kind::Bool => (DataType::Boolean, false),
        Kind::Schedule | Kind::Fractions => (DataType::Float64, false),
    }
}

/// The column of registry key `k`, one row per job.
fn key_array(k: AnyKey, jobs: &[&ReplicaJob]) -> ArrayRef {
    let vals: Vec<Value> = jobs.iter().map(|j| j.value(k)).collect();
    let ints = |v: &[Value]| -> Vec<Option<i64>> {
        v.iter()
            .map(|x| match x {
                Value::Int(i) => Some(*i),
                Value::OptInt(i) => *i,
                _ => None,
            })
            .collect()
    };
    match key_type(k).0 {
        DataType::Int32 => Arc::new(Int32Array::from(
            ints(&vals)
                .into_iter()
                .map(|i| i.map(|i| i as i32))
                .collect::<Vec<_>>(),
        )),
        DataType::Int64 => Arc::new(Int64Array::from(
            ints(&vals).into_iter().collect::<Vec<_>>(),
        )),
        DataType::Boolean => Arc::new(BooleanArray::from(
            vals.iter()
                .map(|v| matches!(v, Value::Bool(true)))
                .collect::<Vec<_>>(),
        )),
        DataType::Float64 => Arc::new(Float64Array::from(
            vals.iter()
                .map(|v| match v {
                    Value::Real(x) => Some(*x),
                    Value::OptReal(x) => *x,
                    _ => None,
                })
                .collect::<Vec<_>>(),
        )),
        _ => {
            let names: Vec<&str> = vals
                .iter()
                .map(|v| match v {
                    Value::Choice(s) => *s,
                    _ => "",
                })
                .collect();
            match k.kind() {
                Kind::Choice(all) => dictionary(&names, all),
                _ => unreachable!("only choices are categorical"),
            }
        }
    }
}

fn key_def(k: AnyKey) -> ColumnDef {
    let (data_type, nullable) = key_type(k);
    ColumnDef {
        name: k.name(),
        data_type,
        nullable,
        unit: k.unit(),
        doc: format!("Parameter `{}`: {}", k.dotted(), k.doc()),
        values: match k.kind() {
            Kind::Choice(all) => Some(all.to_vec()),
            _ => None,
        },
    }
}

/// The identity columns that start every replica table: `replica_id`, `sweep`, `point`,
/// `seed_index`.
pub fn identity_columns() -> Vec<ColumnDef> {
    let def = |name, data_type, unit, doc: &str| ColumnDef {
        name,
        data_type,
        nullable: false,
        unit,
        doc: doc.to_string(),
        values: None,
    };
    vec![
        def(
            "replica_id",
            DataType::Utf8,
            "text",
            "Content id of the replica: a hash of every parameter, its seed and the physics version.",
        ),
        def("sweep", DataType::Utf8, "text", "Name of the sweep."),
        def(
            POINT,
            DataType::Int32,
            "index",
            "Grid point of the sweep (every parameter but the seed).",
        ),
        def(
            "seed_index",
            DataType::Int32,
            "index",
            "Which seed of its grid point (0, 1, ...).",
        ),
    ]
}

/// Every column of a replica table: identity, parameters (every registry key that is a
/// column), then the table's own columns.
pub fn replica_table_columns(own: Vec<ColumnDef>) -> Vec<ColumnDef> {
    let mut v = identity_columns();
    v.extend(registry::columns().map(key_def));
    v.extend(own);
    v
}

/// The identity and parameter columns of `job`, repeated `n` times.
pub fn parameter_columns(job: &ReplicaJob, sweep: &str, n: usize) -> Vec<ArrayRef> {
    let refs = vec![job; n];
    let mut v: Vec<ArrayRef> = vec![
        String::to_array(&vec![job.id.clone(); n]),
        String::to_array(&vec![sweep.to_string(); n]),
        i32::to_array(&vec![job.point as i32; n]),
        i32::to_array(&vec![job.seed_index as i32; n]),
    ];
    v.extend(registry::columns().map(|k| key_array(k, &refs)));
    v
}

/// How many identity and parameter columns start every replica table.
pub fn parameter_column_count() -> usize {
    identity_columns().len() + registry::columns().count()
}

/// A replica table's full batch from its own columns (`own`: the batch without the identity and
/// parameter columns, as staged): the identity and parameter columns of `job` prepended.
pub fn with_parameters(job: &ReplicaJob, sweep: &str, own: &RecordBatch) -> RecordBatch {
    let mut fields: Vec<Field> = replica_table_columns(Vec::new())
        .iter()
        .map(ColumnDef::field)
        .collect();
    fields.extend(own.schema().fields().iter().map(|f| f.as_ref().clone()));
    let mut arrays = parameter_columns(job, sweep, own.num_rows());
    arrays.extend(own.columns().iter().cloned());
    RecordBatch::try_new(Arc::new(Schema::new(fields)), arrays).expect("columns match")
}

/// The own columns of a full replica batch (what is staged).
pub fn own_columns(full: &RecordBatch) -> RecordBatch {
    let k = parameter_column_count();
    let idx: Vec<usize> = (k..full.num_columns()).collect();
    full.project(&idx).expect("in range")
}

/// The name of the grid-point column of every table.
pub const POINT: &str = "point";

/// The grid-point columns that start every aggregate table: `point`, then every parameter
/// column but the seed.
pub fn point_column_defs() -> Vec<ColumnDef> {
    let mut v = vec![ColumnDef {
        name: POINT,
        data_type: DataType::Int32,
        nullable: false,
        unit: "index",
        doc: "Grid point of the sweep (every parameter but the seed).".into(),
        values: None,
    }];
    v.extend(
        registry::columns()
            .filter(|k| k.name() != "seed")
            .map(key_def),
    );
    v
}

/// The grid-point columns of one row per entry of `jobs` (any replica of each row's point).
pub fn point_columns(jobs: &[&ReplicaJob]) -> Vec<ArrayRef> {
    let mut v: Vec<ArrayRef> = vec![i32::to_array(
        &jobs.iter().map(|j| j.point as i32).collect::<Vec<_>>(),
    )];
    v.extend(
        registry::columns()
            .filter(|k| k.name() != "seed")
            .map(|k| key_array(k, jobs)),
    );
    v
}

/// A record batch from column definitions and arrays (checked to match: a mismatch is a bug).
pub fn batch(defs: &[ColumnDef], arrays: Vec<ArrayRef>) -> RecordBatch {
    let schema = Arc::new(Schema::new(
        defs.iter().map(ColumnDef::field).collect::<Vec<_>>(),
    ));
    RecordBatch::try_new(schema, arrays).expect("columns match their declarations")
}

/// The batch of a replica table: identity and parameter columns of `job`, then `table`'s own.
pub fn replica_batch<T: Table>(job: &ReplicaJob, sweep: &str, table: &T) -> RecordBatch {
    let mut arrays = parameter_columns(job, sweep, table.len());
    arrays.extend(table.arrays());
    batch(&replica_table_columns(T::columns()), arrays)
}

/// The columns and arrays of a table, as a part of a wider batch ([`point_batch`]).
pub type Part = (Vec<ColumnDef>, Vec<ArrayRef>);

/// The columns and arrays of `t`.
pub fn part<T: Table>(t: &T) -> Part {
    (T::columns(), t.arrays())
}

/// The batch of an aggregate table: the grid-point columns of each row's job, then the columns
/// of each part (tables of one row per job each).
pub fn point_batch(jobs: &[&ReplicaJob], parts: &[Part]) -> RecordBatch {
    let mut arrays = point_columns(jobs);
    let mut defs = point_column_defs();
    for (d, a) in parts {
        assert!(
            a.iter().all(|a| a.len() == jobs.len()),
            "one grid point per row"
        );
        defs.extend(d.iter().cloned());
        arrays.extend(a.iter().cloned());
    }
    batch(&defs, arrays)
}

/// The batch of a table with its own columns only.
pub fn plain_batch<T: Table>(table: &T) -> RecordBatch {
    batch(&T::columns(), table.arrays())
}
