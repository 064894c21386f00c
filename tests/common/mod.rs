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

/// Four cheap replicas (two seeds of each friction) for the store's tests.
pub const TINY_SWEEP: &str = r#"
name = "tiny"
seed = 5
seeds = 2
[scene]
n_membranes = 4
n_points = 12
box = 5.2
eps_l0 = 300.0
[protocol]
p_l0 = [0.0, 30.0, 60.0]
[axes]
friction = ["high", "zero"]
"#;

/// Copies a directory as it is (`cp -a`), replacing `to`.
pub fn copy_dir(from: &std::path::Path, to: &std::path::Path) {
    let _ = std::fs::remove_dir_all(to);
    assert!(
        std::process::Command::new("cp")
            .arg("-a")
            .arg(from)
            .arg(to)
            .status()
            .unwrap()
            .success()
    );
}

/// Rewrites a compacted file with the rows of `b`, keeping its schema and key-value metadata
/// (provenance, commit record).
pub fn rewrite_parquet(p: &std::path::Path, b: &arrow_array::RecordBatch) {
    use parquet::file::metadata::KeyValue;
    let schema = softgrain::io::read::read_schema(p).unwrap();
    let kv: Vec<KeyValue> = schema
        .metadata()
        .iter()
        .filter(|(k, _)| k.as_str() != "ARROW:schema")
        .map(|(k, v)| KeyValue::new(k.clone(), v.clone()))
        .collect();
    let props = parquet::file::properties::WriterProperties::builder()
        .set_compression(parquet::basic::Compression::ZSTD(Default::default()))
        .set_key_value_metadata(Some(kv))
        .build();
    let mut bytes = Vec::new();
    let mut w = parquet::arrow::ArrowWriter::try_new(&mut bytes, b.schema(), Some(props)).unwrap();
    w.write(b).unwrap();
    w.close().unwrap();
    std::fs::write(p, bytes).unwrap();
}

/// Every replica's rows of every table as the store reads them (timing columns aside), by
/// replica and table.
pub fn replica_rows(
    out: &std::path::Path,
) -> std::collections::BTreeMap<(String, softgrain::io::DataTable), Vec<arrow_array::ArrayRef>> {
    use softgrain::io::dataset::Dataset;
    use softgrain::io::store::{Verify, read_replica_batch};
    let ds = Dataset::open(out, Verify::Full).unwrap();
    let mut v = std::collections::BTreeMap::new();
    for j in &ds.plan.replicas {
        for t in softgrain::io::DataTable::ALL {
            if let Some(b) = read_replica_batch(out, &ds.state, j, &ds.plan.name, t).unwrap() {
                let cols = b
                    .schema()
                    .fields()
                    .iter()
                    .zip(b.columns())
                    .filter(|(f, _)| f.name() != "wall_time_s" && f.name() != "finished_at")
                    .map(|(_, c)| c.clone())
                    .collect();
                v.insert((j.id.clone(), t), cols);
            }
        }
    }
    v
}

/// Aggregation options for small test datasets: `p_bins` pressure bins, few bootstrap draws
/// (5 each) and tails of at least 10 samples.
pub fn quick_aggregate(p_bins: usize) -> softgrain::aggregate::AggregateOptions {
    softgrain::aggregate::AggregateOptions {
        fit: softgrain::aggregate::fit::FitSpec {
            n_boot: 5,
            n_cluster_boot: 5,
            min_tail: 10,
            ..Default::default()
        },
        p_bins,
        ..Default::default()
    }
}

/// [`tmp_dir`], created empty.
pub fn new_dir(file: &str, tag: &str) -> std::path::PathBuf {
    let d = tmp_dir(file, tag);
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// The small sweep of the analysis tests: 9 membranes of 16 points at E = 300 in a box of 7.5,
/// both frictions as the axis. `head` holds the top-level keys (`name`, `seed`, `seeds`, ...),
/// `protocol` the body of `[protocol]`, `tail` any TOML after `[axes]` (`[record]`, `[relax]`,
/// `[[zip]]`).
pub fn small_sweep(head: &str, protocol: &str, tail: &str) -> String {
    format!(
        "{head}\n[scene]\nn_membranes = 9\nn_points = 16\nbox = 7.5\neps_l0 = 300.0\n[protocol]\n{protocol}\n[axes]\nfriction = [\"high\", \"zero\"]\n{tail}\n"
    )
}

/// A `softgrain run` of the sweep file `sweep` into `out` in a child process (`--quiet
/// --data-only`, `threads` workers), for tests that kill it.
pub fn spawn_run(
    sweep: &std::path::Path,
    out: &std::path::Path,
    threads: usize,
) -> std::process::Child {
    std::process::Command::new(env!("CARGO_BIN_EXE_softgrain"))
        .args([
            "run",
            sweep.to_str().unwrap(),
            "--out",
            out.to_str().unwrap(),
        ])
        .args(["--threads", &threads.to_string(), "--quiet", "--data-only"])
        .spawn()
        .unwrap()
}

/// Polls `cond` every 2 ms until it holds or `limit_s` seconds pass; returns whether it held.
pub fn wait_until(limit_s: u64, mut cond: impl FnMut() -> bool) -> bool {
    let t0 = std::time::Instant::now();
    while !cond() {
        if t0.elapsed().as_secs() > limit_s {
            return false;
        }
        std::thread::sleep(std::time::Duration::from_millis(2));
    }
    true
}

/// SIGKILL to a child, reaped.
pub fn kill(mut child: std::process::Child) {
    child.kill().unwrap();
    child.wait().unwrap();
}
