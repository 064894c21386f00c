//! A small figure description (panels of series on linear or logarithmic axes, a shared legend
//! beside the data, notes) drawn identically to SVG, PNG (at any DPI) and PDF.
//!
//! What the figures guarantee, and `tests/plots.rs` checks: every axis label carries a unit;
//! tick labels are plain decimals with as many digits as the tick spacing needs (no "-0.000",
//! no fractional powers on log axes); every legend entry has its own glyph (markers for data,
//! dash patterns for fits and theory, colour for the group); the legend and notes sit in a panel
//! beside the data, never over it.

mod draw;

pub(super) use draw::px;
#[cfg(test)]
use draw::*;

use super::{PlotError, register_font};
use plotters::coord::Shift;
use plotters::prelude::*;
use std::path::{Path, PathBuf};

/// A data marker.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Marker {
    /// Filled circle.
    Circle,
    /// Filled square.
    Square,
    /// Filled triangle.
    Triangle,
    /// Diagonal cross.
    Cross,
    /// Open circle.
    Ring,
}

/// A line's dash pattern.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Dash {
    /// Solid.
    Solid,
    /// Long dashes.
    Dashed,
    /// Dots.
    Dotted,
}

/// How a series is drawn.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Mark {
    /// Markers (with error bars when given): measured data.
    Points(Marker),
    /// A line: fits, theory, or data joined in order.
    Line(Dash),
}

impl Mark {
    /// The markers of the n-th data group.
    pub fn marker(n: usize) -> Mark {
        const M: [Marker; 5] = [
            Marker::Circle,
            Marker::Square,
            Marker::Triangle,
            Marker::Cross,
            Marker::Ring,
        ];
        Mark::Points(M[n % M.len()])
    }
}

/// One series.
#[derive(Clone, Debug)]
pub struct Series {
    /// Legend text (series with the same text and style share one entry).
    pub label: String,
    /// Data.
    pub xy: Vec<(f64, f64)>,
    /// Error bars on y, (below, above) each point (same length as `xy`; see [`symmetric`] and
    /// [`poisson_bars`]).
    pub err: Option<Vec<(f64, f64)>>,
    /// Drawing style.
    pub mark: Mark,
    /// Palette index (series with the same index share a colour).
    pub color: usize,
}

/// One axis: its label (with the unit in brackets), scale and optional fixed range.
#[derive(Clone, Debug)]
pub struct Axis {
    /// Label with unit, e.g. `P*l0 (force, units of E)`.
    pub label: String,
    /// Logarithmic scale.
    pub log: bool,
    /// Fixed range; `None`: the data's, padded.
    pub range: Option<(f64, f64)>,
}

impl Axis {
    /// A linear axis.
    pub fn linear(label: impl Into<String>) -> Axis {
        Axis {
            label: label.into(),
            log: false,
            range: None,
        }
    }
    /// A logarithmic axis.
    pub fn log(label: impl Into<String>) -> Axis {
        Axis {
            label: label.into(),
            log: true,
            range: None,
        }
    }
}

/// One set of axes with its series.
#[derive(Clone, Debug)]
pub struct Panel {
    /// Panel title (empty for a single-panel figure).
    pub title: String,
    /// x axis.
    pub x: Axis,
    /// y axis.
    pub y: Axis,
    /// Series.
    pub series: Vec<Series>,
}

/// Error bars of `e` below and above each point.
pub fn symmetric(e: impl IntoIterator<Item = f64>) -> Option<Vec<(f64, f64)>> {
    Some(e.into_iter().map(|e| (e, e)).collect())
}

/// The central 68.27% interval (one sigma) of a Poisson mean given `count` events: the exact
/// (Garwood) interval from gamma quantiles, `[G(c, 1)^-1(a/2), G(c + 1, 1)^-1(1 - a/2)]`.
/// It is asymmetric for small counts (1: [0.173, 3.300]) and tends to `c -+ sqrt(c)`.
pub fn poisson_interval(count: f64) -> (f64, f64) {
    use statrs::distribution::{ContinuousCDF, Gamma};
    let a = 1.0 - 0.682_689_492_137_086;
    if !(count >= 0.0) || !count.is_finite() {
        return (f64::NAN, f64::NAN);
    }
    let lo = if count == 0.0 {
        0.0
    } else {
        Gamma::new(count, 1.0).map_or(f64::NAN, |g| g.inverse_cdf(0.5 * a))
    };
    let hi = Gamma::new(count + 1.0, 1.0).map_or(f64::NAN, |g| g.inverse_cdf(1.0 - 0.5 * a));
    (lo, hi)
}

/// Error bars (below, above) of histogram values `value` estimated from `count` events each:
/// the value times the relative Poisson interval of its count.
pub fn poisson_bars(value_count: impl IntoIterator<Item = (f64, f64)>) -> Option<Vec<(f64, f64)>> {
    Some(
        value_count
            .into_iter()
            .map(|(v, c)| {
                if c > 0.0 {
                    let (lo, hi) = poisson_interval(c);
                    (v * (1.0 - lo / c), v * (hi / c - 1.0))
                } else {
                    (0.0, 0.0)
                }
            })
            .collect(),
    )
}

/// A figure: a title, panels on a grid, and one legend (with notes) beside them.
#[derive(Clone, Debug)]
pub struct Figure {
    /// Title.
    pub title: String,
    /// Panels, row by row.
    pub panels: Vec<Panel>,
    /// Panels per row.
    pub cols: usize,
    /// Lines of text under the legend (fitted parameters, verdicts, what a line is).
    pub notes: Vec<String>,
}

/// Which files to write, and how large.
#[derive(Clone, Debug, PartialEq)]
pub struct Output {
    /// Size in CSS pixels (1/96 inch): the SVG's size; the PDF's at 96 per inch.
    pub size: (u32, u32),
    /// Resolution of the PNG: `size * dpi / 96` pixels, everything scaled alike.
    pub dpi: u32,
    /// Write `<base>.svg`.
    pub svg: bool,
    /// Write `<base>.png`.
    pub png: bool,
    /// Write `<base>.pdf` (vector, converted from the SVG with the embedded font).
    pub pdf: bool,
    /// Write only the figures with these names (file stems); `None`: every figure.
    pub only: Option<Vec<String>>,
    /// The size was asked for (`--size`): every figure has it, also those whose own default
    /// differs (multi-panel figures).
    pub size_given: bool,
}

impl Default for Output {
    fn default() -> Self {
        Output {
            size: (900, 640),
            dpi: 96,
            svg: true,
            png: true,
            pdf: false,
            only: None,
            size_given: false,
        }
    }
}

impl Output {
    /// The same formats and DPI at a figure's own default size (the asked-for size wins).
    pub fn sized(&self, size: (u32, u32)) -> Output {
        Output {
            size: if self.size_given { self.size } else { size },
            ..self.clone()
        }
    }
}

/// Something drawn on a drawing area at a scale `k` (1 for SVG and PDF, `dpi / 96` for PNG):
/// every length in pixels (fonts, margins, line widths, markers) is multiplied by `k`.
pub trait Drawing {
    /// The canvas size, in CSS pixels, for an asked-for `size`: at least what the drawing
    /// needs to hold every text (the default: `size`).
    fn size_for(&self, size: (u32, u32)) -> (u32, u32) {
        size
    }
    /// Draws on `root`.
    fn draw_on<DB: DrawingBackend>(
        &self,
        root: &DrawingArea<DB, Shift>,
        k: f64,
    ) -> Result<(), String>;
}

/// Writes `drawing` to `<base>.svg`, `.png` and `.pdf` as `out` asks; returns the files.
pub fn save(drawing: &impl Drawing, base: &Path, out: &Output) -> Result<Vec<PathBuf>, PlotError> {
    if let Some(only) = &out.only {
        let stem = base.file_name().map(|s| s.to_string_lossy().to_string());
        if !only.iter().any(|o| Some(o) == stem.as_ref()) {
            return Ok(Vec::new());
        }
    }
    register_font();
    let derr = |p: &Path| {
        let p = p.to_path_buf();
        move |e: String| PlotError::Draw {
            path: p,
            message: e,
        }
    };
    let mut files = Vec::new();
    let out = &Output {
        size: drawing.size_for(out.size),
        ..out.clone()
    };
    if out.svg || out.pdf {
        let mut text = String::new();
        {
            let root = SVGBackend::with_string(&mut text, out.size).into_drawing_area();
            drawing.draw_on(&root, 1.0).map_err(derr(base))?;
            root.present()
                .map_err(|e| e.to_string())
                .map_err(derr(base))?;
        }
        if out.svg {
            let svg = base.with_extension("svg");
            write(&svg, text.as_bytes())?;
            files.push(svg);
        }
        if out.pdf {
            let pdf = base.with_extension("pdf");
            let bytes = svg_to_pdf(&text).map_err(derr(&pdf))?;
            write(&pdf, &bytes)?;
            files.push(pdf);
        }
    }
    if out.png {
        let png = base.with_extension("png");
        let k = out.dpi.max(1) as f64 / 96.0;
        let px = (
            ((out.size.0 as f64 * k).round() as u32).max(1),
            ((out.size.1 as f64 * k).round() as u32).max(1),
        );
        let mut rgb = vec![0u8; px.0 as usize * px.1 as usize * 3];
        {
            let root = BitMapBackend::with_buffer(&mut rgb, px).into_drawing_area();
            drawing.draw_on(&root, k).map_err(derr(&png))?;
            root.present()
                .map_err(|e| e.to_string())
                .map_err(derr(&png))?;
        }
        let bytes = encode_png(&rgb, px).map_err(derr(&png))?;
        // written to a fresh temporary beside it, then renamed: never through a link, and a
        // full disk leaves the old picture
        write(&png, &bytes)?;
        files.push(png);
    }
    Ok(files)
}

/// A PNG of an RGB8 image of `size` pixels.
pub fn encode_png(rgb: &[u8], size: (u32, u32)) -> Result<Vec<u8>, String> {
    let mut out = Vec::new();
    {
        let mut e = png::Encoder::new(&mut out, size.0, size.1);
        e.set_color(png::ColorType::Rgb);
        e.set_depth(png::BitDepth::Eight);
        let mut w = e.write_header().map_err(|e| e.to_string())?;
        w.write_image_data(rgb).map_err(|e| e.to_string())?;
        w.finish().map_err(|e| e.to_string())?;
    }
    Ok(out)
}

/// Writes a picture through a fresh temporary beside it ([`crate::io::store::write_output`]).
fn write(path: &Path, bytes: &[u8]) -> Result<(), PlotError> {
    crate::io::store::write_output(path, bytes).map_err(PlotError::Io)
}

/// Whether this build writes PDF figures (cargo feature `pdf`).
pub const PDF: bool = cfg!(feature = "pdf");

/// A PDF of an SVG document: this build has no PDF writer (cargo feature `pdf`).
#[cfg(not(feature = "pdf"))]
pub fn svg_to_pdf(_svg: &str) -> Result<Vec<u8>, String> {
    Err("this build writes no PDF: rebuild with `--features pdf`".into())
}

/// A PDF of an SVG document, text set in the embedded DejaVu Sans (no system font).
#[cfg(feature = "pdf")]
pub fn svg_to_pdf(svg: &str) -> Result<Vec<u8>, String> {
    use svg2pdf::usvg;
    let mut db = usvg::fontdb::Database::new();
    db.load_font_data(dejavu::sans::regular().to_vec());
    db.load_font_data(dejavu::sans::bold().to_vec());
    db.set_sans_serif_family("DejaVu Sans");
    let opt = usvg::Options {
        fontdb: std::sync::Arc::new(db),
        ..Default::default()
    };
    let tree = usvg::Tree::from_str(svg, &opt).map_err(|e| e.to_string())?;
    // 96 per inch: the page is the SVG's size in CSS pixels
    svg2pdf::to_pdf(
        &tree,
        svg2pdf::ConversionOptions::default(),
        svg2pdf::PageOptions { dpi: 96.0 },
    )
    .map_err(|e| e.to_string())
}

impl Figure {
    /// A figure of one panel.
    pub fn single(title: impl Into<String>, x: Axis, y: Axis, series: Vec<Series>) -> Figure {
        Figure {
            title: title.into(),
            panels: vec![Panel {
                title: String::new(),
                x,
                y,
                series,
            }],
            cols: 1,
            notes: Vec::new(),
        }
    }

    /// With these notes under the legend.
    pub fn with_notes(mut self, notes: Vec<String>) -> Figure {
        self.notes = notes;
        self
    }

    /// Writes the figure as `out` asks (see [`save`]).
    pub fn save(&self, base: &Path, out: &Output) -> Result<Vec<PathBuf>, PlotError> {
        save(self, base, out)
    }

    /// The legend: one entry per distinct (label, style, colour), in order of appearance.
    pub fn legend(&self) -> Vec<(String, Mark, usize)> {
        let mut out: Vec<(String, Mark, usize)> = Vec::new();
        for s in self.panels.iter().flat_map(|p| &p.series) {
            if s.label.is_empty() || s.xy.is_empty() {
                continue;
            }
            let e = (s.label.clone(), s.mark, s.color);
            if !out.contains(&e) {
                out.push(e);
            }
        }
        out
    }
}

/// The palette index of the dark grey used for theory lines.
pub const THEORY: usize = 8;

/// A colour of the qualitative palette (indices 0-7; 8 is the theory grey).
pub fn palette(i: usize) -> RGBColor {
    if i == THEORY {
        return RGBColor(70, 70, 70);
    }
    const P: [RGBColor; 8] = [
        RGBColor(31, 119, 180),
        RGBColor(214, 39, 40),
        RGBColor(44, 160, 44),
        RGBColor(148, 103, 189),
        RGBColor(255, 127, 14),
        RGBColor(23, 190, 207),
        RGBColor(140, 86, 75),
        RGBColor(227, 119, 194),
    ];
    P[i % P.len()]
}

/// Digits after the point for ticks on a linear axis spanning `span`: enough for ticks about
/// an eighth of the span apart (the axes ask for about 8).
pub fn tick_decimals(span: f64) -> usize {
    if !(span.is_finite() && span > 0.0) {
        return 0;
    }
    (-(span / 8.0).log10().floor()).clamp(0.0, 8.0) as usize
}

/// A tick label on a linear axis with `decimals` digits (`0`, never `-0.000`; scientific
/// notation beyond 1e6).
pub fn tick_linear(v: f64, decimals: usize) -> String {
    if v.abs() >= 1e6 {
        return tick_log(v);
    }
    let s = format!("{v:.decimals$}");
    if s.trim_start_matches('-')
        .chars()
        .all(|c| c == '0' || c == '.')
    {
        s.trim_start_matches('-').to_string()
    } else {
        s
    }
}

/// A tick label on a logarithmic axis: `0.001` .. `1000` as decimals, `1e-5` or `2e6` beyond
/// (shortest mantissa, integer exponent).
pub fn tick_log(v: f64) -> String {
    if v == 0.0 || !v.is_finite() {
        return format!("{v}");
    }
    let a = v.abs();
    if (1e-3..1e4).contains(&a) {
        let s = format!("{v:.6}");
        let s = s.trim_end_matches('0').trim_end_matches('.');
        return s.to_string();
    }
    let e = a.log10().floor() as i32;
    let m = v / 10f64.powi(e);
    let ms = format!("{m:.2}");
    let ms = ms.trim_end_matches('0').trim_end_matches('.');
    format!("{ms}e{e}")
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn tick_labels_are_plain_decimals() {
        assert_eq!(tick_decimals(60.0), 0);
        assert_eq!(tick_decimals(0.02), 3);
        assert_eq!(tick_decimals(1.0), 1);
        assert_eq!(tick_decimals(0.5), 2);
        assert_eq!(tick_decimals(5.0), 1);
        assert_eq!(tick_linear(-0.0001, 3), "0.000");
        assert_eq!(tick_linear(-1e-12, 0), "0");
        assert_eq!(tick_linear(12.5, 1), "12.5");
        assert_eq!(tick_linear(2.5e7, 0), "2.5e7");
        assert_eq!(tick_log(0.001), "0.001");
        assert_eq!(tick_log(0.5), "0.5");
        assert_eq!(tick_log(100.0), "100");
        assert_eq!(tick_log(1e-5), "1e-5");
        assert_eq!(tick_log(2e6), "2e6");
        assert_eq!(tick_log(3.16e-7), "3.16e-7");
        for v in [1e-9, 3e-4, 0.02, 1.0, 7.0, 5e4, 1e12] {
            let s = tick_log(v);
            let back: f64 = s.parse().unwrap();
            assert!((back - v).abs() <= 0.01 * v, "{v}: {s}");
            assert!(!s.contains("e-0") && !s.contains(".e"), "{s}");
        }
    }

    #[test]
    fn legend_entries_are_distinct_and_skip_empty_series() {
        let s = |label: &str, mark: Mark, color: usize, n: usize| Series {
            label: label.into(),
            xy: vec![(1.0, 1.0); n],
            err: None,
            mark,
            color,
        };
        let f = Figure {
            title: "t".into(),
            panels: vec![
                Panel {
                    title: "a".into(),
                    x: Axis::linear("x (1)"),
                    y: Axis::linear("y (1)"),
                    series: vec![
                        s("data", Mark::marker(0), 0, 3),
                        s("fit", Mark::Line(Dash::Dashed), 0, 3),
                        s("empty", Mark::marker(1), 1, 0),
                    ],
                },
                Panel {
                    title: "b".into(),
                    x: Axis::linear("x (1)"),
                    y: Axis::linear("y (1)"),
                    series: vec![s("data", Mark::marker(0), 0, 2)],
                },
            ],
            cols: 2,
            notes: vec![],
        };
        let l = f.legend();
        assert_eq!(l.len(), 2);
        assert_ne!(l[0].1, l[1].1);
    }

    /// Known Garwood intervals (one sigma): 0 -> [0, 1.841], 1 -> [0.173, 3.300],
    /// 10 -> [6.891, 14.27]; large counts approach c -+ sqrt(c).
    #[test]
    fn poisson_intervals_are_exact() {
        for (c, lo, hi) in [
            (0.0, 0.0, 1.841),
            (1.0, 0.173, 3.300),
            (10.0, 6.891, 14.266),
        ] {
            let (l, h) = poisson_interval(c);
            assert!(
                (l - lo).abs() < 2e-3 && (h - hi).abs() < 2e-3,
                "{c}: [{l}, {h}]"
            );
        }
        let (l, h) = poisson_interval(10_000.0);
        assert!((10_000.0 - l - 100.0).abs() < 1.0 && (h - 10_000.0 - 100.0).abs() < 2.0);
    }

    #[test]
    fn wrapping_keeps_words() {
        assert_eq!(wrap("a bb ccc dddd", 6), vec!["a bb", "ccc", "dddd"]);
        assert_eq!(wrap("", 6), Vec::<String>::new());
    }
}
