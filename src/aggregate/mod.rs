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

/// The tail cut f/<f> = 1 that the report, the figures and their verdicts quote (one of the
/// fixed cuts of [`fit::FitSpec`]'s default; every cut is in `agg/tail_fits`).
pub const HEADLINE_F_MIN: f64 = 1.0;

#[cfg(test)]
mod tests {
    /// The quoted cut is one that every default aggregation fits.
    #[test]
    fn the_headline_cut_is_a_default_cut() {
        let cuts = super::fit::FitSpec::default().cuts;
        assert!(cuts.contains(&super::HEADLINE_F_MIN), "{cuts:?}");
    }
}
