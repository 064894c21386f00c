//! Helpers shared by the integration tests.
#![allow(
    dead_code,
    reason = "each test file uses a different part of these helpers"
)]

use rand::{RngExt, SeedableRng};
use rand_pcg::Pcg64Mcg;
use softgrain::{Real, Vec2};

/// A regular n-gon of circumradius r around c, counter-clockwise, starting at `phase`.
pub fn ring(c: Vec2, r: Real, n: usize, phase: Real) -> Vec<Vec2> {
    (0..n)
        .map(|s| {
            let t = phase + 2.0 * std::f64::consts::PI * s as Real / n as Real;
            c + Vec2::new(t.cos(), t.sin()) * r
        })
        .collect()
}

/// A ring with each point jittered radially and tangentially by up to `amp` (stays simple for
/// small amp).
pub fn wobbly_ring(c: Vec2, r: Real, n: usize, amp: Real, rng: &mut Pcg64Mcg) -> Vec<Vec2> {
    let mut pts = ring(c, r, n, rng.random::<f64>());
    for p in &mut pts {
        p.x += amp * (2.0 * rng.random::<f64>() - 1.0);
        p.y += amp * (2.0 * rng.random::<f64>() - 1.0);
    }
    pts
}

pub fn rng(seed: u64) -> Pcg64Mcg {
    Pcg64Mcg::seed_from_u64(seed)
}

pub fn bits(v: Real) -> u64 {
    v.to_bits()
}

/// PNG width, height and number of distinct pixel values (a blank picture has few).
pub fn png_stats(p: &std::path::Path) -> (u32, u32, usize) {
    let dec = png::Decoder::new(std::io::BufReader::new(std::fs::File::open(p).unwrap()));
    let mut r = dec.read_info().unwrap();
    let mut buf = vec![0; r.output_buffer_size().unwrap()];
    let info = r.next_frame(&mut buf).unwrap();
    let bpp = info.line_size / info.width as usize;
    let distinct: std::collections::BTreeSet<&[u8]> =
        buf[..info.buffer_size()].chunks(bpp).collect();
    (info.width, info.height, distinct.len())
}

/// A fresh directory under the system's temporary directory, named by the test file, a tag and
/// the process (removed first if a crashed run left it).
pub fn tmp_dir(file: &str, tag: &str) -> std::path::PathBuf {
    let d = std::env::temp_dir().join(format!("softgrain-{file}-{tag}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    d
}

/// Plans the sweep `text` and runs it quietly into [`tmp_dir`]`(file, tag)`; returns the
/// dataset directory.
pub fn run_sweep(text: &str, file: &str, tag: &str) -> std::path::PathBuf {
    use softgrain::runner::{Progress, RunOptions, run_plan};
    let out = tmp_dir(file, tag);
    let plan = softgrain::sweep::Plan::from_str(text, std::path::Path::new("sweep.toml")).unwrap();
    let mut o = RunOptions::new(&out);
    o.progress = Progress::Quiet;
    run_plan(&plan, &o).unwrap();
    out
}
