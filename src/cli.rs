//! The command line: `softgrain scene <file.toml> [--format table|jsonl]`.
//!
//! Thin by design: parse flags (clap), load and validate input ([`crate::spec`]), run
//! ([`crate::run_replica`]), print. Errors go up as `anyhow` with context and are printed by
//! `main` with `{:#}`.

use crate::protocol::{StepRecord, run_replica};
use crate::runner::{self, Progress, RunOptions, run_plan};
use crate::spec::Scenario;
use crate::sweep::Plan;
use anyhow::{Context, Result, bail};
use clap::{Parser, Subcommand, ValueEnum};
use serde_json::{Map, Value, json};
use std::io::Write;
use std::path::PathBuf;

/// softgrain: ensembles of 2D soft-grain packings (Åström & Karttunen, PRE 73, 062301).
#[derive(Debug, Parser)]
#[command(name = "softgrain", version, about)]
pub struct Cli {
    /// What to do.
    #[command(subcommand)]
    pub command: Command,
}

/// Subcommands.
#[derive(Debug, Subcommand)]
pub enum Command {
    /// Expand a sweep and show its replicas, axes and estimated cost (no simulation).
    Plan {
        /// Sweep file (default: the built-in demo sweep, sweeps/demo.toml).
        sweep: Option<PathBuf>,
        /// List every replica.
        #[arg(long)]
        list: bool,
    },
    /// Run a sweep into a Parquet dataset (resumes: replicas already written are skipped).
    Run {
        /// Sweep file (default: the built-in demo sweep, sweeps/demo.toml).
        sweep: Option<PathBuf>,
        /// Dataset directory (default: results/<sweep name>).
        #[arg(long)]
        out: Option<PathBuf>,
        /// Worker threads (default: one per core).
        #[arg(long, default_value_t = 0)]
        threads: usize,
        /// Run shard I of N (0-based): replicas whose plan index is I mod N. Defaults to
        /// SLURM_ARRAY_TASK_ID / SLURM_ARRAY_TASK_COUNT when those are set.
        #[arg(long, value_name = "I/N")]
        shard: Option<String>,
        /// Redo replicas that are already written.
        #[arg(long)]
        force: bool,
        /// Log lines instead of a progress bar, every this many seconds.
        #[arg(long, value_name = "SECONDS")]
        log_every: Option<f64>,
        /// No progress output.
        #[arg(long)]
        quiet: bool,
        /// Test hook: exit abruptly after writing this many replicas (simulates a kill).
        #[arg(long, hide = true)]
        stop_after: Option<usize>,
    },
    /// Aggregate a dataset: force histograms, tail fits, area distributions, curves, bulk moduli
    /// into <DIR>/agg/*.parquet (reads files only, never simulates).
    Aggregate {
        /// Dataset directory (as written by `run`).
        dir: PathBuf,
        /// Tail-fit settings.
        #[command(flatten)]
        fit: FitArgs,
        /// Equal-width P*l0 bins per grid point.
        #[arg(long, default_value_t = 4)]
        p_bins: usize,
        /// Width of the Z bins.
        #[arg(long, default_value_t = 0.5)]
        z_bin_width: f64,
    },
    /// Tail fits (exp, halfnorm, truncnorm, cexp) of any numeric column of any Parquet file.
    Fit {
        /// A Parquet file.
        file: PathBuf,
        /// The column to fit.
        #[arg(long)]
        column: String,
        /// Column of cluster ids (e.g. replica_id) for the cluster bootstrap; default: each
        /// sample is its own cluster.
        #[arg(long)]
        cluster: Option<String>,
        /// Divide the column by its mean first (the f / <f> convention).
        #[arg(long)]
        normalize: bool,
        /// Tail-fit settings.
        #[command(flatten)]
        fit: FitArgs,
        /// Write the long-format table here (Parquet).
        #[arg(long)]
        out: Option<PathBuf>,
    },
    /// Draw a packing with its force-chain network (SVG and PNG) from the snapshots table.
    Render {
        /// Dataset directory.
        dir: PathBuf,
        /// Replica id (or a unique prefix); default: the first replica with snapshots.
        #[arg(long)]
        replica: Option<String>,
        /// Record index to draw.
        #[arg(long, conflicts_with = "p_l0")]
        step: Option<u32>,
        /// Draw the record nearest this pressure (default: the last inflation record).
        #[arg(long)]
        p_l0: Option<f64>,
        /// What shades the membranes.
        #[arg(long, value_enum, default_value_t = crate::plot::render::Shade::Area)]
        color: crate::plot::render::Shade,
        /// Output file stem (default: <DIR>/plots/packing-<replica>-<step>).
        #[arg(long)]
        out: Option<PathBuf>,
    },
    /// An animated GIF of a replica's inflation, one frame per recorded pressure.
    Movie {
        /// Dataset directory.
        dir: PathBuf,
        /// Replica id (or a unique prefix); default: the first replica with snapshots.
        #[arg(long)]
        replica: Option<String>,
        /// What shades the membranes.
        #[arg(long, value_enum, default_value_t = crate::plot::render::Shade::Area)]
        color: crate::plot::render::Shade,
        /// Milliseconds per frame.
        #[arg(long, default_value_t = 250)]
        delay: u32,
        /// Output file (default: <DIR>/plots/inflation-<replica>.gif).
        #[arg(long)]
        out: Option<PathBuf>,
    },
    /// The standard plots of an aggregated dataset into <DIR>/plots/ (SVG and PNG).
    Plot {
        /// Dataset directory (after `softgrain aggregate`).
        dir: PathBuf,
    },
    /// Speed against error: vary every numerical knob on a reference scene, measure the error of
    /// each observable against a tightly converged reference, and its cost.
    Accuracy {
        /// Reference scene file (default: 16 membranes, n = 32, E = 300, friction high, P*l0 0..30).
        #[arg(long)]
        scene: Option<PathBuf>,
        /// Output directory (accuracy.parquet and the error-against-cost plot).
        #[arg(long, default_value = "results/accuracy")]
        out: PathBuf,
        /// Seeds (placements) per variant.
        #[arg(long, default_value_t = 3)]
        seeds: u64,
        /// Fewer values per knob.
        #[arg(long)]
        quick: bool,
    },
    /// Done, failed and pending replicas of a dataset.
    Status {
        /// Dataset directory (as written by `run`).
        dir: PathBuf,
    },
    /// Run one replica of a scene file and print one record per recorded pressure.
    Scene {
        /// Scene file (TOML with [scene], [protocol], [relax]).
        file: PathBuf,
        /// Output format.
        #[arg(long, value_enum, default_value_t = Format::Table)]
        format: Format,
    },
}

/// Tail-fit settings shared by `aggregate` and `fit`.
#[derive(Debug, Clone, clap::Args)]
pub struct FitArgs {
    /// Cuts f_min of the tail (in units of the force scale), repeatable.
    #[arg(long = "f-min", num_args = 1.., default_values_t = [0.5, 1.0, 1.5, 2.0])]
    pub f_min: Vec<f64>,
    /// Do not add the KS-minimising cut.
    #[arg(long)]
    pub no_ks_cut: bool,
    /// Minimum tail sample for a fit.
    #[arg(long, default_value_t = 50)]
    pub min_tail: usize,
    /// Parametric-bootstrap draws for the KS p-value.
    #[arg(long, default_value_t = 100)]
    pub n_boot: usize,
    /// Cluster-bootstrap resamples (replicas) for intervals.
    #[arg(long, default_value_t = 100)]
    pub n_cluster_boot: usize,
    /// Seed of the bootstrap draws.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
}

impl FitArgs {
    fn spec(&self) -> crate::aggregate::fit::FitSpec {
        crate::aggregate::fit::FitSpec {
            cuts: self.f_min.clone(),
            ks_min_cut: !self.no_ks_cut,
            min_tail: self.min_tail,
            n_boot: self.n_boot,
            n_cluster_boot: self.n_cluster_boot,
            seed: self.seed,
        }
    }
}

/// Record format of `scene`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
pub enum Format {
    /// Aligned columns for reading.
    Table,
    /// One JSON object per line.
    Jsonl,
}

/// The flat record of one step (the names of the steps table's columns).
pub fn record_json(rec: &StepRecord) -> Value {
    let o = &rec.obs;
    let mut m = Map::new();
    let mut put = |k: &str, v: Value| {
        m.insert(k.to_string(), v);
    };
    put("step", json!(rec.step));
    put("stage", json!(rec.stage.to_string()));
    put("p_l0", json!(rec.p_l0));
    put("box", json!(rec.box_size));
    put("f_wall", json!(o.f_wall));
    put("f_wall_left", json!(o.f_wall_left));
    put("f_wall_right", json!(o.f_wall_right));
    put("f_wall_bottom", json!(o.f_wall_bottom));
    put("f_wall_top", json!(o.f_wall_top));
    put("p_wall", json!(o.p_wall));
    put("f_inflation_net_x", json!(o.f_inflation_net_x));
    put("f_inflation_net_y", json!(o.f_inflation_net_y));
    put("area_fraction", json!(o.area_fraction));
    put("porosity", json!(o.porosity));
    put("area_mean", json!(o.area_mean));
    put("z", json!(o.z));
    put("z_wall", json!(o.z_wall));
    put("n_contacts", json!(o.n_contacts));
    put("f_contact_mean", json!(o.f_contact_mean));
    put("residual", json!(o.residual));
    put("relax_steps", json!(rec.relax_steps));
    put("stop", json!(rec.stop.name()));
    put("energy", o.energy.map(|e| json!(e)).unwrap_or(Value::Null));
    put("energy_elastic", json!(o.energy_elastic));
    put("stretch_max", json!(o.stretch_max));
    Value::Object(m)
}

fn table_header() -> String {
    format!(
        "{:>5} {:>8} {:>9} {:>12} {:>10} {:>7} {:>11} {:>10} {:>9} {:>10}",
        "step",
        "stage",
        "p_l0",
        "f_wall",
        "porosity",
        "z",
        "f_contact",
        "residual",
        "steps",
        "stop"
    )
}

fn table_row(r: &StepRecord) -> String {
    let o = &r.obs;
    format!(
        "{:>5} {:>8} {:>9.3} {:>12.5e} {:>10.6} {:>7.3} {:>11.5e} {:>10.3e} {:>9} {:>10}",
        r.step,
        r.stage.to_string(),
        r.p_l0,
        o.f_wall,
        o.porosity,
        o.z,
        o.f_contact_mean,
        o.residual,
        r.relax_steps,
        r.stop.name()
    )
}

/// Runs the parsed command line.
pub fn run(cli: Cli) -> Result<()> {
    match cli.command {
        Command::Scene { file, format } => scene(&file, format),
        Command::Plan { sweep, list } => plan_cmd(sweep.as_deref(), list),
        Command::Run {
            sweep,
            out,
            threads,
            shard,
            force,
            log_every,
            quiet,
            stop_after,
        } => run_cmd(
            sweep.as_deref(),
            out,
            threads,
            shard,
            force,
            log_every,
            quiet,
            stop_after,
        ),
        Command::Status { dir } => status_cmd(&dir),
        Command::Render {
            dir,
            replica,
            step,
            p_l0,
            color,
            out,
        } => {
            let (id, label, frames) = crate::plot::render::load_frames(&dir, replica.as_deref())?;
            let f = crate::plot::render::pick(&frames, step, p_l0)?;
            let base =
                out.unwrap_or_else(|| dir.join("plots").join(format!("packing-{id}-{}", f.step)));
            if let Some(d) = base.parent() {
                std::fs::create_dir_all(d).with_context(|| format!("creating {}", d.display()))?;
            }
            for p in crate::plot::render::render(f, &label, color, &base)? {
                println!("{}", p.display());
            }
            Ok(())
        }
        Command::Movie {
            dir,
            replica,
            color,
            delay,
            out,
        } => {
            let (id, label, frames) = crate::plot::render::load_frames(&dir, replica.as_deref())?;
            let path = out.unwrap_or_else(|| dir.join("plots").join(format!("inflation-{id}.gif")));
            if let Some(d) = path.parent() {
                std::fs::create_dir_all(d).with_context(|| format!("creating {}", d.display()))?;
            }
            println!(
                "{}",
                crate::plot::render::movie(&frames, &label, color, &path, delay)?.display()
            );
            Ok(())
        }
        Command::Accuracy {
            scene,
            out,
            seeds,
            quick,
        } => accuracy_cmd(scene.as_deref(), &out, seeds, quick),
        Command::Plot { dir } => {
            for p in crate::plot::charts::plot_dataset(&dir)? {
                println!("{}", p.display());
            }
            Ok(())
        }
        Command::Aggregate {
            dir,
            fit,
            p_bins,
            z_bin_width,
        } => aggregate_cmd(&dir, &fit, p_bins, z_bin_width),
        Command::Fit {
            file,
            column,
            cluster,
            normalize,
            fit,
            out,
        } => fit_cmd(
            &file,
            &column,
            cluster.as_deref(),
            normalize,
            &fit,
            out.as_deref(),
        ),
    }
}

fn load_plan(sweep: Option<&std::path::Path>) -> Result<Plan> {
    Ok(match sweep {
        Some(p) => Plan::from_file(p)?,
        None => Plan::demo(),
    })
}

fn plan_cmd(sweep: Option<&std::path::Path>, list: bool) -> Result<()> {
    let plan = load_plan(sweep)?;
    println!("sweep '{}': {}", plan.name, plan.description);
    println!("plan hash {}, master seed {}", plan.hash, plan.master_seed);
    for a in &plan.axes {
        let vals: Vec<String> = a.values.iter().map(|r| r.join("/")).collect();
        println!(
            "  axis {} ({} values): {}",
            a.keys.join(" + "),
            a.len,
            vals.join(", ")
        );
    }
    let pts: u64 = plan.replicas.iter().map(|j| j.scene.n_total() as u64).sum();
    println!(
        "{} grid points x {} seeds = {} replicas, {} points in all",
        plan.n_points,
        plan.seeds_per_point,
        plan.replicas.len(),
        pts
    );
    let cost = plan.estimated_point_steps();
    println!(
        "estimated cost: {:.2e} point-steps (~{} on one core at 5e7 point-steps/s; a rough estimate, {:.0e} steps per relaxation)",
        cost,
        human_secs(cost / 5e7),
        crate::sweep::plan::STEPS_PER_RELAXATION
    );
    println!(
        "records: steps, replicas{}{}{}",
        if plan.record.membranes {
            ", membranes"
        } else {
            ""
        },
        if plan.record.contacts {
            ", contacts"
        } else {
            ""
        },
        if plan.record.snapshots_every > 0 {
            format!(
                ", snapshots every {} records for {} replicas",
                plan.record.snapshots_every,
                plan.replicas.iter().filter(|j| j.snapshots).count()
            )
        } else {
            String::new()
        }
    );
    for w in &plan.warnings {
        println!("warning: {w}");
    }
    if list {
        for j in &plan.replicas {
            let axes: Vec<String> = j
                .axis_values
                .iter()
                .map(|(k, v)| format!("{k}={v}"))
                .collect();
            println!(
                "  {:>5} {} seed {:>20} {}",
                j.index,
                j.id,
                j.scene.seed,
                axes.join(" ")
            );
        }
    }
    Ok(())
}

fn human_secs(s: f64) -> String {
    if s < 120.0 {
        format!("{s:.0} s")
    } else if s < 7200.0 {
        format!("{:.1} min", s / 60.0)
    } else {
        format!("{:.1} h", s / 3600.0)
    }
}

fn parse_shard(s: &str) -> Result<(usize, usize)> {
    let (a, b) = s
        .split_once('/')
        .with_context(|| format!("--shard '{s}': expected I/N, e.g. 0/4"))?;
    let i: usize = a
        .trim()
        .parse()
        .with_context(|| format!("--shard '{s}': I must be a non-negative integer"))?;
    let n: usize = b
        .trim()
        .parse()
        .with_context(|| format!("--shard '{s}': N must be a positive integer"))?;
    if n == 0 || i >= n {
        bail!("--shard '{s}': need 0 <= I < N");
    }
    Ok((i, n))
}

#[allow(clippy::too_many_arguments)]
fn run_cmd(
    sweep: Option<&std::path::Path>,
    out: Option<PathBuf>,
    threads: usize,
    shard: Option<String>,
    force: bool,
    log_every: Option<f64>,
    quiet: bool,
    stop_after: Option<usize>,
) -> Result<()> {
    let plan = load_plan(sweep)?;
    let out = out.unwrap_or_else(|| PathBuf::from("results").join(&plan.name));
    let shard = match shard {
        Some(s) => Some(parse_shard(&s)?),
        None => match (
            std::env::var("SLURM_ARRAY_TASK_ID"),
            std::env::var("SLURM_ARRAY_TASK_COUNT"),
        ) {
            (Ok(i), Ok(n)) => Some(
                parse_shard(&format!("{i}/{n}"))
                    .context("from SLURM_ARRAY_TASK_ID / SLURM_ARRAY_TASK_COUNT")?,
            ),
            _ => None,
        },
    };
    for w in &plan.warnings {
        eprintln!("warning: {w}");
    }
    let mut opts = RunOptions::new(&out);
    opts.threads = threads;
    opts.shard = shard;
    opts.force = force;
    opts.stop_after = stop_after;
    if quiet {
        opts.progress = Progress::Quiet;
    } else if let Some(s) = log_every {
        if !(s.is_finite() && s > 0.0) {
            bail!("--log-every must be a positive number of seconds, got {s}");
        }
        opts.progress = Progress::Log;
        opts.log_interval = std::time::Duration::from_secs_f64(s);
    }
    let r = run_plan(&plan, &opts)?;
    eprintln!(
        "[softgrain] {}: {} done, {} failed, {} skipped (already written) of {} in this shard; {:.1} s wall, {:.2e} point-steps ({:.2e}/s); parquet {:.1}% of replica time{}",
        out.display(),
        r.done,
        r.failed,
        r.skipped,
        r.selected,
        r.wall_s,
        r.point_steps as f64,
        r.point_steps as f64 / r.wall_s.max(1e-9),
        100.0 * r.write_s / (r.sim_s + r.write_s).max(1e-12),
        if r.orphans > 0 {
            format!(
                "; {} part files of replicas not in this plan (older sweeps) remain in the dataset",
                r.orphans
            )
        } else {
            String::new()
        }
    );
    Ok(())
}

fn status_cmd(dir: &std::path::Path) -> Result<()> {
    let s = runner::status(dir)?;
    println!(
        "sweep '{}' in {}: {} planned, {} done, {} failed, {} pending",
        s.sweep,
        dir.display(),
        s.planned,
        s.done,
        s.failed,
        s.pending
    );
    for (id, stop) in &s.failures {
        println!("  failed {id}: {stop}");
    }
    if s.orphans > 0 {
        println!(
            "  {} part files belong to replicas not in the plan",
            s.orphans
        );
    }
    if s.temporaries > 0 {
        println!(
            "  {} temporary files of interrupted writes (ignored by readers; safe to delete)",
            s.temporaries
        );
    }
    Ok(())
}

fn scene(file: &std::path::Path, format: Format) -> Result<()> {
    let sc = Scenario::from_file(file)?;
    for w in sc.warnings() {
        eprintln!("warning: {w}");
    }
    let stdout = std::io::stdout();
    let mut out = stdout.lock();
    if format == Format::Table {
        writeln!(out, "{}", table_header())?;
    }
    let mut io_err: Option<std::io::Error> = None;
    let summary = run_replica(&sc.scene, &sc.protocol, &sc.relax, |rec, _| {
        let line = match format {
            Format::Table => table_row(rec),
            Format::Jsonl => record_json(rec).to_string(),
        };
        if io_err.is_none() {
            if let Err(e) = writeln!(out, "{line}").and_then(|_| out.flush()) {
                io_err = Some(e);
            }
        }
    })
    .with_context(|| format!("scene {}", file.display()))?;
    if let Some(e) = io_err {
        return Err(e).context("writing records");
    }
    eprintln!(
        "stop: {} | records: {} | unconverged: {} | integration steps: {} | point-steps: {}{}",
        summary.stop,
        summary.n_records,
        summary.n_unconverged,
        summary.total_steps,
        summary.point_steps,
        summary
            .bulk_modulus
            .map(|k| format!(" | bulk modulus K = {k:.6}"))
            .unwrap_or_default()
    );
    if summary.stop.is_fatal() {
        bail!(
            "scene {} failed at P*l0 = {}: {}",
            file.display(),
            summary
                .failed_at_p_l0
                .map(|p| p.to_string())
                .unwrap_or_else(|| "?".into()),
            summary.stop
        );
    }
    Ok(())
}

fn aggregate_cmd(
    dir: &std::path::Path,
    fit: &FitArgs,
    p_bins: usize,
    z_bin_width: f64,
) -> Result<()> {
    if p_bins == 0 || p_bins > 1000 {
        bail!("--p-bins must be in [1, 1000], got {p_bins}");
    }
    if !(z_bin_width.is_finite() && z_bin_width > 0.0) {
        bail!("--z-bin-width must be > 0, got {z_bin_width}");
    }
    fit.spec().check()?;
    let opts = crate::aggregate::AggregateOptions {
        fit: fit.spec(),
        p_bins,
        z_bin_width,
        ..Default::default()
    };
    let t = std::time::Instant::now();
    let r = crate::aggregate::aggregate(dir, &opts)
        .with_context(|| format!("aggregating {}", dir.display()))?;
    eprintln!(
        "[softgrain] aggregated {} replicas ({} skipped: failed or missing), {} contacts ({} zero-force dropped), {} unconverged records left out, in {:.1} s",
        r.replicas,
        r.skipped,
        r.contacts,
        r.zero_contacts,
        r.unconverged_records,
        t.elapsed().as_secs_f64()
    );
    for f in &r.files {
        println!("{}", f.display());
    }
    Ok(())
}

fn fit_cmd(
    file: &std::path::Path,
    column: &str,
    cluster: Option<&str>,
    normalize: bool,
    fit: &FitArgs,
    out: Option<&std::path::Path>,
) -> Result<()> {
    use crate::aggregate::columns::{f64s, strings};
    use rand::SeedableRng;
    let spec = fit.spec().check()?;
    let b = crate::io::read::read_table(file)?;
    let mut xs = f64s(&b, column, file)?;
    let cl_raw: Vec<String> = match cluster {
        Some(c) => match strings(&b, c, file) {
            Ok(v) => v,
            Err(_) => f64s(&b, c, file)?.iter().map(|x| x.to_string()).collect(),
        },
        None => (0..xs.len()).map(|i| i.to_string()).collect(),
    };
    let mut ids: std::collections::BTreeMap<&str, u32> = std::collections::BTreeMap::new();
    for c in &cl_raw {
        let k = ids.len() as u32;
        ids.entry(c.as_str()).or_insert(k);
    }
    let mut cl: Vec<u32> = cl_raw.iter().map(|c| ids[c.as_str()]).collect();
    let keep: Vec<bool> = xs.iter().map(|x| x.is_finite()).collect();
    let dropped = keep.iter().filter(|k| !**k).count();
    xs = xs
        .iter()
        .zip(&keep)
        .filter(|(_, k)| **k)
        .map(|(x, _)| *x)
        .collect();
    cl = cl
        .iter()
        .zip(&keep)
        .filter(|(_, k)| **k)
        .map(|(c, _)| *c)
        .collect();
    if normalize {
        let m = xs.iter().sum::<f64>() / xs.len().max(1) as f64;
        if !(m > 0.0) {
            bail!("--normalize: the mean of '{column}' is {m}, not positive");
        }
        for x in &mut xs {
            *x /= m;
        }
    }
    let mut rng = rand_pcg::Pcg64Mcg::seed_from_u64(fit.seed);
    let rows = spec.fit(&xs, &cl, &mut rng);
    println!(
        "{} samples of '{}' from {} ({} non-finite dropped), {} clusters",
        xs.len(),
        column,
        file.display(),
        dropped,
        ids.len()
    );
    println!(
        "{:>7} {:>7} {:>9} {:>6} {:>10} {:>10} {:>10} {:>10} {:>12} {:>8} {:>8} {:>9} {:>9} {:>13} {:>11}",
        "f_min",
        "rule",
        "model",
        "n",
        "p1",
        "p1_se",
        "p2",
        "p2_se",
        "loglik",
        "d_aic",
        "ks_d",
        "gof_p",
        "vs",
        "vuong_z/lr_p",
        "verdict"
    );
    let o = |x: Option<f64>| x.map(|v| format!("{v:.4}")).unwrap_or_else(|| "-".into());
    for r in &rows {
        let cmp = match (r.vuong_r_norm, r.nested_lr_p) {
            (Some(z), _) => format!(
                "z={z:.2} p={}",
                r.vuong_p.map(|p| format!("{p:.2e}")).unwrap_or_default()
            ),
            (None, Some(p)) => format!("lr p={p:.2e}"),
            _ => "-".into(),
        };
        println!(
            "{:>7.3} {:>7} {:>9} {:>6} {:>10} {:>10} {:>10} {:>10} {:>12} {:>8} {:>8} {:>9} {:>9} {:>13} {:>11}",
            r.f_min,
            r.f_min_rule,
            r.model,
            r.n_tail,
            o(r.p1),
            o(r.p1_se),
            o(r.p2),
            o(r.p2_se),
            o(r.loglik),
            o(r.d_aic),
            o(r.ks_d),
            o(r.gof_p),
            r.vs_model,
            cmp,
            if r.status == "ok" {
                r.verdict
            } else {
                r.status
            }
        );
    }
    if let Some(out) = out {
        let mut c = crate::io::tables::Cols::new();
        crate::aggregate::dataset::fit_cols(&mut c, &rows.iter().collect::<Vec<_>>());
        let batch = c.finish();
        let prov = serde_json::json!({ "engine": "softgrain", "engine_version": env!("CARGO_PKG_VERSION"), "fit_of": file.display().to_string(), "column": column, "normalize": normalize, "seed": fit.seed }).to_string();
        let bytes = crate::io::tables::encode(&batch, &prov, out)?;
        crate::io::write_atomic(out, &bytes)?;
        eprintln!("wrote {}", out.display());
    }
    Ok(())
}

fn accuracy_cmd(
    scene: Option<&std::path::Path>,
    out: &std::path::Path,
    seeds: u64,
    quick: bool,
) -> Result<()> {
    use crate::accuracy::{accuracy, default_scene, rows_batch};
    use crate::plot::figure::{Figure, Mark, Series};
    if !(1..=100).contains(&seeds) {
        bail!("--seeds must be in [1, 100], got {seeds}");
    }
    let (sc, proto, base) = match scene {
        Some(p) => {
            let s = Scenario::from_file(p)?;
            (s.scene, s.protocol, s.relax)
        }
        None => {
            let (s, p) = default_scene();
            (s, p, crate::relax::RelaxParams::default())
        }
    };
    crate::io::check_writable(out)?;
    let seed_list: Vec<u64> = (1..=seeds).collect();
    let t = std::time::Instant::now();
    let rows = accuracy(&sc, &proto, &base, &seed_list, quick);
    eprintln!(
        "[softgrain] accuracy: {} runs in {:.1} s",
        rows.len(),
        t.elapsed().as_secs_f64()
    );
    let path = out.join("accuracy.parquet");
    let prov = serde_json::json!({ "engine": "softgrain", "engine_version": env!("CARGO_PKG_VERSION"), "scene": sc, "protocol": proto, "relax": base, "seeds": seed_list }).to_string();
    crate::io::write_atomic(
        &path,
        &crate::io::tables::encode(&rows_batch(&rows), &prov, &path)?,
    )?;
    // mean over seeds per (knob, value)
    let mut keys: Vec<(&'static str, u64, String)> = rows
        .iter()
        .map(|r| (r.knob, r.value.to_bits(), r.label.clone()))
        .collect();
    keys.dedup();
    let mut seen = std::collections::BTreeSet::new();
    keys.retain(|k| seen.insert((k.0, k.1)));
    println!(
        "| knob | value | err F_w | err porosity | err Z | err area | err f_contact | KS P(f) | point-steps | wall s | stops |"
    );
    println!("|---|---|---|---|---|---|---|---|---|---|---|");
    let mut series: std::collections::BTreeMap<&str, Vec<(f64, f64)>> =
        std::collections::BTreeMap::new();
    for (knob, vbits, label) in &keys {
        let g: Vec<_> = rows
            .iter()
            .filter(|r| r.knob == *knob && r.value.to_bits() == *vbits)
            .collect();
        let m = |f: &dyn Fn(&crate::accuracy::AccuracyRow) -> f64| {
            g.iter().map(|r| f(r)).sum::<f64>() / g.len() as f64
        };
        let stops: Vec<String> = g
            .iter()
            .map(|r| r.stop.clone())
            .collect::<std::collections::BTreeSet<_>>()
            .into_iter()
            .collect();
        let (ef, cost) = (m(&|r| r.err_f_wall), m(&|r| r.point_steps as f64));
        println!(
            "| {knob} | {label} | {:.2e} | {:.2e} | {:.3} | {:.2e} | {:.2e} | {:.3} | {:.2e} | {:.2} | {} |",
            ef,
            m(&|r| r.err_porosity),
            m(&|r| r.err_z),
            m(&|r| r.err_area),
            m(&|r| r.err_f_contact),
            m(&|r| r.ks_pf),
            cost,
            m(&|r| r.wall_s),
            stops.join(",")
        );
        if ef > 0.0 && ef.is_finite() && cost > 0.0 {
            series.entry(knob).or_default().push((cost.log10(), ef));
        }
    }
    let fig = Figure {
        title: "Error of F_w against cost (mean over seeds)".into(),
        x_label: "log10(point-steps)".into(),
        y_label: "relative error of F_w".into(),
        log_y: true,
        series: series
            .into_iter()
            .enumerate()
            .map(|(i, (k, mut xy))| {
                xy.sort_by(|a, b| a.0.total_cmp(&b.0));
                Series {
                    label: k.to_string(),
                    xy,
                    err: None,
                    mark: Mark::Points,
                    color: i,
                }
            })
            .collect(),
    };
    for p in fig.save(&out.join("accuracy"), (900, 640))? {
        eprintln!("wrote {}", p.display());
    }
    eprintln!("wrote {}", path.display());
    Ok(())
}
