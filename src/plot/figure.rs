//! A small figure description (series, axes, legend) drawn identically to SVG and PNG.

use super::{PlotError, register_font};
use plotters::coord::Shift;
use plotters::prelude::*;
use std::path::{Path, PathBuf};

/// How a series is drawn.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Mark {
    /// Solid line.
    Line,
    /// Dashed line (theory, fits).
    Dashed,
    /// Markers (with error bars when given).
    Points,
}

/// One series.
#[derive(Clone, Debug)]
pub struct Series {
    /// Legend text.
    pub label: String,
    /// Data.
    pub xy: Vec<(f64, f64)>,
    /// Symmetric error bars on y (same length as `xy`).
    pub err: Option<Vec<f64>>,
    /// Drawing style.
    pub mark: Mark,
    /// Palette index (series with the same index share a colour).
    pub color: usize,
}

/// A figure: title, labelled axes with units, series and legend.
#[derive(Clone, Debug)]
pub struct Figure {
    /// Title.
    pub title: String,
    /// x-axis label with unit.
    pub x_label: String,
    /// y-axis label with unit.
    pub y_label: String,
    /// Logarithmic y axis.
    pub log_y: bool,
    /// Series.
    pub series: Vec<Series>,
}

/// A colour of the qualitative palette.
pub fn palette(i: usize) -> RGBColor {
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

impl Figure {
    /// Writes `<base>.svg` and `<base>.png`; returns both paths.
    pub fn save(&self, base: &Path, size: (u32, u32)) -> Result<Vec<PathBuf>, PlotError> {
        register_font();
        let svg = base.with_extension("svg");
        let png = base.with_extension("png");
        let err = |p: &Path| {
            let p = p.to_path_buf();
            move |e: String| PlotError::Draw {
                path: p,
                message: e,
            }
        };
        {
            let root = SVGBackend::new(&svg, size).into_drawing_area();
            self.draw(&root).map_err(err(&svg))?;
            root.present()
                .map_err(|e| e.to_string())
                .map_err(err(&svg))?;
        }
        {
            let root = BitMapBackend::new(&png, size).into_drawing_area();
            self.draw(&root).map_err(err(&png))?;
            root.present()
                .map_err(|e| e.to_string())
                .map_err(err(&png))?;
        }
        Ok(vec![svg, png])
    }

    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> Result<(), String> {
        root.fill(&WHITE).map_err(|e| e.to_string())?;
        let t = |y: f64| if self.log_y { y.log10() } else { y };
        let pts: Vec<(f64, f64)> = self
            .series
            .iter()
            .flat_map(|s| {
                s.xy.iter()
                    .enumerate()
                    .map(move |(i, p)| (p.0, p.1, s.err.as_ref().map_or(0.0, |e| e[i])))
            })
            .filter(|(x, y, _)| x.is_finite() && y.is_finite() && (!self.log_y || *y > 0.0))
            .flat_map(|(x, y, e)| {
                [
                    (x, t(y)),
                    (x, if self.log_y { t(y) } else { y + e }),
                    (x, if self.log_y { t(y) } else { y - e }),
                ]
            })
            .collect();
        if pts.is_empty() {
            return Err(format!("figure '{}' has no finite data", self.title));
        }
        let (mut x0, mut x1, mut y0, mut y1) = (
            f64::INFINITY,
            f64::NEG_INFINITY,
            f64::INFINITY,
            f64::NEG_INFINITY,
        );
        for (x, y) in &pts {
            x0 = x0.min(*x);
            x1 = x1.max(*x);
            y0 = y0.min(*y);
            y1 = y1.max(*y);
        }
        let pad = |a: f64, b: f64| {
            let d = if b > a {
                0.05 * (b - a)
            } else {
                0.5 * a.abs().max(1.0)
            };
            (a - d, b + d)
        };
        let (x0, x1) = pad(x0, x1);
        let (y0, y1) = pad(y0, y1);
        let mut chart = ChartBuilder::on(root)
            .caption(&self.title, ("sans-serif", 22))
            .margin(14)
            .x_label_area_size(48)
            .y_label_area_size(72)
            .build_cartesian_2d(x0..x1, y0..y1)
            .map_err(|e| e.to_string())?;
        let log = self.log_y;
        let yfmt = move |v: &f64| {
            if log {
                format!("1e{v:.1}")
            } else {
                format!("{v:.3}")
            }
        };
        chart
            .configure_mesh()
            .x_desc(&self.x_label)
            .y_desc(&self.y_label)
            .y_label_formatter(&yfmt)
            .label_style(("sans-serif", 14))
            .axis_desc_style(("sans-serif", 16))
            .draw()
            .map_err(|e| e.to_string())?;
        for s in &self.series {
            let c = palette(s.color);
            let data: Vec<(f64, f64)> =
                s.xy.iter()
                    .filter(|p| p.0.is_finite() && p.1.is_finite() && (!log || p.1 > 0.0))
                    .map(|p| (p.0, t(p.1)))
                    .collect();
            let anno = match s.mark {
                Mark::Line => chart
                    .draw_series(LineSeries::new(data.clone(), c.stroke_width(2)))
                    .map_err(|e| e.to_string())?,
                Mark::Dashed => {
                    // dashes: draw every other short segment
                    let mut segs = Vec::new();
                    for (k, w) in data.windows(2).enumerate() {
                        if k % 2 == 0 {
                            segs.push(PathElement::new(vec![w[0], w[1]], c.stroke_width(2)));
                        }
                    }
                    chart.draw_series(segs).map_err(|e| e.to_string())?
                }
                Mark::Points => {
                    if let Some(err) = &s.err {
                        let bars: Vec<_> = s
                            .xy
                            .iter()
                            .zip(err)
                            .filter(|(p, e)| p.0.is_finite() && p.1.is_finite() && e.is_finite())
                            .map(|(p, e)| {
                                PathElement::new(
                                    vec![(p.0, p.1 - e), (p.0, p.1 + e)],
                                    c.stroke_width(1),
                                )
                            })
                            .collect();
                        chart.draw_series(bars).map_err(|e| e.to_string())?;
                    }
                    chart
                        .draw_series(data.iter().map(|p| Circle::new(*p, 3, c.filled())))
                        .map_err(|e| e.to_string())?
                }
            };
            anno.label(s.label.clone()).legend(move |(x, y)| {
                PathElement::new(vec![(x, y), (x + 18, y)], c.stroke_width(3))
            });
        }
        chart
            .configure_series_labels()
            .background_style(WHITE.mix(0.85))
            .border_style(BLACK)
            .label_font(("sans-serif", 13))
            .position(SeriesLabelPosition::UpperRight)
            .draw()
            .map_err(|e| e.to_string())?;
        Ok(())
    }
}
