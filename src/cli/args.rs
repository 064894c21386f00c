//! The raw command line: one argument struct per subcommand (clap). Conversion into validated
//! library options happens in [`super::commands`].

use clap::{Args, Parser, Subcommand, ValueEnum};
use std::fmt::Display;
use std::path::PathBuf;
use std::str::FromStr;

/// A parser of a finite number in `[lo, hi]`, checked like a scene key: the message names the
/// range, and NaN as NaN.
fn real_in(lo: f64, hi: f64) -> impl Fn(&str) -> Result<f64, String> + Clone + Send + Sync {
    move |s| {
        let x: f64 = s
            .trim()
            .parse()
            .map_err(|_| format!("must be a number, got '{s}'"))?;
        if x.is_finite() && x >= lo && x <= hi {
            Ok(x)
        } else {
            Err(format!(
                "must be a finite number in [{lo:e}, {hi:e}], got {}",
                crate::params::registry::fmt_real(x)
            ))
        }
    }
}

/// A parser of an integer in `[lo, hi]`.
fn int_in<T>(lo: T, hi: T) -> impl Fn(&str) -> Result<T, String> + Clone + Send + Sync
where
    T: FromStr + PartialOrd + Display + Copy + Send + Sync + 'static,
{
    move |s| match s.trim().parse::<T>() {
        Ok(x) if x >= lo && x <= hi => Ok(x),
        _ => Err(format!("must be an integer in [{lo}, {hi}], got '{s}'")),
    }
}

/// The version with the build's commit.
const VERSION: &str = concat!(
    env!("CARGO_PKG_VERSION"),
    " (commit ",
    env!("SOFTGRAIN_GIT_COMMIT"),
    ")"
);

/// softgrain: ensembles of 2D soft-grain packings (Åström & Karttunen, PRE 73, 062301).
#[derive(Debug, Parser)]
#[command(name = "softgrain", version = VERSION, about)]
pub struct Cli {
    /// What to do.
    #[command(subcommand)]
    pub command: Command,
}

/// Subcommands.
#[derive(Debug, Subcommand)]
pub enum Command {
    /// Expand a sweep and show its replicas, axes and estimated cost (no simulation).
    Plan(PlanArgs),
    /// Run a sweep into a Parquet dataset (resumes: replicas already written are skipped), then
    /// make its results: aggregate tables, plots and report.html (`--data-only`: the data
    /// alone). Exit code 0: every selected replica done; 10: some failed (the rest is written).
    Run(RunArgs),
    /// The results of a dataset: aggregate tables (agg/), the standard plots (plots/) and
    /// report.html, remade only when the data changed (what `run` ends with).
    Results(ResultsArgs),
    /// Done, failed, pending and damaged replicas of a dataset (verifies every file). Exit
    /// code 0: complete; 10: failed replicas; 11: pending ones; 12: damaged ones.
    Status(StatusArgs),
    /// Write (and with --submit, submit) the Slurm batch scripts of a sweep: a job array of
    /// shards, then a final job that checks, merges and aggregates the dataset.
    Slurm(SlurmArgs),
    /// Compact a dataset no writer is running on: finish interrupted commits, compact every
    /// staged replica, and with --merge rewrite all files into as few as possible (one per table
    /// for most sweeps; run it after the shards of a cluster run).
    Compact(CompactArgs),
    /// Aggregate a dataset: force histograms, tail fits, area distributions, curves, bulk moduli
    /// into <DIR>/agg/*.parquet (reads files only, never simulates).
    Aggregate(AggregateArgs),
    /// Tail fits (exp, halfnorm, truncnorm, cexp) of a numeric column of Parquet files,
    /// directories, glob patterns or a dataset's table, filtered (--where) and grouped (--by).
    Fit(FitFileArgs),
    /// Draw a packing with its force-chain network (SVG and PNG) from the snapshots table.
    Render(RenderArgs),
    /// An animated GIF of a replica's inflation, one frame per recorded pressure.
    Movie(MovieArgs),
    /// The standard plots of an aggregated dataset into <DIR>/plots/ (SVG and PNG).
    Plot(PlotArgs),
    /// One self-contained HTML page of a dataset (<DIR>/report.html): status and failures,
    /// provenance, packings, curves, force distributions with their fits, the verdict table,
    /// the data dictionary (reads files only, never simulates; byte-identical for a dataset)
    Report(ReportArgs),
    /// Speed against error: vary every numerical knob on a reference scene, measure the error of
    /// each observable against a tightly converged reference, and its cost.
    Accuracy(AccuracyArgs),
    /// Run one replica of a scene file and print one record per recorded pressure.
    Scene(SceneArgs),
    /// Every input key (scene, protocol, relax, record) with its allowed values, default, unit
    /// and meaning, as a Markdown table.
    Keys,
    /// Every table and its columns with type, unit and meaning, as Markdown; with a dataset
    /// directory, that dataset's provenance first.
    Schema(SchemaArgs),
    /// Shell completions (bash, zsh, fish, elvish, powershell) on stdout.
    Completions(CompletionsArgs),
}

/// `softgrain schema`.
#[derive(Debug, Args)]
pub struct SchemaArgs {
    /// A dataset directory (its `_schema.json` provenance is printed too).
    pub dir: Option<PathBuf>,
}

/// `softgrain plan`.
#[derive(Debug, Args)]
pub struct PlanArgs {
    /// Sweep file (default: the built-in demo sweep, sweeps/demo.toml).
    pub sweep: Option<PathBuf>,
    /// List every replica.
    #[arg(long)]
    pub list: bool,
}

/// `softgrain run`.
#[derive(Debug, Args)]
pub struct RunArgs {
    /// Sweep file (default: the built-in demo sweep, sweeps/demo.toml).
    pub sweep: Option<PathBuf>,
    /// Dataset directory (default: results/<sweep name>).
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Worker threads (0: one per core; default: SLURM_CPUS_PER_TASK when set, else one per
    /// core).
    #[arg(long, value_parser = int_in(0usize, 1024))]
    pub threads: Option<usize>,
    /// Run shard I of N (0-based): replicas whose plan index is I mod N. Inside a Slurm array
    /// the default is the task's position in the array of SLURM_ARRAY_TASK_COUNT tasks (an
    /// array with gaps is refused).
    #[arg(long, value_name = "I/N")]
    pub shard: Option<String>,
    /// The number of shards the sweep was split into (written by `softgrain slurm`): a Slurm
    /// array of another size is refused instead of skipping shards.
    #[arg(long, value_name = "N", value_parser = int_in(1usize, 100_000))]
    pub array_shards: Option<usize>,
    /// Redo replicas that are already written.
    #[arg(long)]
    pub force: bool,
    /// Run again the replicas written with status failed (a failure is an outcome of the
    /// replica's parameters and seed: the same build fails the same way).
    #[arg(long)]
    pub retry_failed: bool,
    /// Write the data only: no aggregate tables, plots or report at the end (a shard of a
    /// sweep implies it; `softgrain results DIR` makes them later).
    #[arg(long)]
    pub data_only: bool,
    /// Progress display.
    #[command(flatten)]
    pub progress: ProgressArgs,
    /// Test hook: exit abruptly (code 3) after writing this many replicas, like a killed run.
    #[arg(long, hide = true)]
    pub stop_after: Option<usize>,
}

/// `softgrain status`.
#[derive(Debug, Args)]
pub struct StatusArgs {
    /// Dataset directory (as written by `run`).
    pub dir: PathBuf,
    /// Check file presence and sizes only, not every checksum (which reads every file).
    #[arg(long)]
    pub quick: bool,
    /// One JSON object on stdout (counts, and the ids of pending, failed and damaged replicas).
    #[arg(long)]
    pub json: bool,
}

/// `softgrain slurm`.
#[derive(Debug, Args)]
pub struct SlurmArgs {
    /// Sweep file (default: the built-in demo sweep, sweeps/demo.toml).
    pub sweep: Option<PathBuf>,
    /// Dataset directory, on a filesystem every node sees (default: results/<sweep name>).
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Shards: tasks of the job array.
    #[arg(long, default_value_t = 4, value_parser = int_in(1usize, 100_000))]
    pub shards: usize,
    /// CPUs per array task (each task runs that many replicas at once).
    #[arg(long, default_value_t = 1, value_parser = int_in(1usize, 1024))]
    pub cpus_per_task: usize,
    /// Time limit per task in Slurm's format (e.g. 12:00:00; default: the partition's).
    #[arg(long)]
    pub time: Option<String>,
    /// Memory per array task (e.g. 4G; default: the partition's).
    #[arg(long)]
    pub mem: Option<String>,
    /// Partition (default: the cluster's).
    #[arg(long)]
    pub partition: Option<String>,
    /// Account (default: the user's).
    #[arg(long)]
    pub account: Option<String>,
    /// The final job makes the results of whatever finished instead of failing on pending or
    /// damaged replicas.
    #[arg(long)]
    pub allow_partial: bool,
    /// The softgrain binary the jobs run, on a path every node sees (default: this one).
    #[arg(long)]
    pub bin: Option<PathBuf>,
    /// Also submit: sbatch the array, then the final job after every task.
    #[arg(long)]
    pub submit: bool,
}

/// `softgrain completions`.
#[derive(Debug, Args)]
pub struct CompletionsArgs {
    /// The shell.
    #[arg(value_enum)]
    pub shell: clap_complete::Shell,
}

/// `softgrain compact`.
#[derive(Debug, Args)]
pub struct CompactArgs {
    /// Dataset directory.
    pub dir: PathBuf,
    /// Merge every compacted file set into as few as possible.
    #[arg(long)]
    pub merge: bool,
}

/// Progress display of the long commands (`run`, `aggregate`, `fit`, `accuracy`).
#[derive(Debug, Clone, Args)]
pub struct ProgressArgs {
    /// Log lines instead of a progress bar, every this many seconds.
    #[arg(long, value_name = "SECONDS", value_parser = real_in(0.01, 1e6))]
    pub log_every: Option<f64>,
    /// No progress output.
    #[arg(long)]
    pub quiet: bool,
}

impl ProgressArgs {
    /// The display and the interval of its log lines (a bar on a terminal, else log lines
    /// every 30 s, unless told otherwise).
    pub fn mode(&self) -> (crate::runner::Progress, std::time::Duration) {
        use crate::runner::Progress;
        let mode = if self.quiet {
            Progress::Quiet
        } else if self.log_every.is_some() {
            Progress::Log
        } else {
            Progress::Auto
        };
        (
            mode,
            std::time::Duration::from_secs_f64(self.log_every.unwrap_or(30.0)),
        )
    }
}

/// Tail-fit settings shared by `aggregate` and `fit`.
#[derive(Debug, Clone, Args)]
pub struct FitArgs {
    /// Cuts f_min of the tail (in units of the force scale), repeatable.
    #[arg(long = "f-min", num_args = 1.., default_values_t = [0.5, 1.0, 1.5, 2.0], value_parser = real_in(0.0, 1e6))]
    pub f_min: Vec<f64>,
    /// Do not add the KS-minimising cut.
    #[arg(long)]
    pub no_ks_cut: bool,
    /// Minimum tail sample for a fit.
    #[arg(long, default_value_t = 50, value_parser = int_in(5usize, 100_000_000))]
    pub min_tail: usize,
    /// Most parametric-bootstrap draws for the KS p-value.
    #[arg(long, default_value_t = 100, value_parser = int_in(0usize, 100_000))]
    pub n_boot: usize,
    /// Stop the parametric bootstrap at this many draws at or above the observed KS distance
    /// (Besag-Clifford sequential p-value; 0: always --n-boot draws).
    #[arg(long, default_value_t = 10, value_parser = int_in(0usize, 100_000))]
    pub boot_exceed: usize,
    /// Cluster-bootstrap resamples (replicas) for intervals.
    #[arg(long, default_value_t = 100, value_parser = int_in(0usize, 100_000))]
    pub n_cluster_boot: usize,
    /// Seed of the bootstrap draws.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
}

/// `softgrain results`.
#[derive(Debug, Args)]
pub struct ResultsArgs {
    /// Dataset directory (as written by `run`).
    pub dir: PathBuf,
    /// Make them while a writer runs, from the replicas committed so far.
    #[arg(long)]
    pub allow_partial: bool,
    /// Leave damaged replicas out (and count them) instead of refusing.
    #[arg(long)]
    pub skip_damaged: bool,
    /// Make them again even when nothing changed.
    #[arg(long)]
    pub force: bool,
    /// Progress display.
    #[command(flatten)]
    pub progress: ProgressArgs,
}

/// `softgrain aggregate`.
#[derive(Debug, Args)]
pub struct AggregateArgs {
    /// Dataset directory (as written by `run`).
    pub dir: PathBuf,
    /// Write the aggregate tables into this directory instead of <DIR>/agg/ (for a dataset
    /// that is read-only or shared); it is replaced as a whole.
    #[arg(long, value_name = "AGG_DIR")]
    pub out: Option<PathBuf>,
    /// Tail-fit settings.
    #[command(flatten)]
    pub fit: FitArgs,
    /// Equal-width P*l0 bins per grid point.
    #[arg(long, default_value_t = 4, value_parser = int_in(1usize, 1000))]
    pub p_bins: usize,
    /// Width of the Z bins.
    #[arg(long, default_value_t = 0.5, value_parser = real_in(1e-3, 1e3))]
    pub z_bin_width: f64,
    /// Leave damaged replicas out (and count them) instead of refusing.
    #[arg(long)]
    pub skip_damaged: bool,
    /// Aggregate while a writer runs: the replicas committed so far (refused by default).
    #[arg(long)]
    pub allow_partial: bool,
    /// Average bulk and shear moduli flagged rearranged or nonlinear too (left out by default).
    #[arg(long)]
    pub include_flagged_k: bool,
    /// Use inflation records that ran out of relax.max_steps too (left out and counted by
    /// default; records of mode finite, stop budget, are always used).
    #[arg(long)]
    pub include_unconverged: bool,
    /// Fractions of the final wall force for agg/onset, e.g. 0.01,0.1 (default: the sweep's
    /// record.onset).
    #[arg(long, value_delimiter = ',', value_name = "F,F,...")]
    pub onset: Option<Vec<f64>>,
    /// Progress display.
    #[command(flatten)]
    pub progress: ProgressArgs,
}

/// `softgrain fit`.
#[derive(Debug, Args)]
pub struct FitFileArgs {
    /// Parquet files, directories of them, glob patterns ('runs/*/agg/tail_fits.parquet'), or a
    /// dataset's table directory (DIR/data/contacts: its finished replicas, checked).
    #[arg(required = true, value_name = "SOURCE")]
    pub sources: Vec<PathBuf>,
    /// The column to fit.
    #[arg(long)]
    pub column: String,
    /// Keep rows meeting a condition, repeatable: COLUMN OP VALUE with OP one of = != < <= > >=
    /// (numbers compare as numbers, = and != to 12 significant digits; text columns take = and
    /// != only).
    #[arg(long = "where", value_name = "CONDITION")]
    pub filters: Vec<crate::aggregate::query::Filter>,
    /// Fit each combination of these columns' values separately (comma-separated).
    #[arg(long, value_delimiter = ',', value_name = "COLUMNS")]
    pub by: Vec<String>,
    /// Column of cluster ids for the cluster bootstrap; `none`: each sample its own cluster.
    /// Default: replica_id where the data have it, else none.
    #[arg(long)]
    pub cluster: Option<String>,
    /// Divide each group's samples by the group's mean first (the f / <f> convention).
    #[arg(long)]
    pub normalize: bool,
    /// Leave damaged replicas of a dataset out (and count them) instead of refusing.
    #[arg(long)]
    pub skip_damaged: bool,
    /// Tail-fit settings.
    #[command(flatten)]
    pub fit: FitArgs,
    /// Write the long-format table here (Parquet): the --by columns, then the tail_fits columns.
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Progress display.
    #[command(flatten)]
    pub progress: ProgressArgs,
}

/// The size, resolution and formats of figures.
#[derive(Debug, Args)]
pub struct FigureArgs {
    /// Size in CSS pixels (1/96 inch), WIDTHxHEIGHT (default: each figure's own).
    #[arg(long, value_parser = parse_size)]
    pub size: Option<(u32, u32)>,
    /// PNG resolution: pixels per inch (the PNG has size * dpi / 96 pixels).
    #[arg(long, default_value_t = 96, value_parser = int_in(24u32, 1200))]
    pub dpi: u32,
    /// Formats to write, comma-separated: svg, png, pdf (pdf in builds with the `pdf`
    /// feature: `cargo install --path . --features pdf`).
    #[arg(long, value_delimiter = ',', value_parser = parse_format, default_values_t = [FigureFormat::Svg, FigureFormat::Png])]
    pub format: Vec<FigureFormat>,
}

/// A figure file format.
#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
pub enum FigureFormat {
    /// Scalable vector graphics.
    Svg,
    /// Bitmap at `--dpi`.
    Png,
    /// Vector PDF (text in the embedded font).
    Pdf,
}

impl std::fmt::Display for FigureFormat {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            FigureFormat::Svg => "svg",
            FigureFormat::Png => "png",
            FigureFormat::Pdf => "pdf",
        })
    }
}

impl FigureArgs {
    /// The output settings, with `default` as the size when `--size` is not given.
    pub fn output(&self, default: (u32, u32)) -> crate::plot::figure::Output {
        crate::plot::figure::Output {
            size: self.size.unwrap_or(default),
            dpi: self.dpi,
            svg: self.format.contains(&FigureFormat::Svg),
            png: self.format.contains(&FigureFormat::Png),
            pdf: self.format.contains(&FigureFormat::Pdf),
            only: None,
            size_given: self.size.is_some(),
        }
    }
}

/// A figure format; `pdf` only where this build can write it.
fn parse_format(s: &str) -> Result<FigureFormat, String> {
    let f = <FigureFormat as ValueEnum>::from_str(s, true)
        .map_err(|_| format!("must be one of svg, png, pdf, got '{s}'"))?;
    if f == FigureFormat::Pdf && !crate::plot::figure::PDF {
        return Err(
            "pdf: this build writes no PDF (it is an optional part: `cargo install --path . --features pdf` adds it; svg and png need nothing)".into(),
        );
    }
    Ok(f)
}

fn parse_size(s: &str) -> Result<(u32, u32), String> {
    let bad = || format!("must be WIDTHxHEIGHT in pixels, each in [100, 10000], got '{s}'");
    let (a, b) = s.split_once(['x', 'X']).ok_or_else(bad)?;
    let w: u32 = a.trim().parse().map_err(|_| bad())?;
    let h: u32 = b.trim().parse().map_err(|_| bad())?;
    if (100..=10_000).contains(&w) && (100..=10_000).contains(&h) {
        Ok((w, h))
    } else {
        Err(bad())
    }
}

/// `softgrain render`.
#[derive(Debug, Args)]
pub struct RenderArgs {
    /// Dataset directory.
    pub dir: PathBuf,
    /// Replica id (or a unique prefix); default: the first replica with snapshots.
    #[arg(long)]
    pub replica: Option<String>,
    /// Record index to draw.
    #[arg(long, conflicts_with = "p_l0", value_parser = int_in(0i32, i32::MAX))]
    pub step: Option<i32>,
    /// Draw the record nearest this pressure (default: the last inflation record); several,
    /// comma-separated, draw a panel grid with one colour scale (e.g. --p-l0 0,10,20,40).
    #[arg(long, value_delimiter = ',', value_parser = real_in(0.0, 1e9))]
    pub p_l0: Vec<f64>,
    /// What shades the membranes.
    #[arg(long, value_enum, default_value_t = crate::plot::render::Shade::Area)]
    pub color: crate::plot::render::Shade,
    /// Output file stem (default: <DIR>/plots/packing-<replica>-p<P*l0>, with the stage and
    /// strain for compression and shear records, or
    /// packings-<replica> for a grid).
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Size, resolution and formats.
    #[command(flatten)]
    pub figure: FigureArgs,
}

/// `softgrain movie`.
#[derive(Debug, Args)]
pub struct MovieArgs {
    /// Dataset directory.
    pub dir: PathBuf,
    /// Replica id (or a unique prefix); default: the first replica with snapshots.
    #[arg(long)]
    pub replica: Option<String>,
    /// What shades the membranes.
    #[arg(long, value_enum, default_value_t = crate::plot::render::Shade::Area)]
    pub color: crate::plot::render::Shade,
    /// Milliseconds per frame.
    #[arg(long, default_value_t = 250, value_parser = int_in(10u32, 60_000))]
    pub delay: u32,
    /// Output file (default: <DIR>/plots/inflation-<replica>.gif).
    #[arg(long)]
    pub out: Option<PathBuf>,
}

/// `softgrain report`.
#[derive(Debug, Args)]
pub struct ReportArgs {
    /// Dataset directory.
    pub dir: PathBuf,
}

/// `softgrain plot`.
#[derive(Debug, Args)]
pub struct PlotArgs {
    /// Dataset directory (after `softgrain aggregate`).
    pub dir: PathBuf,
    /// Output directory (default: <DIR>/plots).
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Pressure of the area distribution (the nearest aggregated one; default: the highest).
    #[arg(long, value_parser = real_in(0.0, 1e9))]
    pub area_p_l0: Option<f64>,
    /// Only these figures, comma-separated names as in the file names (e.g. curves,pf_z).
    #[arg(long, value_delimiter = ',')]
    pub only: Vec<String>,
    /// Size, resolution and formats.
    #[command(flatten)]
    pub figure: FigureArgs,
}

/// `softgrain accuracy`.
#[derive(Debug, Args)]
pub struct AccuracyArgs {
    /// Reference scene file (default: 16 membranes, n = 32, E = 300, friction high, P*l0 0..30).
    #[arg(long)]
    pub scene: Option<PathBuf>,
    /// Output directory (accuracy.parquet and the error-against-cost plot).
    #[arg(long, default_value = "results/accuracy")]
    pub out: PathBuf,
    /// Seeds (placements) per variant.
    #[arg(long, default_value_t = 3, value_parser = int_in(1u64, 100))]
    pub seeds: u64,
    /// Fewer values per knob.
    #[arg(long)]
    pub quick: bool,
    /// Progress display.
    #[command(flatten)]
    pub progress: ProgressArgs,
}

/// `softgrain scene`.
#[derive(Debug, Args)]
pub struct SceneArgs {
    /// Scene file (TOML with [scene], [protocol], [relax]).
    pub file: PathBuf,
    /// Output format.
    #[arg(long, value_enum, default_value_t = Format::Table)]
    pub format: Format,
}

/// Record format of `scene`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
pub enum Format {
    /// Aligned columns for reading.
    Table,
    /// One JSON object per line: the columns of the steps table.
    Jsonl,
}
