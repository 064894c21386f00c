//! Pictures: packings with their force-chain network ([`render`]), inflation movies, and the
//! standard plots of a dataset ([`charts`]). Every figure is written as SVG and PNG through
//! plotters; PNG text is rendered with an embedded DejaVu Sans (no system font or library).

pub mod charts;
pub mod figure;
pub mod render;

use std::path::PathBuf;
use std::sync::Once;

/// A picture that cannot be made.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum PlotError {
    /// Reading the dataset failed.
    #[error(transparent)]
    Io(#[from] crate::io::IoError),
    /// The data needed is not in the dataset.
    #[error("{0}")]
    Missing(String),
    /// Drawing or encoding failed.
    #[error("{}: drawing failed: {message}", path.display())]
    Draw {
        /// The output file.
        path: PathBuf,
        /// Cause.
        message: String,
    },
}

static FONT: Once = Once::new();

/// Registers the embedded font for bitmap output (idempotent).
pub fn register_font() {
    FONT.call_once(|| {
        for style in [
            plotters::style::FontStyle::Normal,
            plotters::style::FontStyle::Bold,
        ] {
            let bytes = if matches!(style, plotters::style::FontStyle::Bold) {
                dejavu::sans::bold()
            } else {
                dejavu::sans::regular()
            };
            plotters::style::register_font("sans-serif", style, bytes)
                .map_err(|_| ())
                .expect("DejaVu Sans is a valid TTF");
        }
    });
}
