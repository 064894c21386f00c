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

/// The cut that the report and the figures quote for a dataset aggregated with the fixed cuts
/// `cuts`: [`HEADLINE_F_MIN`] where it is one of them, else the smallest (`None`: no cut).
pub fn headline_cut(cuts: &[f64]) -> Option<f64> {
    if cuts.iter().any(|c| (c - HEADLINE_F_MIN).abs() < 1e-12) {
        return Some(HEADLINE_F_MIN);
    }
    cuts.iter()
        .copied()
        .filter(|c| c.is_finite())
        .min_by(f64::total_cmp)
}

/// The fixed cuts an aggregate file was fitted at, from its own provenance (`fit.cuts`, which
/// `aggregate` writes); the default cuts where the file does not say.
pub fn cuts_of(file: &crate::io::read::AggFile) -> Vec<f64> {
    file.provenance()
        .and_then(|p| {
            p.get("fit")?
                .get("cuts")?
                .as_array()?
                .iter()
                .map(serde_json::Value::as_f64)
                .collect::<Option<Vec<f64>>>()
        })
        .unwrap_or_else(|| fit::FitSpec::default().cuts)
}

#[cfg(test)]
mod tests {
    /// The quoted cut is one that every default aggregation fits.
    #[test]
    fn the_headline_cut_is_a_default_cut() {
        let cuts = super::fit::FitSpec::default().cuts;
        assert!(cuts.contains(&super::HEADLINE_F_MIN), "{cuts:?}");
    }

    /// A dataset fitted at other cuts quotes its smallest one.
    #[test]
    fn the_quoted_cut_is_one_the_dataset_has() {
        assert_eq!(super::headline_cut(&[2.0, 1.0, 0.5]), Some(1.0));
        assert_eq!(super::headline_cut(&[2.0, 1.5]), Some(1.5));
        assert_eq!(super::headline_cut(&[]), None);
    }
}
