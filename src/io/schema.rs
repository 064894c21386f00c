//! The dataset schema: every table, every column with its type, unit and meaning, declared once
//! and shared by the writers and the readers.
//!
//! A table is declared with [`table!`](crate::table): a column-oriented struct (`Steps`, one
//! `Vec` per column), a row struct (`StepsRow`) to fill it one complete row at a time, and the
//! [`Table`] trait that turns it into Arrow arrays and reads it back from a record batch with the
//! types checked. Every table of a replica starts with the [identity and parameter
//! columns](parameter_columns) (`replica_id`, `sweep`, `point`, `seed_index`, then every
//! registry key that is a column); every aggregate table starts with the [grid point
//! columns](point_columns) (`point` and the parameter columns without `seed`).
//!
//! Column element types: `i32`, `i64` (indices and counts are signed, so that differences do
//! not wrap in pandas, Polars or DuckDB), `f64`, `Option<f64>` (nullable), `bool`, `String`
//! (text), [`Cat`] (a categorical: dictionary-encoded with the column's fixed list of values, the
//! same dictionary in every file, so that readers unify files) and [`Utc`] (microseconds since
//! the Unix epoch, UTC).

use super::IoError;
use crate::params::registry::{self, AnyKey, Kind, Value};
use crate::sweep::ReplicaJob;
use arrow_array::cast::AsArray;
use arrow_array::types::{Float64Type, Int32Type, Int64Type, TimestampMicrosecondType};
use arrow_array::{
    Array, ArrayRef, BooleanArray, DictionaryArray, Float64Array, Int32Array, Int64Array,
    ListArray, RecordBatch, StringArray, TimestampMicrosecondArray,
};
use arrow_schema::{DataType, Field, Schema, TimeUnit};
use serde::Serialize;
use std::collections::HashMap;
use std::path::Path;
use std::sync::Arc;

/// Dictionary-encoded text: few distinct values, read as a categorical.
#[derive(Clone, Debug, Default, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize)]
#[serde(transparent)]
pub struct Cat(pub String);

impl Cat {
    /// The text.
    pub fn as_str(&self) -> &str {
        &self.0
    }
}

impl std::fmt::Display for Cat {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.pad(&self.0)
    }
}

impl From<&str> for Cat {
    fn from(s: &str) -> Self {
        Cat(s.to_string())
    }
}

impl PartialEq<&str> for Cat {
    fn eq(&self, o: &&str) -> bool {
        self.0 == *o
    }
}

/// A UTC timestamp in microseconds since the Unix epoch.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, PartialOrd, Ord, Serialize)]
#[serde(transparent)]
pub struct Utc(pub i64);

/// An element type of a column: its Arrow type and the conversions both ways.
pub trait ColumnType: Sized + Clone {
    /// The Arrow type.
    fn data_type() -> DataType;
    /// Whether the column may hold nulls.
    const NULLABLE: bool = false;
    /// The column as an Arrow array.
    fn to_array(v: &[Self]) -> ArrayRef;
    /// The column as an Arrow array, given the column's fixed values (used by [`Cat`]).
    fn to_array_in(v: &[Self], _values: Option<&[&str]>) -> ArrayRef {
        Self::to_array(v)
    }
    /// The column from an Arrow array; `None` when the array has another type (or nulls where
    /// the type has none).
    fn from_array(a: &dyn Array) -> Option<Vec<Self>>;
    /// The column of `rows` rows for a file written before the column existed, where the type
    /// has a value meaning "not recorded" (`None`: a missing column is an error).
    fn absent(_rows: usize) -> Option<Vec<Self>> {
        None
    }
}

macro_rules! primitive {
    ($t:ty, $arrow:ty, $array:ty, $dt:expr) => {
        impl ColumnType for $t {
            fn data_type() -> DataType {
                $dt
            }
            fn to_array(v: &[Self]) -> ArrayRef {
                Arc::new(<$array>::from(v.to_vec()))
            }
            fn from_array(a: &dyn Array) -> Option<Vec<Self>> {
                (a.data_type() == &$dt && a.null_count() == 0)
                    .then(|| a.as_primitive::<$arrow>().values().to_vec())
            }
        }
    };
}
primitive!(i32, Int32Type, Int32Array, DataType::Int32);
primitive!(i64, Int64Type, Int64Array, DataType::Int64);
primitive!(f64, Float64Type, Float64Array, DataType::Float64);

impl ColumnType for Option<f64> {
    fn data_type() -> DataType {
        DataType::Float64
    }
    const NULLABLE: bool = true;
    fn to_array(v: &[Self]) -> ArrayRef {
        Arc::new(Float64Array::from(v.to_vec()))
    }
    fn from_array(a: &dyn Array) -> Option<Vec<Self>> {
        (a.data_type() == &DataType::Float64)
            .then(|| a.as_primitive::<Float64Type>().iter().collect())
    }
}

impl ColumnType for Option<i32> {
    fn data_type() -> DataType {
        DataType::Int32
    }
    const NULLABLE: bool = true;
    fn to_array(v: &[Self]) -> ArrayRef {
        Arc::new(Int32Array::from(v.to_vec()))
    }
    fn from_array(a: &dyn Array) -> Option<Vec<Self>> {
        (a.data_type() == &DataType::Int32).then(|| a.as_primitive::<Int32Type>().iter().collect())
    }
}

impl ColumnType for Option<i64> {
    fn data_type() -> DataType {
        DataType::Int64
    }
    const NULLABLE: bool = true;
    fn to_array(v: &[Self]) -> ArrayRef {
        Arc::new(Int64Array::from(v.to_vec()))
    }
    fn from_array(a: &dyn Array) -> Option<Vec<Self>> {
        (a.data_type() == &DataType::Int64).then(|| a.as_primitive::<Int64Type>().iter().collect())
    }
}

impl ColumnType for Option<Cat> {
    fn data_type() -> DataType {
        Cat::data_type()
    }
    const NULLABLE: bool = true;
    fn to_array(v: &[Self]) -> ArrayRef {
        let mut values: Vec<&str> = Vec::new();
        for c in v.iter().flatten() {
            if !values.contains(&c.as_str()) {
                values.push(c.as_str());
            }
        }
        Self::to_array_in(v, Some(&values))
    }
    fn to_array_in(v: &[Self], values: Option<&[&str]>) -> ArrayRef {
        let Some(values) = values else {
            return Self::to_array(v);
        };
        let keys: Vec<Option<i32>> = v
            .iter()
            .map(|c| {
                c.as_ref().map(|c| {
                    values
                        .iter()
                        .position(|d| *d == c.as_str())
                        .unwrap_or_else(|| {
                            panic!("'{c}' is not among the column's values {values:?}")
                        }) as i32
                })
            })
            .collect();
        let dict = StringArray::from_iter_values(values);
        Arc::new(
            DictionaryArray::<Int32Type>::try_new(Int32Array::from(keys), Arc::new(dict))
                .expect("keys index the dictionary"),
        )
    }
    fn from_array(a: &dyn Array) -> Option<Vec<Self>> {
        let t = texts(a)?;
        Some(
            t.into_iter()
                .enumerate()
                .map(|(i, s)| (!a.is_null(i)).then_some(Cat(s)))
                .collect(),
        )
    }
}

impl ColumnType for bool {
    fn data_type() -> DataType {
        DataType::Boolean
    }
    fn to_array(v: &[Self]) -> ArrayRef {
        Arc::new(BooleanArray::from(v.to_vec()))
    }
    fn from_array(a: &dyn Array) -> Option<Vec<Self>> {
        (a.data_type() == &DataType::Boolean && a.null_count() == 0)
            .then(|| a.as_boolean().iter().map(|b| b.unwrap_or(false)).collect())
    }
}

impl ColumnType for Option<bool> {
    fn data_type() -> DataType {
        DataType::Boolean
    }
    const NULLABLE: bool = true;
    fn to_array(v: &[Self]) -> ArrayRef {
        Arc::new(BooleanArray::from(v.to_vec()))
    }
    fn from_array(a: &dyn Array) -> Option<Vec<Self>> {
        (a.data_type() == &DataType::Boolean).then(|| a.as_boolean().iter().collect())
    }
}

/// The Arrow type of a list of numbers (`list<float64>`, elements nullable).
fn float_list_type() -> DataType {
    DataType::List(Arc::new(Field::new("item", DataType::Float64, true)))
}

/// A list of numbers per row, read as a list column (Polars `List(Float64)`, pandas arrays); a
/// null element is a value that does not exist (an onset never reached). A file written before
/// such a column existed reads as empty lists (nothing recorded).
impl ColumnType for Vec<Option<f64>> {
    fn data_type() -> DataType {
        float_list_type()
    }
    fn to_array(v: &[Self]) -> ArrayRef {
        Arc::new(ListArray::from_iter_primitive::<Float64Type, _, _>(
            v.iter().map(|row| Some(row.iter().copied())),
        ))
    }
    fn from_array(a: &dyn Array) -> Option<Vec<Self>> {
        if a.data_type() != &float_list_type() || a.null_count() != 0 {
            return None;
        }
        let l = a.as_list::<i32>();
        Some(
            (0..l.len())
                .map(|i| l.value(i).as_primitive::<Float64Type>().iter().collect())
                .collect(),
        )
    }
    fn absent(rows: usize) -> Option<Vec<Self>> {
        Some(vec![Vec::new(); rows])
    }
}

/// Text of a plain or dictionary-encoded string array (`None` for other types).
pub fn texts(a: &dyn Array) -> Option<Vec<String>> {
    match a.data_type() {
        DataType::Utf8 => Some(
            a.as_string::<i32>()
                .iter()
                .map(|s| s.unwrap_or_default().to_string())
                .collect(),
        ),
        DataType::Dictionary(k, v) if **k == DataType::Int32 && **v == DataType::Utf8 => {
            let d = a.as_dictionary::<Int32Type>();
            let values = d.values().as_string::<i32>();
            Some(
                d.keys()
                    .iter()
                    .map(|k| k.map_or_else(String::new, |k| values.value(k as usize).to_string()))
                    .collect(),
            )
        }
        _ => None,
    }
}

impl ColumnType for String {
    fn data_type() -> DataType {
        DataType::Utf8
    }
    fn to_array(v: &[Self]) -> ArrayRef {
        Arc::new(StringArray::from_iter_values(v))
    }
    fn from_array(a: &dyn Array) -> Option<Vec<Self>> {
        texts(a)
    }
}

/// A dictionary array whose dictionary is `values` (in that order), whatever the data holds.
pub fn dictionary(v: &[&str], values: &[&str]) -> ArrayRef {
    let keys: Vec<i32> = v
        .iter()
        .map(|x| {
            values
                .iter()
                .position(|d| d == x)
                .unwrap_or_else(|| panic!("'{x}' is not among the column's values {values:?}"))
                as i32
        })
        .collect();
    let dict = StringArray::from_iter_values(values);
    Arc::new(
        DictionaryArray::<Int32Type>::try_new(Int32Array::from(keys), Arc::new(dict))
            .expect("keys index the dictionary"),
    )
}

impl ColumnType for Cat {
    fn data_type() -> DataType {
        DataType::Dictionary(Box::new(DataType::Int32), Box::new(DataType::Utf8))
    }
    fn to_array(v: &[Self]) -> ArrayRef {
        // the values in order of first appearance (only for tables without fixed values)
        let mut values: Vec<&str> = Vec::new();
        for c in v {
            if !values.contains(&c.as_str()) {
                values.push(c.as_str());
            }
        }
        Self::to_array_in(v, Some(&values))
    }
    fn to_array_in(v: &[Self], values: Option<&[&str]>) -> ArrayRef {
        match values {
            Some(values) => dictionary(&v.iter().map(|c| c.as_str()).collect::<Vec<_>>(), values),
            None => Self::to_array(v),
        }
    }
    fn from_array(a: &dyn Array) -> Option<Vec<Self>> {
        texts(a).map(|v| v.into_iter().map(Cat).collect())
    }
}

impl ColumnType for Utc {
    fn data_type() -> DataType {
        DataType::Timestamp(TimeUnit::Microsecond, Some("UTC".into()))
    }
    fn to_array(v: &[Self]) -> ArrayRef {
        Arc::new(
            TimestampMicrosecondArray::from(v.iter().map(|t| t.0).collect::<Vec<_>>())
                .with_timezone("UTC"),
        )
    }
    fn from_array(a: &dyn Array) -> Option<Vec<Self>> {
        matches!(a.data_type(), DataType::Timestamp(TimeUnit::Microsecond, _)).then(|| {
            a.as_primitive::<TimestampMicrosecondType>()
                .values()
                .iter()
                .map(|t| Utc(*t))
                .collect()
        })
    }
}

/// One column of a table, as the data dictionary describes it.
#[derive(Clone, Debug, PartialEq)]
pub struct ColumnDef {
    /// Column name.
    pub name: &'static str,
    /// Arrow type.
    pub data_type: DataType,
    /// May hold nulls.
    pub nullable: bool,
    /// Unit (`F`, `r0`, `1`, `count`, `index`, `category`, ...).
    pub unit: &'static str,
    /// Meaning.
    pub doc: String,
    /// The values of a categorical column (its dictionary, in every file).
    pub values: Option<Vec<&'static str>>,
}

impl ColumnDef {
    /// The Arrow field, with `unit` and `doc` in its metadata.
    pub fn field(&self) -> Field {
        Field::new(self.name, self.data_type.clone(), self.nullable).with_metadata(HashMap::from([
            ("unit".to_string(), self.unit.to_string()),
            ("doc".to_string(), self.doc.clone()),
        ]))
    }
}

/// A table declared with [`table!`](crate::table).
pub trait Table: Sized + Default {
    /// The table's name (its directory under `data/`, or its file under `agg/`).
    const NAME: &'static str;
    /// What one row is.
    const ROW: &'static str;
    /// The table's own columns, in order.
    fn columns() -> Vec<ColumnDef>;
    /// Rows.
    fn len(&self) -> usize;
    /// No rows.
    fn is_empty(&self) -> bool {
        self.len() == 0
    }
    /// The own columns as Arrow arrays, in [`Table::columns`] order.
    fn arrays(&self) -> Vec<ArrayRef>;
    /// Reads the own columns of a batch (other columns are ignored); the error names the file,
    /// the column, and the type found.
    fn from_batch(b: &RecordBatch, path: &Path) -> Result<Self, IoError>;
}

/// One typed column of a batch.
pub fn column<T: ColumnType>(b: &RecordBatch, name: &str, path: &Path) -> Result<Vec<T>, IoError> {
    let Some(c) = b.column_by_name(name) else {
        return T::absent(b.num_rows()).ok_or_else(|| IoError::Format {
            path: path.to_path_buf(),
            message: format!("no column '{name}'"),
        });
    };
    T::from_array(c.as_ref()).ok_or_else(|| IoError::Format {
        path: path.to_path_buf(),
        message: format!(
            "column '{name}' has type {}{}, expected {}",
            c.data_type(),
            if c.null_count() > 0 {
                " with nulls"
            } else {
                ""
            },
            T::data_type()
        ),
    })
}

/// Declares a table: `table! { /// doc  pub struct Steps / StepsRow ("steps", "one row per
/// ...") { /// doc  field: type = "unit", ... } }`.
#[macro_export]
macro_rules! table {
    (@values) => { None::<Vec<&'static str>> };
    (@values $values:expr) => { Some(Vec::from($values)) };
    (
        $(#[$m:meta])*
        pub struct $name:ident / $row:ident ($tname:literal, $what:literal) {
            $( $(#[doc = $doc:literal])+ $field:ident : $ty:ty = $unit:literal $(in $values:expr)?, )*
        }
    ) => {
        $(#[$m])*
        #[derive(Clone, Debug, Default, PartialEq)]
        pub struct $name {
            $( $(#[doc = $doc])+ pub $field: Vec<$ty>, )*
        }

        #[doc = concat!("One row of [`", stringify!($name), "`] (", $what, ").")]
        #[derive(Clone, Debug, PartialEq, serde::Serialize)]
        pub struct $row {
            $( $(#[doc = $doc])+ pub $field: $ty, )*
        }

        impl $name {
            /// Appends one row.
            pub fn push(&mut self, r: $row) {
                $( self.$field.push(r.$field); )*
            }
            /// Row `i`.
            pub fn row(&self, i: usize) -> $row {
                $row { $( $field: self.$field[i].clone(), )* }
            }
        }

        impl $crate::io::schema::Table for $name {
            const NAME: &'static str = $tname;
            const ROW: &'static str = $what;
            fn columns() -> Vec<$crate::io::schema::ColumnDef> {
                use $crate::io::schema::ColumnType;
                vec![$( $crate::io::schema::ColumnDef {
                    name: stringify!($field),
                    data_type: <$ty as ColumnType>::data_type(),
                    nullable: <$ty as ColumnType>::NULLABLE,
                    unit: $unit,
                    doc: concat!($($doc),+).trim().replace("  ", " "),
                    values: $crate::table!(@values $($values)?),
                }, )*]
            }
            #[allow(unreachable_code, reason = "a table always has columns; the fallback is for the macro")]
            fn len(&self) -> usize {
                $( return self.$field.len(); )*
                0
            }
            fn arrays(&self) -> Vec<arrow_array::ArrayRef> {
                use $crate::io::schema::ColumnType;
                vec![$( <$ty as ColumnType>::to_array_in(
                    &self.$field,
                    $crate::table!(@values $($values)?).as_deref(),
                ), )*]
            }
            fn from_batch(
                b: &arrow_array::RecordBatch,
                path: &std::path::Path,
            ) -> Result<Self, $crate::io::IoError> {
                Ok($name { $( $field: $crate::io::schema::column::<$ty>(b, stringify!($field), path)?, )* })
            }
        }
    };
}

/// The tables every replica writes, in write order (`replicas` last: its file marks the replica
/// as done).
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub enum DataTable {
    /// Point positions at chosen records (where the sweep asks for them).
    Snapshots,
    /// One row per record and contacting membrane pair.
    Contacts,
    /// One row per record and membrane.
    Membranes,
    /// One row per record and open component of the pore space (where the sweep asks for it).
    Channels,
    /// One row per record.
    Steps,
    /// One row per replica.
    Replicas,
}

impl DataTable {
    /// Every table, in write order.
    pub const ALL: [DataTable; 6] = [
        DataTable::Snapshots,
        DataTable::Contacts,
        DataTable::Membranes,
        DataTable::Channels,
        DataTable::Steps,
        DataTable::Replicas,
    ];

    /// The table of a directory name under `data/` (`None`: no such table).
    pub fn from_name(name: &str) -> Option<DataTable> {
        DataTable::ALL.into_iter().find(|t| t.name() == name)
    }

    /// The directory name under `data/`.
    pub fn name(self) -> &'static str {
        match self {
            DataTable::Snapshots => Snapshots::NAME,
            DataTable::Contacts => Contacts::NAME,
            DataTable::Membranes => Membranes::NAME,
            DataTable::Channels => Channels::NAME,
            DataTable::Steps => Steps::NAME,
            DataTable::Replicas => Replicas::NAME,
        }
    }

    /// What one row is.
    pub fn row(self) -> &'static str {
        match self {
            DataTable::Snapshots => Snapshots::ROW,
            DataTable::Contacts => Contacts::ROW,
            DataTable::Membranes => Membranes::ROW,
            DataTable::Channels => Channels::ROW,
            DataTable::Steps => Steps::ROW,
            DataTable::Replicas => Replicas::ROW,
        }
    }

    /// The table's own columns (after the identity and parameter columns).
    pub fn columns(self) -> Vec<ColumnDef> {
        match self {
            DataTable::Snapshots => Snapshots::columns(),
            DataTable::Contacts => Contacts::columns(),
            DataTable::Membranes => Membranes::columns(),
            DataTable::Channels => Channels::columns(),
            DataTable::Steps => Steps::columns(),
            DataTable::Replicas => Replicas::columns(),
        }
    }
}

impl std::fmt::Display for DataTable {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

crate::table! {
    /// The `replicas` table: how each replica ended.
    pub struct Replicas / ReplicasRow ("replicas", "one row per replica") {
        /// `done` or `failed`.
        status: Cat = "category" in ["done", "failed"],
        /// Stop reason: converged, max_steps (some relaxation ran out of relax.max_steps), ramped, budget (finite relaxation), burst, tangled, diverged, placement.
        stop: Cat = "category" in replica_stops(),
        /// The stop reason with its message.
        stop_message: String = "text",
        /// Records written.
        n_records: i32 = "count",
        /// Relaxations that ran out of steps.
        n_unconverged: i32 = "count",
        /// Integration steps in total.
        total_steps: i64 = "count",
        /// Integration steps times points.
        point_steps: i64 = "count",
        /// P*l0 at which a fatal stop happened.
        failed_at_p_l0: Option<f64> = "F",
        /// Bulk modulus K = -V dp_w/dV of the compression protocol, at the strain dL/L.
        bulk_modulus: Option<f64> = "F/r0",
        /// The same at half the strain (linearity check).
        bulk_modulus_half: Option<f64> = "F/r0",
        /// Membrane pairs in contact at one end of the strain step and not at the other.
        bulk_contact_changes: Option<i32> = "count",
        /// `ok`, `rearranged` (contacts changed across the step) or `nonlinear` (the two strains differ by more than 10%); null without compression.
        bulk_flag: Option<Cat> = "category" in crate::protocol::BulkFlag::NAMES,
        /// The fractions of record.onset, in order (the same list in every row of a sweep).
        onset_fraction: Vec<Option<f64>> = "1",
        /// Per fraction: P*l0 where the wall force first reaches that fraction of its value at the last inflation record, interpolated linearly between the two bracketing records (null when the last wall force is zero).
        onset_p_l0: Vec<Option<f64>> = "F",
        /// Per fraction: Z at that crossing, interpolated the same way.
        onset_z: Vec<Option<f64>> = "contacts/membrane",
        /// Shear modulus G = (d(p_y - p_x)/d gamma) / 2 of the pure-shear protocol, at the strain g.
        shear_modulus: Option<f64> = "F/r0",
        /// The same at half the strain (linearity check).
        shear_modulus_half: Option<f64> = "F/r0",
        /// Membrane pairs in contact at one end of the shear step and not at the other.
        shear_contact_changes: Option<i32> = "count",
        /// `ok`, `rearranged` or `nonlinear` (the two strains differ by more than 10% of G and by more than 0.01 E/(2 r0)); null without shear.
        shear_flag: Option<Cat> = "category" in crate::protocol::BulkFlag::NAMES,
        /// The engine's physics version.
        physics_version: i32 = "version",
        /// Wall-clock seconds of the simulation (timing: differs between reruns).
        wall_time_s: f64 = "s",
        /// When the replica finished (timing: differs between reruns).
        finished_at: Utc = "UTC",
    }
}

crate::table! {
    /// The `steps` table: one row per recorded pressure step.
    pub struct Steps / StepsRow ("steps", "one row per record") {
        /// Position in the record sequence (0, 1, ...).
        step: i32 = "index",
        /// `inflate`, `compress` or `shear`.
        stage: Cat = "category" in crate::protocol::Stage::NAMES,
        /// Pressure force P*l0.
        p_l0: f64 = "F",
        /// Box side at this record (L, or L(1 -+ dL/L) while compressing).
        box_current: f64 = "r0",
        /// Pure-shear factor s of the box (sides box_current s and box_current / s; 1 but while shearing).
        box_shear: f64 = "1",
        /// Probe diameter w of the open-channel analysis (null when record.channels is off).
        pore_probe: Option<f64> = "r0",
        /// Area where a probe's centre fits (clear of every membrane by (d_c + w)/2), over the box area.
        pore_open_fraction: Option<f64> = "1",
        /// The part of it in components that touch two opposite walls, over the box area.
        pore_spanning_fraction: Option<f64> = "1",
        /// Open components of the pore space.
        pore_components: Option<i32> = "count",
        /// Which pairs of opposite walls an open component joins: none, x, y or xy.
        pore_spans: Option<Cat> = "category" in crate::channels::SPANS,
        /// Fraction of the contacts carrying less than record.open_force times the mean contact force (null without contacts or without the analysis).
        open_contact_fraction: Option<f64> = "1",
        /// Joint view (pores plus the gaps of open contacts, which a solute can pass): which pairs of opposite walls an open component joins.
        joint_spans: Option<Cat> = "category" in crate::channels::SPANS,
        /// Joint view: open area of the components that join two opposite walls, over the box area.
        joint_spanning_fraction: Option<f64> = "1",
        /// Total normal wall force F_w (sum of the four walls).
        f_wall: f64 = "F",
        /// Normal force on the wall x = 0.
        f_wall_left: f64 = "F",
        /// Normal force on the wall x = L.
        f_wall_right: f64 = "F",
        /// Normal force on the wall y = 0.
        f_wall_bottom: f64 = "F",
        /// Normal force on the wall y = L.
        f_wall_top: f64 = "F",
        /// Wall pressure p_w = F_w / (2 (L_x + L_y)), F_w / (4 L) in a square box.
        p_wall: f64 = "F/r0",
        /// Net inflation force over all membranes, x (zero under law area).
        f_inflation_net_x: f64 = "F",
        /// Net inflation force over all membranes, y.
        f_inflation_net_y: f64 = "F",
        /// Area fraction tau = sum a_i / L^2.
        area_fraction: f64 = "1",
        /// Porosity 1 - tau.
        porosity: f64 = "1",
        /// Mean membrane area.
        area_mean: f64 = "r0^2",
        /// Mean membrane-membrane contacts per membrane.
        z: f64 = "contacts/membrane",
        /// Mean wall contacts per membrane.
        z_wall: f64 = "wall contacts/membrane",
        /// Contacting membrane pairs.
        n_contacts: i32 = "count",
        /// Mean contact force magnitude (0 without contacts).
        f_contact_mean: f64 = "F",
        /// Largest point force (how far from balance).
        residual: f64 = "F",
        /// Integration steps spent reaching this record.
        relax_steps: i64 = "count",
        /// Why the relaxation stopped: converged, max_steps (ran out of relax.max_steps: not relaxed, by accident), ramped, or budget (mode finite: the fixed step budget ended it, by design).
        stop: Cat = "category" in crate::relax::StopReason::RECORD_NAMES,
        /// Total energy (law area only; law l0 has none).
        energy: Option<f64> = "F*r0",
        /// Springs + contacts + walls energy.
        energy_elastic: f64 = "F*r0",
        /// Longest spring over its rest length.
        stretch_max: f64 = "l0",
        /// The replica ended with a fatal stop after this record.
        replica_failed: bool = "1",
    }
}

crate::table! {
    /// The `channels` table: one row per record and open component of the pore space
    /// (`record.channels`; see `crate::channels`).
    pub struct Channels / ChannelsRow ("channels", "one row per record and open component of the pore space") {
        /// Record index (as in steps).
        step: i32 = "index",
        /// Component index, largest first.
        component: i32 = "index",
        /// Area where a probe's centre fits in this component.
        area: f64 = "r0^2",
        /// Which pairs of opposite walls it joins: none, x, y or xy.
        spans: Cat = "category" in crate::channels::SPANS,
    }
}

crate::table! {
    /// The `membranes` table: one row per record and membrane.
    pub struct Membranes / MembranesRow ("membranes", "one row per record and membrane") {
        /// Record index (as in steps).
        step: i32 = "index",
        /// Pressure force P*l0.
        p_l0: f64 = "F",
        /// Membrane index.
        membrane: i32 = "index",
        /// Shoelace area a_i.
        area: f64 = "r0^2",
        /// Perimeter.
        perimeter: f64 = "r0",
        /// Reduced area N a_i / L^2.
        reduced_area: f64 = "1",
        /// Area centroid, x.
        cx: f64 = "r0",
        /// Area centroid, y.
        cy: f64 = "r0",
        /// Membranes it touches.
        n_contacts: i32 = "count",
        /// Walls it touches (0-4).
        n_wall_contacts: i32 = "count",
        /// Its surface is frictional: all for friction high, none for zero, the seeded fraction high_fraction for mixed under rules both and either; null under rule pairs (the law belongs to each pair, not to a membrane).
        frictional: Option<bool> = "flag",
        /// Predicted mean contact force F_a = abs(f(P, r_i)) / Z with r_i = sqrt(a_i / pi); null when Z = 0.
        f_a: Option<f64> = "F",
    }
}

crate::table! {
    /// The `contacts` table: one row per record and pair of membranes in contact (the force
    /// membrane j exerts on membrane i).
    pub struct Contacts / ContactsRow ("contacts", "one row per record and contacting membrane pair") {
        /// Record index (as in steps).
        step: i32 = "index",
        /// Pressure force P*l0.
        p_l0: f64 = "F",
        /// Z of the record.
        z: f64 = "contacts/membrane",
        /// First membrane (i < j).
        i: i32 = "index",
        /// Second membrane.
        j: i32 = "index",
        /// Force of j on i, x.
        fx: f64 = "F",
        /// Force of j on i, y.
        fy: f64 = "F",
        /// Magnitude of the force.
        f: f64 = "F",
        /// Component along the centroid line from i to j, positive when compressive.
        f_normal: f64 = "F",
        /// Component across the centroid line (signed).
        f_tangential: f64 = "F",
        /// Active contact terms (point pairs for law high, point-polygon terms for law zero).
        terms: i32 = "count",
        /// Contact law used, `high` or `zero`: `high` for every contact under friction high; under mixed, when both membranes are frictional (rule both), when either is (rule either), or when the pair is one of the seeded fraction (rule pairs).
        law: Cat = "category" in crate::observables::LAWS,
    }
}

crate::table! {
    /// The `snapshots` table: point positions at chosen records.
    pub struct Snapshots / SnapshotsRow ("snapshots", "one row per snapshot and point") {
        /// Record index (as in steps).
        step: i32 = "index",
        /// Pressure force P*l0.
        p_l0: f64 = "F",
        /// Membrane index.
        membrane: i32 = "index",
        /// Point index on its membrane (counter-clockwise).
        vertex: i32 = "index",
        /// Position, x.
        x: f64 = "r0",
        /// Position, y.
        y: f64 = "r0",
    }
}

/// The stop reasons of a replica: every stop reason, and `placement` (could not start).
pub fn replica_stops() -> Vec<&'static str> {
    let mut v = crate::relax::StopReason::RECORD_NAMES.to_vec();
    v.extend_from_slice(crate::relax::StopReason::FATAL_NAMES);
    v.push("placement");
    v
}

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
            "point",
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

/// The grid-point columns that start every aggregate table: `point`, then every parameter
/// column but the seed.
pub fn point_column_defs() -> Vec<ColumnDef> {
    let mut v = vec![ColumnDef {
        name: "point",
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

/// The Arrow type as a reader sees it.
fn type_name(t: &DataType) -> String {
    match t {
        DataType::Dictionary(_, _) => "category".into(),
        DataType::Utf8 => "string".into(),
        DataType::Timestamp(_, _) => "timestamp[us, UTC]".into(),
        DataType::List(f) => format!("list<{}>", type_name(f.data_type())),
        other => other.to_string().to_lowercase(),
    }
}

fn markdown_columns(out: &mut String, cols: &[ColumnDef]) {
    out.push_str("| column | type | unit | meaning |\n|---|---|---|---|\n");
    for c in cols {
        let null = if c.nullable { ", nullable" } else { "" };
        out.push_str(&format!(
            "| `{}` | {}{null} | {} | {} |\n",
            c.name,
            type_name(&c.data_type),
            c.unit,
            c.doc.replace('|', "\\|")
        ));
    }
}

/// The data dictionary (`softgrain schema`): every table with every column's type, unit and
/// meaning, as Markdown.
pub fn markdown_dictionary() -> String {
    use super::agg_schema::FitGroups;
    let mut s = String::from(
        "### Columns of every replica table\n\nEvery file under `data/` starts with these columns (identity, then every parameter of its replica):\n\n",
    );
    markdown_columns(&mut s, &replica_table_columns(Vec::new()));
    for t in DataTable::ALL.into_iter().rev() {
        s.push_str(&format!("\n### `data/{}/` ({})\n\n", t.name(), t.row()));
        markdown_columns(&mut s, &t.columns());
    }
    s.push_str("\n### Columns of every aggregate table\n\nEvery file under `agg/` starts with the grid point: `point`, then every parameter but `seed` (as above).\n");
    s.push_str("\n### Columns of the force groups\n\n`force_hist` and `tail_fits` continue with the force group:\n\n");
    markdown_columns(&mut s, &FitGroups::columns());
    for t in super::agg_schema::AggTable::ALL {
        s.push_str(&format!(
            "\n### `agg/{}.parquet` ({})\n\n",
            t.name(),
            t.row()
        ));
        let own = t.columns();
        // the force groups' columns are listed once, above
        let skip = if t.has_groups() {
            FitGroups::columns().len()
        } else {
            0
        };
        markdown_columns(&mut s, &own[skip..]);
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn list_columns_read_back_and_are_empty_in_files_written_before_them() {
        let mut t = Replicas::default();
        let mut row = ReplicasRow {
            status: Cat::from("done"),
            stop: Cat::from("budget"),
            stop_message: "budget".into(),
            n_records: 3,
            n_unconverged: 0,
            total_steps: 30,
            point_steps: 300,
            failed_at_p_l0: None,
            bulk_modulus: None,
            bulk_modulus_half: None,
            bulk_contact_changes: None,
            bulk_flag: None,
            onset_fraction: vec![Some(0.01), Some(0.5)],
            onset_p_l0: vec![Some(3.5), None],
            onset_z: vec![Some(2.25), None],
            shear_modulus: None,
            shear_modulus_half: None,
            shear_contact_changes: None,
            shear_flag: None,
            physics_version: 8,
            wall_time_s: 1.0,
            finished_at: Utc(0),
        };
        t.push(row.clone());
        row.onset_fraction.clear();
        row.onset_p_l0.clear();
        row.onset_z.clear();
        t.push(row);
        let b = plain_batch(&t);
        let back = Replicas::from_batch(&b, Path::new("r")).unwrap();
        assert_eq!(back, t);
        // a file without the onset columns
        let keep: Vec<usize> = (0..b.num_columns())
            .filter(|&i| !b.schema().field(i).name().starts_with("onset_"))
            .collect();
        let old = b.project(&keep).unwrap();
        let back = Replicas::from_batch(&old, Path::new("r")).unwrap();
        assert_eq!(back.onset_z, vec![Vec::<Option<f64>>::new(); 2]);
        assert_eq!(back.bulk_modulus, t.bulk_modulus);
        // other missing columns stay errors
        let keep: Vec<usize> = (0..b.num_columns())
            .filter(|&i| b.schema().field(i).name() != "total_steps")
            .collect();
        let e = Replicas::from_batch(&b.project(&keep).unwrap(), Path::new("r")).unwrap_err();
        assert!(e.to_string().contains("no column 'total_steps'"), "{e}");
    }

    /// Column names are unique within every table as written (identity, parameters, own).
    #[test]
    fn every_written_table_has_unique_column_names() {
        use super::super::agg_schema::{FitGroups, ForceHist, TailFits};
        let mut tables: Vec<(String, Vec<ColumnDef>)> = DataTable::ALL
            .iter()
            .map(|t| (t.name().to_string(), replica_table_columns(t.columns())))
            .collect();
        let agg = |own: Vec<Vec<ColumnDef>>| {
            let mut v = point_column_defs();
            v.extend(own.into_iter().flatten());
            v
        };
        tables.push((
            "force_hist".into(),
            agg(vec![FitGroups::columns(), ForceHist::columns()]),
        ));
        tables.push((
            "tail_fits".into(),
            agg(vec![FitGroups::columns(), TailFits::columns()]),
        ));
        let mut clashes = Vec::new();
        for (name, cols) in &tables {
            let mut names: Vec<&str> = cols.iter().map(|c| c.name).collect();
            names.sort_unstable();
            for w in names.windows(2).filter(|w| w[0] == w[1]) {
                clashes.push(format!("{name}.{}", w[0]));
            }
        }
        assert!(clashes.is_empty(), "duplicate columns: {clashes:?}");
    }

    #[test]
    fn a_table_reads_back_what_it_wrote_and_names_a_wrong_type() {
        let mut t = Steps::default();
        let mut row = StepsRow {
            step: 3,
            stage: Cat::from("inflate"),
            p_l0: 1.5,
            box_current: 9.0,
            box_shear: 1.0,
            pore_probe: None,
            pore_open_fraction: None,
            pore_spanning_fraction: None,
            pore_components: None,
            pore_spans: None,
            open_contact_fraction: None,
            joint_spans: None,
            joint_spanning_fraction: None,
            f_wall: 2.0,
            f_wall_left: 0.5,
            f_wall_right: 0.5,
            f_wall_bottom: 0.5,
            f_wall_top: 0.5,
            p_wall: 0.1,
            f_inflation_net_x: 0.0,
            f_inflation_net_y: 0.0,
            area_fraction: 0.7,
            porosity: 0.3,
            area_mean: 3.1,
            z: 2.5,
            z_wall: 0.4,
            n_contacts: 12,
            f_contact_mean: 1.1,
            residual: 1e-7,
            relax_steps: 900,
            stop: Cat::from("converged"),
            energy: None,
            energy_elastic: 4.0,
            stretch_max: 1.01,
            replica_failed: false,
        };
        t.push(row.clone());
        row.energy = Some(-1.0);
        row.stop = Cat::from("max_steps");
        t.push(row);
        let b = plain_batch(&t);
        let back = Steps::from_batch(&b, Path::new("x")).unwrap();
        assert_eq!(back, t);
        let wrong = RecordBatch::try_new(
            Arc::new(Schema::new(vec![Field::new(
                "step",
                DataType::Float64,
                false,
            )])),
            vec![Arc::new(Float64Array::from(vec![1.0]))],
        )
        .unwrap();
        let e = Steps::from_batch(&wrong, Path::new("x.parquet")).unwrap_err();
        assert_eq!(
            e.to_string(),
            "x.parquet: column 'step' has type Float64, expected Int32"
        );
    }
}
