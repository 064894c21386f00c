//! The [`Table`] trait, the [`table!`](crate::table) and [`table_list!`](crate::table_list)
//! declarations.

use super::*;
use crate::io::IoError;
use arrow_array::{Array, ArrayRef, RecordBatch};
use std::path::Path;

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
    (@values $ty:ty) => { <$ty as $crate::io::schema::ColumnType>::values() };
    (@values $ty:ty, $values:expr) => { Some(Vec::from($values)) };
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
                    values: $crate::table!(@values $ty $(, $values)?),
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
                    $crate::table!(@values $ty $(, $values)?).as_deref(),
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

/// Declares a list of tables: an enum with one variant per table declared with
/// [`table!`](crate::table), its `ALL` list in declaration order, and each table's name, row
/// meaning and own columns taken from that declaration (a variant marked `grouped` carries
/// the force-group columns of the aggregate force tables before its own).
#[macro_export]
macro_rules! table_list {
    (
        $(#[$m:meta])*
        pub enum $name:ident {
            $( $(#[doc = $doc:literal])+ $var:ident = $ty:ty $([$grouped:ident])?, )+
        }
    ) => {
        $(#[$m])*
        #[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord, Hash)]
        pub enum $name {
            $( $(#[doc = $doc])+ $var, )+
        }

        impl $name {
            /// Every table, in declaration (write) order.
            pub const ALL: [$name; [$(stringify!($var)),+].len()] = [$($name::$var),+];

            /// The table of a name (`None`: no such table).
            pub fn from_name(name: &str) -> Option<$name> {
                $name::ALL.into_iter().find(|t| t.name() == name)
            }

            /// The table's name: its directory under `data/` or its file stem under `agg/`.
            pub fn name(self) -> &'static str {
                use $crate::io::schema::Table;
                match self { $( $name::$var => <$ty>::NAME, )+ }
            }

            /// What one row is.
            pub fn row(self) -> &'static str {
                use $crate::io::schema::Table;
                match self { $( $name::$var => <$ty>::ROW, )+ }
            }

            /// The columns the table declares itself (after the identity, parameter or grid
            /// point columns).
            pub fn own_columns(self) -> Vec<$crate::io::schema::ColumnDef> {
                use $crate::io::schema::Table;
                match self { $( $name::$var => <$ty>::columns(), )+ }
            }

            /// Whether its rows carry the force-group columns before their own.
            pub fn has_groups(self) -> bool {
                match self { $( $name::$var => false $(|| $crate::table_list!(@grouped $grouped))?, )+ }
            }
        }

        impl std::fmt::Display for $name {
            fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
                f.write_str(self.name())
            }
        }
    };
    (@grouped grouped) => { true };
}
