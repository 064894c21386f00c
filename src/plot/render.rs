//! A packing with its force-chain network, from a dataset's snapshots; and the inflation movie.
//!
//! The box and walls, membranes as filled polygons (shaded by area or by contact count), and a
//! segment between the centroids of every pair in contact, its width and colour proportional to
//! the contact force, with colour bars and the pressure in the caption.

use super::figure::{Output, px};
use super::{PlotError, register_font};
use crate::io::DataTable;
use crate::io::dataset::{Dataset, load_plan};
use crate::io::schema::{Contacts, Membranes, Snapshots, Steps, Table};
use crate::io::store::Verify;
use crate::protocol::Stage;
use plotters::coord::Shift;
use plotters::prelude::*;
use std::path::{Path, PathBuf};

/// What shades the membranes.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum Shade {
    /// Membrane area.
    Area,
    /// Number of membranes it touches.
    Contacts,
}

/// One recorded state of a replica, ready to draw.
#[derive(Clone, Debug)]
pub struct Frame {
    /// Record index.
    pub step: i32,
    /// Pressure force.
    pub p_l0: f64,
    /// Box side at this record.
    pub box_size: f64,
    /// The box's sides `(L_x, L_y)` (a rectangle under the shear protocol).
    pub sides: (f64, f64),
    /// Points of each membrane.
    pub rings: Vec<Vec<(f64, f64)>>,
    /// Per membrane: area and contact count.
    pub area: Vec<f64>,
    /// Contacts per membrane.
    pub n_contacts: Vec<u32>,
    /// Contacts: (i, j, f).
    pub contacts: Vec<(u32, u32, f64)>,
    /// Z of the packing.
    pub z: f64,
    /// Protocol stage: `inflate`, `compress` or `shear`.
    pub stage: String,
    /// Strain of the box against the scene's: dL/L while compressing, s - 1 (pure shear by
    /// the factor s) while shearing, 0 while inflating.
    pub strain: f64,
}

/// All recorded frames of a replica (those with snapshots), in order.
pub fn load_frames(
    dir: &Path,
    replica: Option<&str>,
) -> Result<(String, String, Vec<Frame>), PlotError> {
    let plan = load_plan(dir)?;
    let job = match replica {
        Some(r) => {
            let hits: Vec<_> = plan.replicas.iter().filter(|j| j.id.starts_with(r)).collect();
            match hits.len() {
                0 => return Err(PlotError::Missing(format!("no replica '{r}' in the plan of {}", dir.display()))),
                1 => hits[0],
                k => return Err(PlotError::Missing(format!("replica prefix '{r}' matches {k} replicas; give more digits"))),
            }
        }
        None => plan.replicas.iter().find(|j| j.snapshots).ok_or_else(|| {
            PlotError::Missing(format!(
                "sweep '{}' recorded no snapshots: set [record] snapshots_every = 1 (and snapshot_seeds) in the sweep file and rerun it (finished replicas without snapshots are redone)",
                plan.name
            ))
        })?,
    };
    let ds = Dataset::open(dir, Verify::Quick)?;
    let sp = dir.join("data").join(DataTable::Snapshots.name());
    let snaps: Option<Snapshots> = ds.read(job, DataTable::Snapshots)?;
    let Some(snaps) = snaps else {
        return Err(PlotError::Missing(format!(
            "replica {} has no snapshots table ({} missing): {}",
            job.id,
            sp.display(),
            if job.snapshots {
                "it has not been run yet (softgrain run)"
            } else {
                "the sweep did not record snapshots for it; set [record] snapshots_every and snapshot_seeds"
            }
        )));
    };
    let nm = job.scene.n_membranes;
    let steps: Steps = ds.read(job, DataTable::Steps)?.unwrap_or_default();
    let mem: Option<Membranes> = ds.read(job, DataTable::Membranes)?;
    let con: Option<Contacts> = ds.read(job, DataTable::Contacts)?;
    let mut frames = Vec::new();
    let mut i = 0;
    while i < snaps.len() {
        let step = snaps.step[i];
        let mut rings = vec![Vec::new(); nm];
        let p_l0 = snaps.p_l0[i];
        while i < snaps.len() && snaps.step[i] == step {
            let m = snaps.membrane[i] as usize;
            if m >= nm {
                return Err(PlotError::Missing(format!(
                    "{}: membrane {m} in a scene of {nm} membranes",
                    sp.display()
                )));
            }
            rings[m].push((snaps.x[i], snaps.y[i]));
            i += 1;
        }
        let k = steps.step.iter().position(|s| *s == step);
        let box_size = k.map_or(job.scene.box_size, |k| steps.box_current[k]);
        let shear = k.map_or(1.0, |k| steps.box_shear[k]);
        let sides = crate::forces::box_sides(box_size, shear);
        let z = k.map_or(0.0, |k| steps.z[k]);
        let stage = k.map_or(Stage::Inflate, |k| steps.stage[k]);
        let strain = match stage {
            Stage::Compress => box_size / job.scene.box_size - 1.0,
            Stage::Shear => shear - 1.0,
            Stage::Inflate => 0.0,
        };
        let mut area = vec![f64::NAN; nm];
        let mut n_contacts = vec![0u32; nm];
        if let Some(m) = &mem {
            for r in (0..m.len()).filter(|&r| m.step[r] == step && (m.membrane[r] as usize) < nm) {
                area[m.membrane[r] as usize] = m.area[r];
                n_contacts[m.membrane[r] as usize] = m.n_contacts[r].max(0) as u32;
            }
        }
        let mut contacts = Vec::new();
        if let Some(c) = &con {
            let ok = |k: i32| k >= 0 && (k as usize) < nm;
            for r in (0..c.len()).filter(|&r| c.step[r] == step && ok(c.i[r]) && ok(c.j[r])) {
                contacts.push((c.i[r] as u32, c.j[r] as u32, c.f[r]));
            }
        }
        for (k, r) in rings.iter().enumerate() {
            if area[k].is_nan() && !r.is_empty() {
                let pts: Vec<crate::Vec2> = r.iter().map(|p| crate::Vec2::new(p.0, p.1)).collect();
                area[k] = crate::math::polygon_area(&pts);
            }
        }
        frames.push(Frame {
            step,
            p_l0,
            box_size,
            sides,
            rings,
            area,
            n_contacts,
            contacts,
            z,
            stage: stage.to_string(),
            strain,
        });
    }
    let label = format!(
        "friction {}, E = {}, N = {}, n = {}, law {}, seed {}",
        job.scene.friction,
        job.scene.eps_l0,
        job.scene.n_membranes,
        job.scene.n_points,
        job.scene.pressure_law,
        job.scene.seed
    );
    Ok((job.id.clone(), label, frames))
}

fn centroid(r: &[(f64, f64)]) -> (f64, f64) {
    let pts: Vec<crate::Vec2> = r.iter().map(|p| crate::Vec2::new(p.0, p.1)).collect();
    let c = crate::math::polygon_centroid(&pts);
    (c.x, c.y)
}

fn viridis(t: f64) -> RGBColor {
    use plotters::style::colors::colormaps::ViridisRGB;
    ViridisRGB::get_color(t.clamp(0.0, 1.0))
}

fn blues(t: f64) -> RGBColor {
    let t = t.clamp(0.0, 1.0);
    let lerp = |a: f64, b: f64| (a + (b - a) * t) as u8;
    RGBColor(lerp(235.0, 90.0), lerp(242.0, 140.0), lerp(250.0, 205.0))
}

/// The colour scales of a picture or a movie, fixed over all its frames: the largest contact
/// force, the range of membrane areas and the largest contact count.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Scales {
    /// Force at the top of the force scale.
    pub force: f64,
    /// Membrane areas at the ends of the area scale.
    pub area: (f64, f64),
    /// Contact count at the top of the contact scale.
    pub contacts: f64,
}

impl Scales {
    /// The scales that hold every frame of `frames`.
    pub fn of<'a>(frames: impl IntoIterator<Item = &'a Frame>) -> Scales {
        let mut s = Scales {
            force: 0.0,
            area: (f64::INFINITY, f64::NEG_INFINITY),
            contacts: 1.0,
        };
        for f in frames {
            for c in &f.contacts {
                if c.2.is_finite() {
                    s.force = s.force.max(c.2);
                }
            }
            for a in f.area.iter().filter(|a| a.is_finite()) {
                s.area = (s.area.0.min(*a), s.area.1.max(*a));
            }
            s.contacts = s
                .contacts
                .max(f.n_contacts.iter().copied().max().unwrap_or(0) as f64);
        }
        s.force = s.force.max(1e-300);
        if !(s.area.0.is_finite() && s.area.1 > s.area.0) {
            let a = if s.area.0.is_finite() { s.area.0 } else { 1.0 };
            s.area = (a * 0.9, a * 1.1 + 1e-300);
        }
        s
    }

    /// The shading scale of `shade`: its title and range.
    pub fn shade_range(&self, shade: Shade) -> (&'static str, f64, f64) {
        match shade {
            Shade::Area => ("membrane area (r0^2)", self.area.0, self.area.1),
            Shade::Contacts => ("contacts per membrane", 0.0, self.contacts),
        }
    }
}

/// One packing in a drawing area: box, membranes shaded on `scales`, force chains.
fn draw_packing<DB: DrawingBackend>(
    area: &DrawingArea<DB, Shift>,
    f: &Frame,
    caption: &str,
    shade: Shade,
    scales: &Scales,
    k: f64,
) -> Result<(), String> {
    let e = |x: DrawingAreaErrorKind<DB::ErrorType>| x.to_string();
    let (lx, ly) = f.sides;
    let span = lx.max(ly);
    let d = super::figure::tick_decimals(span);
    let fmt = move |v: &f64| super::figure::tick_linear(*v, d.saturating_sub(1));
    let mut chart = ChartBuilder::on(area)
        .caption(caption, ("sans-serif", 15.0 * k))
        .margin(px(k, 8.0))
        .x_label_area_size(px(k, 38.0))
        .y_label_area_size(px(k, 46.0))
        .build_cartesian_2d(-0.02 * span..1.02 * span, -0.02 * span..1.02 * span)
        .map_err(e)?;
    chart
        .configure_mesh()
        .disable_mesh()
        .x_desc("x (r0)")
        .y_desc("y (r0)")
        .x_label_formatter(&fmt)
        .y_label_formatter(&fmt)
        .label_style(("sans-serif", 12.0 * k))
        .axis_desc_style(("sans-serif", 13.0 * k))
        .draw()
        .map_err(e)?;
    // walls
    chart
        .draw_series(std::iter::once(Rectangle::new(
            [(0.0, 0.0), (lx, ly)],
            BLACK.stroke_width(px(k, 3.0)),
        )))
        .map_err(e)?;
    let (_, lo, hi) = scales.shade_range(shade);
    for (m, r) in f.rings.iter().enumerate() {
        if r.is_empty() {
            continue;
        }
        let v = match shade {
            Shade::Area => f.area[m],
            Shade::Contacts => f.n_contacts[m] as f64,
        };
        let t = if hi > lo { (v - lo) / (hi - lo) } else { 0.5 };
        chart
            .draw_series(std::iter::once(Polygon::new(r.clone(), blues(t).filled())))
            .map_err(e)?;
        let mut closed = r.clone();
        closed.push(r[0]);
        chart
            .draw_series(std::iter::once(PathElement::new(
                closed,
                RGBColor(60, 60, 80).stroke_width(px(k, 1.0)),
            )))
            .map_err(e)?;
    }
    // force chains, weakest first so that strong chains are on top
    let cents: Vec<(f64, f64)> = f
        .rings
        .iter()
        .map(|r| {
            if r.is_empty() {
                (f64::NAN, f64::NAN)
            } else {
                centroid(r)
            }
        })
        .collect();
    let mut cs = f.contacts.clone();
    cs.sort_by(|a, b| a.2.total_cmp(&b.2));
    for (i, j, force) in cs {
        let t = (force / scales.force).clamp(0.0, 1.0);
        let width = px(k, 1.0 + 7.0 * t);
        chart
            .draw_series(std::iter::once(PathElement::new(
                vec![cents[i as usize], cents[j as usize]],
                viridis(t).stroke_width(width),
            )))
            .map_err(e)?;
    }
    Ok(())
}

/// The caption of a frame.
pub fn caption(f: &Frame) -> String {
    let stage = match f.stage.as_str() {
        "compress" => format!("compressed dL/L = {:+.4}, ", f.strain),
        "shear" => format!("sheared s - 1 = {:+.4}, ", f.strain),
        _ => String::new(),
    };
    format!(
        "{stage}P*l0 = {:.2}, Z = {:.2}, {} contacts (record {})",
        f.p_l0,
        f.z,
        f.contacts.len(),
        f.step
    )
}

/// A frame's name in file names: its pressure, and its stage and strain where it is not an
/// inflation record (`p40`, `p40-compress-0.02`, `p40-shear+0.004`).
pub fn frame_name(f: &Frame) -> String {
    let p = (f.p_l0 * 1e4).round() / 1e4;
    match f.stage.as_str() {
        "compress" | "shear" => format!("p{p}-{}{:+}", f.stage, (f.strain * 1e4).round() / 1e4),
        _ => format!("p{p}"),
    }
}

/// Packings on a grid of panels with one pair of colour bars (force, shading) for all of them,
/// and the replica's description under them: one frame or many, on fixed scales.
pub struct Packings<'a> {
    /// The frames, in reading order.
    pub frames: Vec<&'a Frame>,
    /// The replica's description.
    pub label: String,
    /// What shades the membranes.
    pub shade: Shade,
    /// The colour scales.
    pub scales: Scales,
    /// Panels per row.
    pub cols: usize,
}

impl super::figure::Drawing for Packings<'_> {
    fn draw_on<DB: DrawingBackend>(
        &self,
        root: &DrawingArea<DB, Shift>,
        k: f64,
    ) -> Result<(), String> {
        let e = |x: DrawingAreaErrorKind<DB::ErrorType>| x.to_string();
        root.fill(&WHITE).map_err(e)?;
        let (w, h) = root.dim_in_pixel();
        let (main, footer) = root.split_vertically(h.saturating_sub(px(k, 24.0)));
        let (plots, bars) = main.split_horizontally(w.saturating_sub(px(k, 190.0)));
        let cols = self.cols.max(1);
        let rows = self.frames.len().div_ceil(cols).max(1);
        let cells = plots.split_evenly((rows, cols));
        for (f, cell) in self.frames.iter().zip(&cells) {
            draw_packing(cell, f, &caption(f), self.shade, &self.scales, k)?;
        }
        let (fb, mb) = bars.split_horizontally(px(k, 95.0));
        colour_bar(
            &fb,
            "contact force (F)",
            0.0,
            self.scales.force,
            false,
            viridis,
            k,
        )?;
        let (name, lo, hi) = self.scales.shade_range(self.shade);
        let integer = self.shade == Shade::Contacts;
        colour_bar(&mb, name, lo, hi, integer, blues, k)?;
        footer
            .draw(&Text::new(
                self.label.clone(),
                (px(k, 14.0) as i32, px(k, 3.0) as i32),
                ("sans-serif", 13.0 * k),
            ))
            .map_err(e)?;
        Ok(())
    }
}

/// Draws one frame on a drawing area with its colour bars on `scales` (one frame of a movie).
pub fn draw_frame<DB: DrawingBackend>(
    root: &DrawingArea<DB, Shift>,
    f: &Frame,
    label: &str,
    shade: Shade,
    scales: &Scales,
) -> Result<(), String> {
    use super::figure::Drawing;
    register_font();
    Packings {
        frames: vec![f],
        label: label.to_string(),
        shade,
        scales: *scales,
        cols: 1,
    }
    .draw_on(root, 1.0)
}

/// The tick labels of a colour bar from `lo` to `hi` (five, evenly spaced).
pub fn colour_bar_ticks(lo: f64, hi: f64) -> Vec<String> {
    colour_bar_marks(lo, hi, false)
        .into_iter()
        .map(|t| t.1)
        .collect()
}

/// The ticks of a colour bar from `lo` to `hi`: (fraction of the bar's height, label). Five
/// evenly spaced for a continuous quantity; for a count (`integer`), integers only, every one
/// up to 8 and an integer step above.
pub fn colour_bar_marks(lo: f64, hi: f64, integer: bool) -> Vec<(f64, String)> {
    if integer && hi > lo {
        let (a, b) = (lo.ceil() as i64, hi.floor() as i64);
        let step = ((b - a) as f64 / 8.0).ceil().max(1.0) as i64;
        return (a..=b)
            .step_by(step as usize)
            .map(|v| ((v as f64 - lo) / (hi - lo), v.to_string()))
            .collect();
    }
    let d = super::figure::tick_decimals(hi - lo);
    (0..=4)
        .map(|i| {
            let t = i as f64 / 4.0;
            (t, super::figure::tick_linear(lo + t * (hi - lo), d))
        })
        .collect()
}

#[allow(clippy::too_many_arguments)]
fn colour_bar<DB: DrawingBackend>(
    area: &DrawingArea<DB, Shift>,
    title: &str,
    lo: f64,
    hi: f64,
    integer: bool,
    cmap: fn(f64) -> RGBColor,
    k: f64,
) -> Result<(), String> {
    let e = |x: DrawingAreaErrorKind<DB::ErrorType>| x.to_string();
    let (_, h) = area.dim_in_pixel();
    let (top, bottom) = (px(k, 70.0) as i32, h as i32 - px(k, 60.0) as i32);
    let (x0, x1) = (px(k, 10.0) as i32, px(k, 30.0) as i32);
    let steps = 64;
    for s in 0..steps {
        let t = s as f64 / (steps - 1) as f64;
        let y1 = bottom - ((bottom - top) as f64 * (s as f64 / steps as f64)) as i32;
        let y0 = bottom - ((bottom - top) as f64 * ((s + 1) as f64 / steps as f64)) as i32;
        area.draw(&Rectangle::new([(x0, y0), (x1, y1)], cmap(t).filled()))
            .map_err(e)?;
    }
    area.draw(&Rectangle::new(
        [(x0, top), (x1, bottom)],
        BLACK.stroke_width(px(k, 1.0)),
    ))
    .map_err(e)?;
    // the title in two lines at most, above the bar
    let words: Vec<&str> = title.split(' ').collect();
    let half = words.len().div_ceil(2);
    for (i, line) in [words[..half].join(" "), words[half..].join(" ")]
        .iter()
        .filter(|l| !l.is_empty())
        .enumerate()
    {
        area.draw(&Text::new(
            line.clone(),
            (
                px(k, 4.0) as i32,
                top - px(k, 44.0) as i32 + i as i32 * px(k, 16.0) as i32,
            ),
            ("sans-serif", 12.0 * k),
        ))
        .map_err(e)?;
    }
    for (f, t) in colour_bar_marks(lo, hi, integer) {
        let y = bottom - ((bottom - top) as f64 * f) as i32;
        area.draw(&Text::new(
            t,
            (x1 + px(k, 4.0) as i32, y - px(k, 6.0) as i32),
            ("sans-serif", 12.0 * k),
        ))
        .map_err(e)?;
    }
    Ok(())
}

/// Picks a frame by record index or by the nearest pressure (default: the last inflation record).
pub fn pick(frames: &[Frame], step: Option<i32>, p_l0: Option<f64>) -> Result<&Frame, PlotError> {
    if frames.is_empty() {
        return Err(PlotError::Missing(
            "the replica's snapshots table is empty".into(),
        ));
    }
    if let Some(s) = step {
        return frames.iter().find(|f| f.step == s).ok_or_else(|| {
            PlotError::Missing(format!(
                "no snapshot at record {s}; recorded: {}",
                frames
                    .iter()
                    .map(|f| f.step.to_string())
                    .collect::<Vec<_>>()
                    .join(", ")
            ))
        });
    }
    if let Some(p) = p_l0 {
        return Ok(frames
            .iter()
            .min_by(|a, b| (a.p_l0 - p).abs().total_cmp(&(b.p_l0 - p).abs()))
            .expect("non-empty"));
    }
    Ok(frames
        .iter()
        .rev()
        .find(|f| (f.box_size - frames[0].box_size).abs() < 1e-12)
        .unwrap_or(&frames[frames.len() - 1]))
}

/// Renders one frame to `<base>.svg` and `<base>.png` (as `out` asks), on its own scales.
pub fn render(
    frame: &Frame,
    label: &str,
    shade: Shade,
    base: &Path,
    out: &Output,
) -> Result<Vec<PathBuf>, PlotError> {
    render_grid(&[frame], label, shade, base, out)
}

/// Renders frames on a grid of panels with one colour scale for all (the paper's packings at a
/// sequence of pressures).
pub fn render_grid(
    frames: &[&Frame],
    label: &str,
    shade: Shade,
    base: &Path,
    out: &Output,
) -> Result<Vec<PathBuf>, PlotError> {
    if frames.is_empty() {
        return Err(PlotError::Missing("no frames to draw".into()));
    }
    let cols = match frames.len() {
        1 => 1,
        2 | 4 => 2,
        _ => 3,
    };
    let pic = Packings {
        frames: frames.to_vec(),
        label: label.to_string(),
        shade,
        scales: Scales::of(frames.iter().copied()),
        cols,
    };
    super::figure::save(&pic, base, out)
}

/// The default size of a picture of `n` packings.
pub fn grid_size(n: usize) -> (u32, u32) {
    match n {
        0 | 1 => (1000, 860),
        2 => (1500, 700),
        3 => (1900, 660),
        4 => (1300, 1150),
        n => (1900, 560 * n.div_ceil(3) as u32 + 40),
    }
}

/// An animated GIF of all frames (one per recorded pressure), every colour scale fixed over the
/// whole run.
pub fn movie(
    frames: &[Frame],
    label: &str,
    shade: Shade,
    path: &Path,
    delay_ms: u32,
) -> Result<PathBuf, PlotError> {
    register_font();
    if frames.is_empty() {
        return Err(PlotError::Missing("no frames to animate".into()));
    }
    let scales = Scales::of(frames);
    let derr = |m: String| PlotError::Draw {
        path: path.to_path_buf(),
        message: m,
    };
    let (w, h) = (760u32, 620u32);
    let mut gif_bytes = Vec::new();
    {
        let mut enc = gif::Encoder::new(&mut gif_bytes, w as u16, h as u16, &[])
            .map_err(|e| derr(e.to_string()))?;
        enc.set_repeat(gif::Repeat::Infinite)
            .map_err(|e| derr(e.to_string()))?;
        let mut rgb = vec![0u8; w as usize * h as usize * 3];
        for f in frames {
            {
                let root = BitMapBackend::with_buffer(&mut rgb, (w, h)).into_drawing_area();
                draw_frame(&root, f, label, shade, &scales).map_err(derr)?;
                root.present().map_err(|e| derr(e.to_string()))?;
            }
            // NeuQuant palette per frame (speed 10: as fast as it is accurate enough)
            let mut frame = gif::Frame::from_rgb_speed(w as u16, h as u16, &rgb, 10);
            frame.delay = (delay_ms.saturating_add(5) / 10).min(u16::MAX as u32) as u16;
            enc.write_frame(&frame).map_err(|e| derr(e.to_string()))?;
        }
    }
    // written to a fresh temporary beside it, then renamed: never through a link, and a full
    // disk leaves the old movie
    crate::io::store::write_output(path, &gif_bytes)?;
    Ok(path.to_path_buf())
}
