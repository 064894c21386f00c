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
//!
//! Files: [`column`] (element types), [`table`] (the trait and the declaring macros, the list of
//! replica tables), [`data`] (the replica tables), [`parameters`] (identity, parameter and
//! grid-point columns, batches) and [`dictionary`] (the data dictionary).

mod column;
mod data;
mod dictionary;
mod parameters;
mod table;

pub use column::*;
pub use data::*;
pub use dictionary::*;
pub use parameters::*;
pub use table::*;

#[cfg(test)]
mod tests {
    use super::*;
    use arrow_array::{Float64Array, RecordBatch};
    use arrow_schema::{DataType, Field, Schema};
    use std::path::Path;
    use std::sync::Arc;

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
            stage: crate::protocol::Stage::Inflate,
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
