//! Pictures: packings with their force-chain network ([`render`]), inflation movies, and the
//! standard plots of a dataset ([`charts`]). Every figure is written as SVG and PNG through
//! plotters; PNG text is rendered with an embedded DejaVu Sans (no system font or library).
//! The standard plots read `agg/` (through its typed tables) and the plan, and compute no
//! statistic of their own: every number a chart shows is in `agg/`.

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

/// Width in CSS pixels of one line of `text` set in the embedded font at the SVG font size
/// `svg_px` (what a figure's SVG says; plotters writes its nominal size divided by 1.24). The
/// figure tests measure every text of an SVG with it.
pub fn text_width(text: &str, svg_px: f64) -> f64 {
    use plotters::style::{FontDesc, FontFamily, FontStyle};
    register_font();
    FontDesc::new(FontFamily::SansSerif, svg_px * 1.24, FontStyle::Normal)
        .box_size(text)
        .map(|(w, _)| w as f64)
        .unwrap_or(0.6 * svg_px * text.chars().count() as f64)
}
