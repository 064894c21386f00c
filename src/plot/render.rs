//! A packing with its force-chain network, from a dataset's snapshots; and the inflation movie.
//!
//! The box and walls, membranes as filled polygons (shaded by area or by contact count), and a
//! segment between the centroids of every pair in contact, its width and colour proportional to
//! the contact force, with colour bars and the pressure in the caption.

use super::{PlotError, register_font};
use crate::io::DataTable;
use crate::io::dataset::{Dataset, load_plan};
use crate::io::schema::{Contacts, Membranes, Snapshots, Steps, Table};
use crate::io::store::Verify;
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
        let z = k.map_or(0.0, |k| steps.z[k]);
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
            rings,
            area,
            n_contacts,
            contacts,
            z,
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

/// Draws one frame on a drawing area (shared by PNG, SVG and GIF output).
pub fn draw_frame<DB: DrawingBackend>(
    root: &DrawingArea<DB, Shift>,
    f: &Frame,
    label: &str,
    shade: Shade,
    f_scale: f64,
) -> Result<(), String> {
    let e = |x: DrawingAreaErrorKind<DB::ErrorType>| x.to_string();
    root.fill(&WHITE).map_err(e)?;
    let (w, h) = root.dim_in_pixel();
    let (main, footer) = root.split_vertically(h.saturating_sub(22));
    let (plot, bars) = main.split_horizontally(w.saturating_sub(170));
    let l = f.box_size;
    let caption = format!(
        "P*l0 = {:.2}, Z = {:.2}, {} contacts (record {})",
        f.p_l0,
        f.z,
        f.contacts.len(),
        f.step
    );
    let mut chart = ChartBuilder::on(&plot)
        .caption(caption, ("sans-serif", 20))
        .margin(12)
        .x_label_area_size(40)
        .y_label_area_size(48)
        .build_cartesian_2d(-0.02 * l..1.02 * l, -0.02 * l..1.02 * l)
        .map_err(e)?;
    chart
        .configure_mesh()
        .disable_mesh()
        .x_desc("x / r0")
        .y_desc("y / r0")
        .label_style(("sans-serif", 13))
        .draw()
        .map_err(e)?;
    // walls
    chart
        .draw_series(std::iter::once(Rectangle::new(
            [(0.0, 0.0), (l, l)],
            BLACK.stroke_width(3),
        )))
        .map_err(e)?;
    let (a_lo, a_hi) = f
        .area
        .iter()
        .filter(|a| a.is_finite())
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), a| {
            (lo.min(*a), hi.max(*a))
        });
    let c_hi = f.n_contacts.iter().copied().max().unwrap_or(1).max(1) as f64;
    for (k, r) in f.rings.iter().enumerate() {
        if r.is_empty() {
            continue;
        }
        let t = match shade {
            Shade::Area => {
                if a_hi > a_lo {
                    (f.area[k] - a_lo) / (a_hi - a_lo)
                } else {
                    0.5
                }
            }
            Shade::Contacts => f.n_contacts[k] as f64 / c_hi,
        };
        chart
            .draw_series(std::iter::once(Polygon::new(r.clone(), blues(t).filled())))
            .map_err(e)?;
        let mut closed = r.clone();
        closed.push(r[0]);
        chart
            .draw_series(std::iter::once(PathElement::new(
                closed,
                RGBColor(60, 60, 80).stroke_width(1),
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
        let t = force / f_scale;
        let width = (1.0 + 7.0 * t).round() as u32;
        chart
            .draw_series(std::iter::once(PathElement::new(
                vec![cents[i as usize], cents[j as usize]],
                viridis(t).stroke_width(width),
            )))
            .map_err(e)?;
    }
    // colour bars: force (viridis) and membranes (blues)
    let (fb, mb) = bars.split_horizontally(85);
    colour_bar(&fb, "force f", 0.0, f_scale, viridis)?;
    let (name, lo, hi) = match shade {
        Shade::Area => ("area / r0^2", a_lo, a_hi),
        Shade::Contacts => ("contacts", 0.0, c_hi),
    };
    colour_bar(&mb, name, lo, hi, blues)?;
    footer
        .draw(&Text::new(label.to_string(), (14, 2), ("sans-serif", 13)))
        .map_err(e)?;
    Ok(())
}

fn colour_bar<DB: DrawingBackend>(
    area: &DrawingArea<DB, Shift>,
    title: &str,
    lo: f64,
    hi: f64,
    cmap: fn(f64) -> RGBColor,
) -> Result<(), String> {
    let e = |x: DrawingAreaErrorKind<DB::ErrorType>| x.to_string();
    let (_, h) = area.dim_in_pixel();
    let (top, bottom) = (60i32, h as i32 - 80);
    let steps = 64;
    for s in 0..steps {
        let t = s as f64 / (steps - 1) as f64;
        let y1 = bottom - ((bottom - top) as f64 * (s as f64 / steps as f64)) as i32;
        let y0 = bottom - ((bottom - top) as f64 * ((s + 1) as f64 / steps as f64)) as i32;
        area.draw(&Rectangle::new([(10, y0), (30, y1)], cmap(t).filled()))
            .map_err(e)?;
    }
    area.draw(&Rectangle::new(
        [(10, top), (30, bottom)],
        BLACK.stroke_width(1),
    ))
    .map_err(e)?;
    area.draw(&Text::new(
        title.to_string(),
        (4, top - 30),
        ("sans-serif", 13),
    ))
    .map_err(e)?;
    for k in 0..=4 {
        let t = k as f64 / 4.0;
        let y = bottom - ((bottom - top) as f64 * t) as i32;
        area.draw(&Text::new(
            format!("{:.3}", lo + t * (hi - lo)),
            (34, y - 6),
            ("sans-serif", 12),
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

/// Renders one frame to `<base>.svg` and `<base>.png`.
pub fn render(
    frame: &Frame,
    label: &str,
    shade: Shade,
    base: &Path,
) -> Result<Vec<PathBuf>, PlotError> {
    register_font();
    let size = (1000, 860);
    let f_scale = frame
        .contacts
        .iter()
        .map(|c| c.2)
        .fold(0.0, f64::max)
        .max(1e-300);
    let svg = base.with_extension("svg");
    let png = base.with_extension("png");
    let derr = |p: &Path| {
        let p = p.to_path_buf();
        move |m: String| PlotError::Draw {
            path: p,
            message: m,
        }
    };
    {
        let root = SVGBackend::new(&svg, size).into_drawing_area();
        draw_frame(&root, frame, label, shade, f_scale).map_err(derr(&svg))?;
        root.present()
            .map_err(|e| e.to_string())
            .map_err(derr(&svg))?;
    }
    {
        let root = BitMapBackend::new(&png, size).into_drawing_area();
        draw_frame(&root, frame, label, shade, f_scale).map_err(derr(&png))?;
        root.present()
            .map_err(|e| e.to_string())
            .map_err(derr(&png))?;
    }
    Ok(vec![svg, png])
}

/// An animated GIF of all frames (one per recorded pressure), with a common force scale.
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
    let f_scale = frames
        .iter()
        .flat_map(|f| f.contacts.iter().map(|c| c.2))
        .fold(0.0, f64::max)
        .max(1e-300);
    let derr = |m: String| PlotError::Draw {
        path: path.to_path_buf(),
        message: m,
    };
    let root = BitMapBackend::gif(path, (700, 600), delay_ms)
        .map_err(|e| derr(e.to_string()))?
        .into_drawing_area();
    for f in frames {
        draw_frame(&root, f, label, shade, f_scale).map_err(derr)?;
        root.present().map_err(|e| derr(e.to_string()))?;
    }
    Ok(path.to_path_buf())
}
