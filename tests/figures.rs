//! Figures hold all they say: every text of every SVG lies inside its canvas (measured in the
//! embedded font), legend entries are distinct, and a colour bar over an integer quantity ticks
//! at integers. Checked on the plots of a small sweep with many pressure bins here, and by CI
//! on the demo, `sweeps/open-channels.toml` and `sweeps/bench-inflation.toml`
//! (`figures_of_the_datasets_in_softgrain_figure_dirs`).

use crate::common;

use softgrain::plot::charts::{PlotOptions, plot_dataset};
use softgrain::plot::text_width;
use std::path::{Path, PathBuf};

/// One text element of an SVG and its box in CSS pixels.
#[derive(Debug)]
pub struct TextBox {
    pub text: String,
    pub x: f64,
    pub size: f64,
    pub x0: f64,
    pub y0: f64,
    pub x1: f64,
    pub y1: f64,
}

/// Every non-empty text of an SVG with its box: the width measured in the embedded font, the
/// height one em from the top that plotters' `dy` gives, rotations about the anchor applied.
pub fn text_boxes(svg: &str) -> (f64, f64, Vec<TextBox>) {
    let doc = roxmltree::Document::parse(svg).unwrap();
    let root = doc.root_element();
    let num = |n: &roxmltree::Node, k: &str| n.attribute(k).and_then(|v| v.parse::<f64>().ok());
    let (w, h) = (num(&root, "width").unwrap(), num(&root, "height").unwrap());
    let mut out = Vec::new();
    for n in doc.descendants().filter(|n| n.has_tag_name("text")) {
        let text: String = n
            .descendants()
            .filter(|d| d.is_text())
            .filter_map(|d| d.text())
            .collect::<String>()
            .trim()
            .to_string();
        if text.is_empty() {
            continue;
        }
        let (x, y, size) = (
            num(&n, "x").unwrap_or(0.0),
            num(&n, "y").unwrap_or(0.0),
            num(&n, "font-size").unwrap_or(12.0),
        );
        let tw = text_width(&text, size);
        let (a0, a1) = match n.attribute("text-anchor").unwrap_or("start") {
            "middle" => (-0.5 * tw, 0.5 * tw),
            "end" => (-tw, 0.0),
            _ => (0.0, tw),
        };
        // the top of the text relative to y: dy = 0.76em puts y at the top, 0.5ex at the middle
        let dy = n.attribute("dy").unwrap_or("0");
        let top = if dy.contains("0.76em") {
            0.0
        } else if dy.contains("ex") || dy.contains("0.3") {
            -0.5 * size
        } else {
            -0.8 * size
        };
        let (b0, b1) = (top, top + size);
        let rotated = n
            .attribute("transform")
            .is_some_and(|t| t.contains("rotate"));
        let (x0, x1, y0, y1) = if rotated {
            // rotate(270) about the anchor: (a, b) -> (b, -a)
            (x + b0, x + b1, y - a1, y - a0)
        } else {
            (x + a0, x + a1, y + b0, y + b1)
        };
        out.push(TextBox {
            text,
            x,
            size,
            x0,
            y0,
            x1,
            y1,
        });
    }
    (w, h, out)
}

/// The data areas of an SVG's panels: the bounding boxes of their grid lines (plotters draws
/// the mesh in #EBEBEB and #CDCDCD inside the plotting area), merged where they overlap.
pub fn data_areas(svg: &str) -> Vec<[f64; 4]> {
    let doc = roxmltree::Document::parse(svg).unwrap();
    let num = |n: &roxmltree::Node, k: &str| n.attribute(k).and_then(|v| v.parse::<f64>().ok());
    let mut boxes: Vec<[f64; 4]> = Vec::new();
    for n in doc.descendants().filter(|n| n.has_tag_name("line")) {
        let stroke = n.attribute("stroke").unwrap_or("");
        if stroke != "#EBEBEB" && stroke != "#CDCDCD" {
            continue;
        }
        let (Some(x1), Some(y1), Some(x2), Some(y2)) =
            (num(&n, "x1"), num(&n, "y1"), num(&n, "x2"), num(&n, "y2"))
        else {
            continue;
        };
        boxes.push([x1.min(x2), y1.min(y2), x1.max(x2), y1.max(y2)]);
    }
    // merge boxes that touch until none do: one box per panel
    let touch = |a: &[f64; 4], b: &[f64; 4]| {
        a[0] <= b[2] + 0.5 && b[0] <= a[2] + 0.5 && a[1] <= b[3] + 0.5 && b[1] <= a[3] + 0.5
    };
    let mut merged: Vec<[f64; 4]> = Vec::new();
    for b in boxes {
        let mut cur = b;
        while let Some(k) = merged.iter().position(|m| touch(m, &cur)) {
            let m = merged.swap_remove(k);
            cur = [
                m[0].min(cur[0]),
                m[1].min(cur[1]),
                m[2].max(cur[2]),
                m[3].max(cur[3]),
            ];
        }
        merged.push(cur);
    }
    merged
}

/// The figure checks over every SVG of `dir`; returns how many files it read.
pub fn check_figures(dir: &Path) -> usize {
    let mut files: Vec<PathBuf> = std::fs::read_dir(dir)
        .unwrap_or_else(|e| panic!("{}: {e}", dir.display()))
        .map(|e| e.unwrap().path())
        .filter(|p| p.extension().is_some_and(|e| e == "svg"))
        .collect();
    files.sort();
    for p in &files {
        let svg = std::fs::read_to_string(p).unwrap();
        let (w, h, boxes) = text_boxes(&svg);
        let name = p.file_name().unwrap().to_string_lossy();
        // no text over a panel's data area (tick labels, titles and notes sit outside it)
        let areas = data_areas(&svg);
        for b in &boxes {
            for a in &areas {
                let inside = b.x0 < a[2] - 1.0
                    && a[0] + 1.0 < b.x1
                    && b.y0 < a[3] - 1.0
                    && a[1] + 1.0 < b.y1;
                assert!(
                    !inside,
                    "{name}: '{}' at ({:.0}, {:.0})-({:.0}, {:.0}) lies over the data area {a:?}",
                    b.text, b.x0, b.y0, b.x1, b.y1
                );
            }
        }
        for b in &boxes {
            assert!(
                b.x0 >= -0.5 && b.y0 >= -0.5 && b.x1 <= w + 0.5 && b.y1 <= h + 0.5,
                "{name}: '{}' at ({:.0}, {:.0})-({:.0}, {:.0}) leaves the {w}x{h} canvas",
                b.text,
                b.x0,
                b.y0,
                b.x1,
                b.y1
            );
        }
        // the legend: the texts of legend size at the rightmost left edge of that size
        let legend_size = 13.0 / 1.24;
        let at = |b: &TextBox| (b.size - legend_size).abs() < 1e-6;
        let right = boxes
            .iter()
            .filter(|b| at(b) && b.x0 == b.x)
            .map(|b| b.x)
            .fold(f64::NEG_INFINITY, f64::max);
        let mut lines: Vec<&TextBox> = boxes
            .iter()
            .filter(|b| at(b) && b.x == right && b.x0 == b.x && b.x > 0.5 * w)
            .collect();
        lines.sort_by(|a, b| a.y0.total_cmp(&b.y0));
        // an entry's wrapped lines are one line height (17 px) apart, entries 20 px
        let mut legend: Vec<String> = Vec::new();
        let mut last = f64::NEG_INFINITY;
        for b in lines {
            match legend.last_mut() {
                Some(entry) if b.y0 - last < 18.5 => {
                    entry.push(' ');
                    entry.push_str(&b.text);
                }
                _ => legend.push(b.text.clone()),
            }
            last = b.y0;
        }
        let mut seen = std::collections::BTreeSet::new();
        for t in &legend {
            assert!(
                seen.insert(t),
                "{name}: legend entry '{t}' twice in {legend:?}"
            );
        }
    }
    files.len()
}

/// The sweep of these tests.
fn sweep_text() -> String {
    common::small_sweep(
        r#"name = "figs"
seed = 4
seeds = 2"#,
        "p_l0 = { start = 0.0, stop = 60.0, step = 5.0 }\ncompress = 0.02\nshear = 0.01",
        "[record]\nsnapshots_every = 4\nsnapshot_seeds = 1",
    )
}

/// A small sweep with many pressure bins: every plot's texts inside the canvas, legends
/// distinct, also at a size given on the command line (the multi-panel figures take it too).
#[test]
fn every_text_of_every_plot_is_inside_its_figure() {
    use softgrain::aggregate::aggregate;
    let dir = common::run_sweep(&sweep_text(), "figures", "texts");
    let opts = common::quick_aggregate(6);
    aggregate(&dir, &opts).unwrap();
    for (tag, size) in [("default", None), ("small", Some((640u32, 420u32)))] {
        let out = dir.join(format!("plots-{tag}"));
        let mut output = softgrain::plot::figure::Output {
            svg: true,
            png: false,
            ..Default::default()
        };
        if let Some(s) = size {
            output.size = s;
            output.size_given = true;
        }
        let opts = PlotOptions {
            output,
            out_dir: Some(out.clone()),
            area_p_l0: None,
        };
        plot_dataset(&dir, &opts).unwrap();
        let n = check_figures(&out);
        assert!(n >= 10, "{n} figures");
        if let Some((w, _)) = size {
            // every figure is as wide as asked (it may grow taller to hold its notes)
            for e in std::fs::read_dir(&out).unwrap() {
                let p = e.unwrap().path();
                let (fw, fh, _) = text_boxes(&std::fs::read_to_string(&p).unwrap());
                assert_eq!(fw, w as f64, "{}", p.display());
                assert!(fh >= 420.0);
            }
        }
    }
}

/// CI's check of real datasets: `SOFTGRAIN_FIGURE_DIRS` lists plot directories separated by
/// `:` (each checked as above).
#[test]
#[ignore]
fn figures_of_the_datasets_in_softgrain_figure_dirs() {
    let dirs = std::env::var("SOFTGRAIN_FIGURE_DIRS").expect("SOFTGRAIN_FIGURE_DIRS");
    let mut total = 0;
    for d in dirs.split(':').filter(|d| !d.is_empty()) {
        total += check_figures(Path::new(d));
    }
    assert!(total > 0, "no figures in {dirs}");
    println!("{total} figures checked");
}

/// A colour bar over a count ticks at integers only, at their places on the bar; a continuous
/// one keeps five even ticks.
#[test]
fn integer_colour_bars_tick_at_integers() {
    use softgrain::plot::render::colour_bar_marks;
    let m = colour_bar_marks(0.0, 6.0, true);
    let labels: Vec<&str> = m.iter().map(|t| t.1.as_str()).collect();
    assert_eq!(labels, ["0", "1", "2", "3", "4", "5", "6"]);
    assert!((m[3].0 - 0.5).abs() < 1e-12);
    let m = colour_bar_marks(0.0, 5.0, true);
    assert!(m.iter().all(|t| t.1.parse::<i64>().is_ok()), "{m:?}");
    let m = colour_bar_marks(0.0, 40.0, true);
    assert!(
        m.len() <= 9 && m.iter().all(|t| t.1.parse::<i64>().is_ok()),
        "{m:?}"
    );
    assert_eq!(colour_bar_marks(0.0, 6.0, false).len(), 5);
}

const STAGES: &str = r#"
name = "stages"
seed = 6
[scene]
n_membranes = 6
n_points = 16
box = 6.5
eps_l0 = 300.0
[protocol]
p_l0 = [0.0, 10.0, 20.0, 40.0]
compress = 0.02
shear = 0.01
[record]
snapshots_every = 1
snapshot_seeds = 1
"#;

/// Frames say what they show: inflation frames by their pressure, compression and shear frames
/// by their stage and strain too, in captions and in the file names `render` gives them
/// (`render --p-l0 20` writes `packing-<id>-p20`).
#[test]
fn frames_are_named_and_captioned_by_pressure_and_stage() {
    use softgrain::plot::render::{caption, frame_name, load_frames};
    let dir = common::run_sweep(STAGES, "figures", "stages");
    let (id, _, frames) = load_frames(&dir, None).unwrap();
    let stages: Vec<&str> = frames.iter().map(|f| f.stage.as_str()).collect();
    assert!(
        stages.contains(&"compress") && stages.contains(&"shear"),
        "{stages:?}"
    );
    let mut names = std::collections::BTreeSet::new();
    for f in &frames {
        let (c, n) = (caption(f), frame_name(f));
        assert!(names.insert(n.clone()), "two frames named {n}");
        match f.stage.as_str() {
            "inflate" => {
                assert_eq!(n, format!("p{}", f.p_l0));
                assert!(c.starts_with("P*l0 = "), "{c}");
            }
            "compress" => {
                assert!(c.starts_with("compressed dL/L = "), "{c}");
                assert!(n.starts_with("p40-compress"), "{n}");
                assert!(f.strain.abs() > 0.0 && f.strain.abs() <= 0.02 + 1e-12);
            }
            _ => {
                assert!(c.starts_with("sheared s - 1 = "), "{c}");
                assert!(n.starts_with("p40-shear"), "{n}");
            }
        }
    }
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_softgrain"))
        .args(["render"])
        .arg(&dir)
        .args(["--p-l0", "20", "--format", "svg"])
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let want = dir.join("plots").join(format!("packing-{id}-p20.svg"));
    assert!(want.exists(), "{}", String::from_utf8_lossy(&out.stdout));
}
