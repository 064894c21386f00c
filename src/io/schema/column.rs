//! Column element types ([`ColumnType`]): their Arrow types and conversions both ways, the
//! categorical [`Cat`] and [`Choice`] columns, timestamps, and the column declaration
//! [`ColumnDef`].

use crate::params::Choice;
use arrow_array::cast::AsArray;
use arrow_array::types::{Float64Type, Int32Type, Int64Type, TimestampMicrosecondType};
use arrow_array::{
    Array, ArrayRef, BooleanArray, DictionaryArray, Float64Array, Int32Array, Int64Array,
    ListArray, StringArray, TimestampMicrosecondArray,
};
use arrow_schema::{DataType, Field, TimeUnit};
use serde::Serialize;
use std::collections::HashMap;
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
    /// The fixed values of a categorical type (its dictionary), where the type has them.
    fn values() -> Option<Vec<&'static str>> {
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

/// A [`Choice`] enum is a categorical column whose dictionary is its names, in declaration
/// order: readers get the enum back, so that a renamed value fails to compile.
impl<E: Choice> ColumnType for E {
    fn data_type() -> DataType {
        Cat::data_type()
    }
    fn to_array(v: &[Self]) -> ArrayRef {
        dictionary(&v.iter().map(|e| e.name()).collect::<Vec<_>>(), E::NAMES)
    }
    fn from_array(a: &dyn Array) -> Option<Vec<Self>> {
        if a.null_count() > 0 {
            return None;
        }
        texts(a)?.iter().map(|s| E::from_name(s)).collect()
    }
    fn values() -> Option<Vec<&'static str>> {
        Some(E::NAMES.to_vec())
    }
}

impl<E: Choice> ColumnType for Option<E> {
    fn data_type() -> DataType {
        Cat::data_type()
    }
    const NULLABLE: bool = true;
    fn to_array(v: &[Self]) -> ArrayRef {
        let cats: Vec<Option<Cat>> = v.iter().map(|e| e.map(|e| Cat::from(e.name()))).collect();
        <Option<Cat>>::to_array_in(&cats, Some(E::NAMES))
    }
    fn from_array(a: &dyn Array) -> Option<Vec<Self>> {
        <Option<Cat>>::from_array(a)?
            .into_iter()
            .map(|c| match c {
                None => Some(None),
                Some(c) => E::from_name(c.as_str()).map(Some),
            })
            .collect()
    }
    fn values() -> Option<Vec<&'static str>> {
        Some(E::NAMES.to_vec())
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
