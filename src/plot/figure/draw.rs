//! Laying out and drawing a figure: panels with their axes and series, the legend beside
//! them, the title and the notes.

use super::*;
use plotters::coord::Shift;
use plotters::coord::ranged1d::{Ranged, ValueFormatter};
use plotters::coord::types::RangedCoordf64;
use plotters::prelude::*;

pub(super) fn fnt(k: f64, size: f64) -> (&'static str, f64) {
    ("sans-serif", size * k)
}

/// `v` pixels at scale `k`, rounded, at least 1.
pub(in crate::plot) fn px(k: f64, v: f64) -> u32 {
    (v * k).round().max(1.0) as u32
}

/// The range of `v` on a linear or logarithmic axis, padded, or the axis's fixed range.
pub(super) fn range_of(axis: &Axis, v: impl Iterator<Item = f64>) -> Option<(f64, f64)> {
    if let Some(r) = axis.range {
        return Some(r);
    }
    let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
    for x in v.filter(|x| x.is_finite() && (!axis.log || *x > 0.0)) {
        lo = lo.min(x);
        hi = hi.max(x);
    }
    if !(lo.is_finite() && hi.is_finite()) {
        return None;
    }
    Some(if axis.log {
        let (a, b) = (lo.log10(), hi.log10());
        let d = if b > a { 0.05 * (b - a) } else { 0.5 };
        (10f64.powf(a - d), 10f64.powf(b + d))
    } else {
        let d = if hi > lo {
            0.05 * (hi - lo)
        } else {
            0.5 * lo.abs().max(1.0)
        };
        (lo - d, hi + d)
    })
}

impl Figure {
    /// Height in CSS pixels that the title, the legend and the notes need (the side column
    /// holds them all; the panels share whatever height there is).
    pub fn text_height(&self, width: u32) -> u32 {
        let legend = self.legend();
        let (_, chars) = legend_layout(&legend, &self.notes, width, 1.0);
        let mut y = TITLE_H + LEGEND_TOP;
        for (label, _, _) in &legend {
            y += wrap(label, chars).len().max(1) as f64 * LEGEND_LINE + LEGEND_GAP;
        }
        if !self.notes.is_empty() {
            y += 0.5 * LEGEND_LINE;
            for n in &self.notes {
                y += wrap(n, chars + 8).len() as f64 * NOTE_LINE;
            }
        }
        (y + 12.0).ceil() as u32
    }
}

/// Layout of the side column, in CSS pixels at scale 1.
pub(super) const TITLE_H: f64 = 40.0;
pub(super) const LEGEND_TOP: f64 = 20.0;
pub(super) const LEGEND_LINE: f64 = 17.0;
pub(super) const LEGEND_GAP: f64 = 3.0;
pub(super) const NOTE_LINE: f64 = 15.0;

impl Drawing for Figure {
    /// As tall as the legend and notes need: a figure never cuts off what it says.
    fn size_for(&self, size: (u32, u32)) -> (u32, u32) {
        (size.0, size.1.max(self.text_height(size.0)))
    }

    fn draw_on<DB: DrawingBackend>(
        &self,
        root: &DrawingArea<DB, Shift>,
        k: f64,
    ) -> Result<(), String> {
        let e = |x: DrawingAreaErrorKind<DB::ErrorType>| x.to_string();
        root.fill(&WHITE).map_err(e)?;
        let (w, _) = root.dim_in_pixel();
        let title_h = px(k, TITLE_H);
        let (top, body) = root.split_vertically(title_h);
        top.draw(&Text::new(
            self.title.clone(),
            (px(k, 16.0) as i32, px(k, 10.0) as i32),
            fnt(k, 20.0),
        ))
        .map_err(e)?;
        let legend = self.legend();
        let (lw, chars) = legend_layout(&legend, &self.notes, w, k);
        let (plots, side) = body.split_horizontally(w.saturating_sub(lw));
        let cols = self.cols.max(1);
        let rows = self.panels.len().div_ceil(cols).max(1);
        let cells = plots.split_evenly((rows, cols));
        for (p, area) in self.panels.iter().zip(&cells) {
            draw_panel(area, p, k)?;
        }
        draw_legend(&side, &legend, &self.notes, chars, k)?;
        Ok(())
    }
}

/// Wraps `s` into lines of at most `n` characters at spaces.
pub(super) fn wrap(s: &str, n: usize) -> Vec<String> {
    let mut out = Vec::new();
    let mut cur = String::new();
    for word in s.split(' ') {
        if !cur.is_empty() && cur.chars().count() + 1 + word.chars().count() > n {
            out.push(std::mem::take(&mut cur));
        }
        if !cur.is_empty() {
            cur.push(' ');
        }
        cur.push_str(word);
    }
    if !cur.is_empty() {
        out.push(cur);
    }
    out
}

/// Characters per legend line at most (notes: 8 more).
pub(super) const LEGEND_CHARS: usize = 44;

/// Width in pixels of one line at the nominal font size `size` (scale included).
pub(super) fn line_width(line: &str, size: f64) -> u32 {
    use plotters::style::{FontDesc, FontFamily, FontStyle};
    super::register_font();
    FontDesc::new(FontFamily::SansSerif, size, FontStyle::Normal)
        .box_size(line)
        .map(|s| s.0)
        .unwrap_or((line.chars().count() as f64 * 0.6 * size) as u32)
}

/// The legend column's width in pixels and its characters per line, on a canvas `w` pixels
/// wide at scale `k`: lines wrapped at [`LEGEND_CHARS`], or shorter where the column would
/// take more than 42% of the width, so that every line fits inside the canvas.
pub(super) fn legend_layout(
    legend: &[(String, Mark, usize)],
    notes: &[String],
    w: u32,
    k: f64,
) -> (u32, usize) {
    let cap = (w as f64 * 0.42) as u32;
    let widest = |chars: usize| {
        let labels = legend
            .iter()
            .flat_map(|l| wrap(&l.0, chars))
            .map(|l| line_width(&l, 13.0 * k) + px(k, 44.0));
        let notes = notes
            .iter()
            .flat_map(|n| wrap(n, chars + 8))
            .map(|l| line_width(&l, 12.0 * k) + px(k, 8.0));
        labels.chain(notes).max().unwrap_or(0)
    };
    if legend.is_empty() && notes.is_empty() {
        return (px(k, 12.0), LEGEND_CHARS);
    }
    let mut chars = LEGEND_CHARS;
    loop {
        let lw = widest(chars) + px(k, 16.0);
        if lw <= cap || chars <= 12 {
            return (lw.min(w / 2), chars);
        }
        chars -= 4;
    }
}

pub(super) fn draw_glyph<DB: DrawingBackend>(
    area: &DrawingArea<DB, Shift>,
    (x, y): (i32, i32),
    mark: Mark,
    c: RGBColor,
    k: f64,
) -> Result<(), String> {
    let e = |x: DrawingAreaErrorKind<DB::ErrorType>| x.to_string();
    let len = px(k, 28.0) as i32;
    match mark {
        Mark::Points(m) => {
            marker_at(area, (x + len / 2, y), m, c, k)?;
        }
        Mark::Line(d) => {
            let style = c.stroke_width(px(k, 2.0));
            let (on, off) = dash_pattern(d, k);
            let mut s = 0;
            while s < len {
                let t = (s + on).min(len);
                area.draw(&PathElement::new(vec![(x + s, y), (x + t, y)], style))
                    .map_err(e)?;
                s = t + off;
            }
        }
    }
    Ok(())
}

pub(super) fn dash_pattern(d: Dash, k: f64) -> (i32, i32) {
    match d {
        Dash::Solid => (1_000_000, 0),
        Dash::Dashed => (px(k, 9.0) as i32, px(k, 5.0) as i32),
        Dash::Dotted => (px(k, 2.0) as i32, px(k, 4.0) as i32),
    }
}

pub(super) fn marker_at<DB: DrawingBackend>(
    area: &DrawingArea<DB, Shift>,
    (x, y): (i32, i32),
    m: Marker,
    c: RGBColor,
    k: f64,
) -> Result<(), String> {
    let e = |x: DrawingAreaErrorKind<DB::ErrorType>| x.to_string();
    let r = px(k, 4.0) as i32;
    match m {
        Marker::Circle => area.draw(&Circle::new((x, y), r, c.filled())),
        Marker::Ring => area.draw(&Circle::new((x, y), r, c.stroke_width(px(k, 1.5)))),
        Marker::Square => area.draw(&Rectangle::new(
            [(x - r, y - r), (x + r, y + r)],
            c.filled(),
        )),
        Marker::Triangle => area.draw(&Polygon::new(
            vec![(x, y - r - 1), (x - r - 1, y + r), (x + r + 1, y + r)],
            c.filled(),
        )),
        Marker::Cross => {
            let s = c.stroke_width(px(k, 2.0));
            area.draw(&PathElement::new(vec![(x - r, y - r), (x + r, y + r)], s))
                .and_then(|_| area.draw(&PathElement::new(vec![(x - r, y + r), (x + r, y - r)], s)))
        }
    }
    .map_err(e)
}

pub(super) fn draw_legend<DB: DrawingBackend>(
    area: &DrawingArea<DB, Shift>,
    legend: &[(String, Mark, usize)],
    notes: &[String],
    chars: usize,
    k: f64,
) -> Result<(), String> {
    let e = |x: DrawingAreaErrorKind<DB::ErrorType>| x.to_string();
    let line_h = px(k, LEGEND_LINE) as i32;
    let x0 = px(k, 8.0) as i32;
    let text_x = x0 + px(k, 36.0) as i32;
    let mut y = px(k, LEGEND_TOP) as i32;
    for (label, mark, color) in legend {
        draw_glyph(area, (x0, y), *mark, palette(*color), k)?;
        for (i, line) in wrap(label, chars).iter().enumerate() {
            area.draw(&Text::new(
                line.clone(),
                (text_x, y - px(k, 7.0) as i32 + i as i32 * line_h),
                fnt(k, 13.0),
            ))
            .map_err(e)?;
            if i > 0 {
                y += line_h;
            }
        }
        y += line_h + px(k, LEGEND_GAP) as i32;
    }
    if !notes.is_empty() {
        y += line_h / 2;
        for n in notes {
            for line in wrap(n, chars + 8) {
                area.draw(&Text::new(line, (x0, y - px(k, 7.0) as i32), fnt(k, 12.0)))
                    .map_err(e)?;
                y += px(k, NOTE_LINE) as i32;
            }
        }
    }
    Ok(())
}

pub(super) fn draw_panel<DB: DrawingBackend>(
    area: &DrawingArea<DB, Shift>,
    p: &Panel,
    k: f64,
) -> Result<(), String> {
    let xr = range_of(&p.x, p.series.iter().flat_map(|s| s.xy.iter().map(|q| q.0)));
    let ys = p.series.iter().flat_map(|s| {
        s.xy.iter().enumerate().flat_map(move |(i, q)| {
            let (lo, hi) = s.err.as_ref().map_or((0.0, 0.0), |e| e[i]);
            let f = |e: f64| if e.is_finite() && e > 0.0 { e } else { 0.0 };
            [q.1, q.1 + f(hi), q.1 - f(lo)]
        })
    });
    let yr = range_of(&p.y, ys);
    let (Some(xr), Some(yr)) = (xr, yr) else {
        return Err(format!(
            "panel '{}' of '{}' has no finite data",
            p.title, p.y.label
        ));
    };
    let (x0, x1, y0, y1) = (xr.0, xr.1, yr.0, yr.1);
    let lin = |a: f64, b: f64| -> RangedCoordf64 { (a..b).into() };
    let log = |a: f64, b: f64| -> LogCoord<f64> { (a..b).log_scale().into() };
    match (p.x.log, p.y.log) {
        (false, false) => draw_in(area, p, k, lin(x0, x1), lin(y0, y1)),
        (false, true) => draw_in(area, p, k, lin(x0, x1), log(y0, y1)),
        (true, false) => draw_in(area, p, k, log(x0, x1), lin(y0, y1)),
        (true, true) => draw_in(area, p, k, log(x0, x1), log(y0, y1)),
    }
}

pub(super) fn draw_in<DB, X, Y>(
    area: &DrawingArea<DB, Shift>,
    p: &Panel,
    k: f64,
    x: X,
    y: Y,
) -> Result<(), String>
where
    DB: DrawingBackend,
    X: Ranged<ValueType = f64> + ValueFormatter<f64>,
    Y: Ranged<ValueType = f64> + ValueFormatter<f64>,
{
    let e = |x: DrawingAreaErrorKind<DB::ErrorType>| x.to_string();
    let (xr, yr) = (x.range(), y.range());
    let mut b = ChartBuilder::on(area);
    b.margin(px(k, 10.0))
        .x_label_area_size(px(k, 46.0))
        .y_label_area_size(px(k, 74.0));
    if !p.title.is_empty() {
        b.caption(&p.title, fnt(k, 15.0));
    }
    let mut chart = b.build_cartesian_2d(x, y).map_err(e)?;
    let (xd, yd) = (
        tick_decimals(xr.end - xr.start),
        tick_decimals(yr.end - yr.start),
    );
    let (xlog, ylog) = (p.x.log, p.y.log);
    let xfmt = move |v: &f64| {
        if xlog {
            tick_log(*v)
        } else {
            tick_linear(*v, xd)
        }
    };
    let yfmt = move |v: &f64| {
        if ylog {
            tick_log(*v)
        } else {
            tick_linear(*v, yd)
        }
    };
    chart
        .configure_mesh()
        .x_desc(&p.x.label)
        .y_desc(&p.y.label)
        .x_labels(8)
        .y_labels(8)
        .x_label_formatter(&xfmt)
        .y_label_formatter(&yfmt)
        .label_style(fnt(k, 13.0))
        .axis_desc_style(fnt(k, 15.0))
        .light_line_style(RGBColor(235, 235, 235).stroke_width(px(k, 1.0)))
        .bold_line_style(RGBColor(205, 205, 205).stroke_width(px(k, 1.0)))
        .draw()
        .map_err(e)?;
    for series in &p.series {
        draw_series(&mut chart, series, k, (xlog, ylog))?;
    }
    Ok(())
}

/// One series on a chart: a line (solid or dashed), or markers with their error bars; points
/// a log axis cannot show are left out.
pub(super) fn draw_series<DB, X, Y>(
    chart: &mut ChartContext<'_, DB, Cartesian2d<X, Y>>,
    s: &Series,
    k: f64,
    (xlog, ylog): (bool, bool),
) -> Result<(), String>
where
    DB: DrawingBackend,
    X: Ranged<ValueType = f64>,
    Y: Ranged<ValueType = f64>,
{
    let e = |x: DrawingAreaErrorKind<DB::ErrorType>| x.to_string();
    let ok = |q: &(f64, f64)| {
        q.0.is_finite() && q.1.is_finite() && (!xlog || q.0 > 0.0) && (!ylog || q.1 > 0.0)
    };
    let c = palette(s.color);
    let data: Vec<(f64, f64)> = s.xy.iter().copied().filter(ok).collect();
    match s.mark {
        Mark::Line(Dash::Solid) => {
            chart
                .draw_series(LineSeries::new(data, c.stroke_width(px(k, 2.0))))
                .map_err(e)?;
        }
        Mark::Line(d) => {
            let (on, off) = dash_pattern(d, k);
            chart
                .draw_series(DashedLineSeries::new(
                    data,
                    on,
                    off,
                    c.stroke_width(px(k, 2.0)),
                ))
                .map_err(e)?;
        }
        Mark::Points(m) => {
            if let Some(err) = &s.err {
                let f = |e: f64| if e.is_finite() && e > 0.0 { e } else { 0.0 };
                let bars: Vec<_> =
                    s.xy.iter()
                        .zip(err)
                        .map(|(q, &(lo, hi))| (q, f(lo), f(hi)))
                        .filter(|(q, lo, hi)| ok(q) && lo + hi > 0.0)
                        .map(|(q, lo, hi)| {
                            // on a log axis a bar reaching zero stops three decades down
                            let bottom = if ylog {
                                (q.1 - lo).max(q.1 * 1e-3)
                            } else {
                                q.1 - lo
                            };
                            PathElement::new(
                                vec![(q.0, bottom), (q.0, q.1 + hi)],
                                c.stroke_width(px(k, 1.0)),
                            )
                        })
                        .collect();
                chart.draw_series(bars).map_err(e)?;
            }
            draw_markers(chart, m, c, &data, k)?;
        }
    }
    Ok(())
}

/// Markers of one kind at `data`.
pub(super) fn draw_markers<DB, X, Y>(
    chart: &mut ChartContext<'_, DB, Cartesian2d<X, Y>>,
    m: Marker,
    c: RGBColor,
    data: &[(f64, f64)],
    k: f64,
) -> Result<(), String>
where
    DB: DrawingBackend,
    X: Ranged<ValueType = f64>,
    Y: Ranged<ValueType = f64>,
{
    let e = |x: DrawingAreaErrorKind<DB::ErrorType>| x.to_string();
    let r = px(k, 4.0) as i32;
    let pts = data.iter().copied();
    match m {
        Marker::Circle => chart
            .draw_series(pts.map(|q| EmptyElement::at(q) + Circle::new((0, 0), r, c.filled())))
            .map(|_| ()),
        Marker::Ring => {
            chart
                .draw_series(pts.map(|q| {
                    EmptyElement::at(q) + Circle::new((0, 0), r, c.stroke_width(px(k, 1.5)))
                }))
                .map(|_| ())
        }
        Marker::Square => chart
            .draw_series(
                pts.map(|q| EmptyElement::at(q) + Rectangle::new([(-r, -r), (r, r)], c.filled())),
            )
            .map(|_| ()),
        Marker::Triangle => chart
            .draw_series(pts.map(|q| {
                EmptyElement::at(q)
                    + Polygon::new(vec![(0, -r - 1), (-r - 1, r), (r + 1, r)], c.filled())
            }))
            .map(|_| ()),
        Marker::Cross => chart
            .draw_series(pts.map(|q| {
                let st = c.stroke_width(px(k, 2.0));
                EmptyElement::at(q)
                    + PathElement::new(vec![(-r, -r), (r, r)], st)
                    + PathElement::new(vec![(-r, r), (r, -r)], st)
            }))
            .map(|_| ()),
    }
    .map_err(e)
}
