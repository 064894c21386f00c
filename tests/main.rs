//! The integration tests in one binary: each file of `tests/` is a module of it, so the
//! library and its Parquet stack are linked once, not once per file. Run one file's tests
//! with `cargo test --test integration store::` (a module path filters by prefix).

mod accuracy;
mod aggregate;
mod channels;
mod cli;
mod cli_habits;
mod common;
mod crash_points;
mod exit_codes;
mod figures;
mod finite;
mod fit_query;
mod fits;
mod hard_cases;
mod input_ranges;
mod layers;
mod mixed;
mod neighbors;
mod physics;
mod plots;
mod report;
mod store;
mod store_safety;
mod sweep;
mod sweep_run;
