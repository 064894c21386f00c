//! Pictures of small real datasets: packings (SVG and PNG), the inflation movie (GIF) and the
//! standard plots exist, have the expected size, are not blank, and SVGs parse; a sweep without
//! snapshots gives a clear error.

use crate::common;

use common::png_stats;
use softgrain::aggregate::aggregate;
use softgrain::plot::charts::{PlotOptions, plot_dataset};
use softgrain::plot::figure::Output;
use softgrain::plot::render::{Scales, Shade, draw_frame, load_frames, movie, pick, render};
use std::path::{Path, PathBuf};

/// The sweep of these tests.
fn sweep_text() -> String {
    common::small_sweep(
        r#"name = "pics"
seed = 2
seeds = 2"#,
        "p_l0 = [0.0, 10.0, 20.0, 30.0]\ncompress = 0.02",
        "[record]\nsnapshots_every = 1\nsnapshot_seeds = 1",
    )
}

fn dataset(text: &str, tag: &str) -> PathBuf {
    common::run_sweep(text, "plots", tag)
}

/// The texts of an SVG.
fn svg_texts(text: &str) -> Vec<String> {
    let doc = roxmltree::Document::parse(text).unwrap();
    doc.descendants()
        .filter(|n| n.has_tag_name("text"))
        .map(|n| n.text().unwrap_or("").trim().to_string())
        .filter(|t| !t.is_empty())
        .collect()
}

/// Tick labels are plain (no `-0.000`, no fractional exponents, at most 4 decimals) and
/// axis titles carry a unit in brackets.
fn check_labels(p: &Path) {
    let texts = svg_texts(&std::fs::read_to_string(p).unwrap());
    for t in &texts {
        if let Ok(v) = t.parse::<f64>() {
            assert!(
                !(t.starts_with('-') && v == 0.0),
                "{}: tick '{t}'",
                p.display()
            );
            if let Some((_, d)) = t.split_once('.') {
                let digits = d.split('e').next().unwrap();
                assert!(digits.len() <= 4, "{}: tick '{t}'", p.display());
            }
            if let Some((_, e)) = t.split_once('e') {
                assert!(e.parse::<i32>().is_ok(), "{}: tick '{t}'", p.display());
            }
        }
    }
    // the axis titles name their unit in brackets
    let axis_like: Vec<&String> = texts
        .iter()
        .filter(|t| t.contains("P*l0 (") || t.starts_with("f / <f>") || t.starts_with("E = eps*l0"))
        .collect();
    for t in axis_like {
        assert!(
            t.ends_with(')'),
            "{}: axis '{t}' without a unit",
            p.display()
        );
    }
}

fn check_svg(p: &Path) {
    let text = std::fs::read_to_string(p).unwrap();
    let doc = roxmltree::Document::parse(&text).unwrap_or_else(|e| panic!("{}: {e}", p.display()));
    assert_eq!(doc.root_element().tag_name().name(), "svg");
    assert!(
        doc.descendants().filter(|n| n.is_element()).count() > 50,
        "{}: nearly empty",
        p.display()
    );
}

#[test]
fn render_movie_and_plots_of_a_small_sweep() {
    let dir = dataset(&sweep_text(), "ok");
    let (id, label, frames) = load_frames(&dir, None).unwrap();
    assert_eq!(
        frames.len(),
        8,
        "4 inflation + 4 compression records (strain ±dL/L and ±dL/2L)"
    );
    assert!(label.contains("friction high"));
    let f = pick(&frames, None, Some(28.0)).unwrap();
    assert_eq!(f.p_l0, 30.0);
    assert!(!f.contacts.is_empty());
    let base = dir.join("plots").join("packing");
    std::fs::create_dir_all(base.parent().unwrap()).unwrap();
    let files = render(
        f,
        &label,
        Shade::Contacts,
        &base,
        &Output::default().sized((1000, 860)),
    )
    .unwrap();
    let (w, h, distinct) = png_stats(&files[1]);
    assert_eq!((w, h), (1000, 860));
    assert!(
        distinct > 200,
        "PNG looks blank: {distinct} distinct colours"
    );
    check_svg(&files[0]);
    let gif = movie(
        &frames,
        &label,
        Shade::Area,
        &dir.join("plots").join("movie.gif"),
        200,
    )
    .unwrap();
    let bytes = std::fs::read(&gif).unwrap();
    assert_eq!(&bytes[..6], b"GIF89a");
    // one image descriptor (0x2C after a graphic control extension) per frame
    let frames_in_gif = bytes
        .windows(2)
        .filter(|w| w[0] == 0x00 && w[1] == 0x2C)
        .count();
    assert!(frames_in_gif >= 6, "{frames_in_gif} frames");
    // by prefix
    assert_eq!(load_frames(&dir, Some(&id[..6])).unwrap().0, id);
    // the standard plots
    let opts = common::quick_aggregate(2);
    aggregate(&dir, &opts).unwrap();
    let files = plot_dataset(&dir, &PlotOptions::default()).unwrap();
    for name in [
        "curves",
        "curves_f_wall",
        "curves_porosity",
        "curves_z",
        "bulk_modulus",
        "area_distribution",
    ] {
        assert!(
            files.iter().any(|f| f.file_stem().unwrap() == name),
            "{name} missing"
        );
    }
    assert!(
        files
            .iter()
            .any(|f| f.file_stem().unwrap().to_string_lossy().starts_with("pf_"))
    );
    for f in &files {
        match f.extension().unwrap().to_str().unwrap() {
            "png" => {
                let (w, h, distinct) = png_stats(f);
                let stem = f.file_stem().unwrap().to_string_lossy();
                if stem != "curves" && stem != "pf_z" {
                    assert_eq!((w, h), (900, 640), "{}", f.display());
                }
                assert!(distinct > 50, "{}: blank ({distinct} colours)", f.display());
            }
            "svg" => {
                check_svg(f);
                check_labels(f);
            }
            other => panic!("unexpected {other}"),
        }
    }
    // PDF and a higher DPI on request
    let opts = PlotOptions {
        output: Output {
            dpi: 192,
            svg: false,
            png: true,
            pdf: softgrain::plot::figure::PDF,
            ..Output::default()
        },
        out_dir: Some(dir.join("plots-print")),
        area_p_l0: Some(10.0),
    };
    let print = plot_dataset(&dir, &opts).unwrap();
    assert!(print.iter().all(|f| f.starts_with(dir.join("plots-print"))));
    let png = print
        .iter()
        .find(|f| f.ends_with("bulk_modulus.png"))
        .unwrap();
    assert_eq!(png_stats(png).0, 1800, "192 dpi: twice the pixels");
    if !softgrain::plot::figure::PDF {
        // a build without the `pdf` feature says how to get it, at the command line before
        // any work, and in the library
        let mut pdf_opts = opts.clone();
        pdf_opts.output.pdf = true;
        let e = plot_dataset(&dir, &pdf_opts).unwrap_err().to_string();
        assert!(e.contains("--features pdf"), "{e}");
        let o = std::process::Command::new(env!("CARGO_BIN_EXE_softgrain"))
            .args(["plot", dir.to_str().unwrap(), "--format", "svg,pdf"])
            .output()
            .unwrap();
        assert_eq!(o.status.code(), Some(2));
        let err = String::from_utf8_lossy(&o.stderr);
        assert!(err.contains("--features pdf"), "{err}");
        let _ = std::fs::remove_dir_all(dir);
        return;
    }
    let pdf = std::fs::read(
        print
            .iter()
            .find(|f| f.ends_with("bulk_modulus.pdf"))
            .unwrap(),
    )
    .unwrap();
    assert_eq!(&pdf[..5], b"%PDF-");
    assert!(
        pdf.windows(12).any(|w| w == b"/Type /Page\n"),
        "no page in the PDF"
    );
    assert!(
        pdf.windows(5).any(|w| w == b"/Font"),
        "no embedded font in the PDF"
    );
    assert!(!print.iter().any(|f| f.extension().unwrap() == "svg"));
    let _ = std::fs::remove_dir_all(dir);
}

#[test]
fn missing_snapshots_give_a_clear_error() {
    let dir = dataset(
        &sweep_text()
            .replace("snapshots_every = 1\nsnapshot_seeds = 1\n", "")
            .replace("[record]\n", ""),
        "nosnap",
    );
    let e = load_frames(&dir, None).unwrap_err().to_string();
    assert!(
        e.contains("recorded no snapshots") && e.contains("snapshots_every"),
        "{e}"
    );
    let plan = softgrain::io::dataset::load_plan(&dir).unwrap();
    let e = load_frames(&dir, Some(&plan.replicas[0].id))
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("has no snapshots table") && e.contains("did not record snapshots"),
        "{e}"
    );
    let e = plot_dataset(&dir, &PlotOptions::default())
        .unwrap_err()
        .to_string();
    assert!(e.contains("run `softgrain aggregate"), "{e}");
    let _ = std::fs::remove_dir_all(dir);
}

/// A movie's colour scales hold every frame: drawn on the run's scales, every frame shows the
/// same colour-bar ticks, although the frames' own largest forces differ.
#[test]
fn movie_frames_share_their_scales() {
    let dir = dataset(&sweep_text(), "scales");
    let (_, label, frames) = load_frames(&dir, None).unwrap();
    let all = Scales::of(&frames);
    let own: Vec<Scales> = frames
        .iter()
        .map(|f| Scales::of(std::iter::once(f)))
        .collect();
    assert!(
        own.iter().any(|s| s.force < all.force),
        "frames with less force than the run"
    );
    let force_ticks = softgrain::plot::render::colour_bar_ticks(0.0, all.force);
    let area_ticks = softgrain::plot::render::colour_bar_ticks(all.area.0, all.area.1);
    for f in &frames {
        let mut svg = String::new();
        {
            use plotters::prelude::*;
            let root = SVGBackend::with_string(&mut svg, (760, 620)).into_drawing_area();
            draw_frame(&root, f, &label, Shade::Area, &all).unwrap();
            root.present().unwrap();
        }
        let texts = svg_texts(&svg);
        for t in force_ticks.iter().chain(&area_ticks) {
            assert!(texts.contains(t), "record {}: tick {t} missing", f.step);
        }
        for s in &own {
            assert!(s.area.0 >= all.area.0 && s.area.1 <= all.area.1 && s.force <= all.force);
        }
    }
    let _ = std::fs::remove_dir_all(dir);
}

/// Every file README.md, CHANGELOG.md and the notes in docs/ link to is in the repository,
/// and every README anchor names one of its headings.
#[test]
fn readme_links_resolve() {
    let mut docs = vec![PathBuf::from("README.md"), PathBuf::from("CHANGELOG.md")];
    for e in std::fs::read_dir("docs").unwrap() {
        docs.push(e.unwrap().path());
    }
    let mut n = 0;
    for doc in &docs {
        let text = std::fs::read_to_string(doc).unwrap();
        let base = doc.parent().unwrap();
        for part in text.split("](").skip(1) {
            let target = part.split(')').next().unwrap();
            if target.starts_with("http") {
                continue;
            }
            if let Some(anchor) = target.strip_prefix('#') {
                // GitHub's anchor of a heading: lower case, spaces to dashes, punctuation dropped
                let found = text.lines().filter(|l| l.starts_with('#')).any(|l| {
                    let h: String = l
                        .trim_start_matches('#')
                        .trim()
                        .to_lowercase()
                        .chars()
                        .filter(|c| c.is_alphanumeric() || *c == ' ' || *c == '-' || *c == '_')
                        .map(|c| if c == ' ' { '-' } else { c })
                        .collect();
                    h == anchor
                });
                assert!(found, "{}: no heading for #{anchor}", doc.display());
                continue;
            }
            let path = target.split('#').next().unwrap();
            assert!(
                base.join(path).exists(),
                "{} links to {path}, which is not in the repository",
                doc.display()
            );
            n += 1;
        }
    }
    assert!(n > 0);
}

/// README is a manual: at most 600 lines, with a table of contents.
#[test]
fn readme_is_a_manual() {
    let text = std::fs::read_to_string("README.md").unwrap();
    assert!(
        text.lines().count() <= 600,
        "README.md has {} lines",
        text.lines().count()
    );
    assert!(text.contains("## Contents"));
}
