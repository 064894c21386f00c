//! Aggregation: reads a dataset (never reruns a simulation) and writes the tables users fit and
//! plot: force histograms, tail fits, area distributions, ensemble curves with theory, and bulk
//! moduli. FITS.md is the method; [`fit`] implements it, [`special`] holds its special functions.

pub mod columns;
pub mod dataset;
pub mod fit;
pub mod query;
/// The special functions of the tail models (they live with the models in [`crate::tails`]).
pub use crate::tails::special;

pub use dataset::{AggregateOptions, AggregateReport, aggregate};
