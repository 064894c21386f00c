//! One handler per subcommand: convert the raw arguments into validated library options, call
//! the library, print. Nothing here computes results.

use super::args::{
    AccuracyArgs, AggregateArgs, CompactArgs, FitArgs, FitFileArgs, Format, MovieArgs, PlanArgs,
    PlotArgs, RenderArgs, ReportArgs, ResultsArgs, RunArgs, SceneArgs, SchemaArgs, SlurmArgs,
    StatusArgs,
};
use super::exit;
use super::slurm::quote;
use crate::aggregate::fit::{FitSpec, ValidFitSpec};
use crate::params::Scenario;
use crate::progress::escape_controls;
use crate::protocol::{StepRecord, run_replica};
use crate::runner::{OnWritten, RunOptions, run_plan};
use crate::sweep::Plan;
use anyhow::{Context, Result, bail};
use std::path::{Path, PathBuf};

impl FitArgs {
    /// The checked fit specification.
    pub fn spec(&self) -> Result<ValidFitSpec> {
        Ok(FitSpec {
            cuts: self.f_min.clone(),
            ks_min_cut: !self.no_ks_cut,
            min_tail: self.min_tail,
            n_boot: self.n_boot,
            boot_exceed: self.boot_exceed,
            n_cluster_boot: self.n_cluster_boot,
            seed: self.seed,
        }
        .check()?)
    }
}

fn load_plan(sweep: Option<&Path>) -> Result<Plan> {
    Ok(match sweep {
        Some(p) => Plan::from_file(p)?,
        None => Plan::demo(),
    })
}

/// This process's peak resident memory (`VmHWM` of /proc/self/status), as `71 MB`.
fn peak_memory() -> String {
    std::fs::read_to_string("/proc/self/status")
        .ok()
        .and_then(|s| {
            s.lines()
                .find_map(|l| l.strip_prefix("VmHWM:"))
                .and_then(|v| v.trim().trim_end_matches("kB").trim().parse::<u64>().ok())
        })
        .map_or_else(|| "unknown".into(), |kb| format!("{} MB", kb / 1024))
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

/// `softgrain plan`.
pub fn plan(a: PlanArgs) -> Result<()> {
    let plan = load_plan(a.sweep.as_deref())?;
    if plan.description.trim().is_empty() {
        crate::outln!("sweep '{}'", escape_controls(&plan.name));
    } else {
        crate::outln!(
            "sweep '{}': {}",
            escape_controls(&plan.name),
            escape_controls(&plan.description)
        );
    }
    crate::outln!("plan hash {}, master seed {}", plan.hash, plan.master_seed);
    for ax in &plan.axes {
        let vals: Vec<String> = ax.values.iter().map(|r| r.join("/")).collect();
        crate::outln!(
            "  axis {} ({} values): {}",
            ax.keys.join(" + "),
            ax.len,
            vals.join(", ")
        );
    }
    let pts: u64 = plan.replicas.iter().map(|j| j.scene.n_total() as u64).sum();
    crate::outln!(
        "{} grid points x {} seeds = {} replicas, {} points in all",
        plan.n_points,
        plan.seeds_per_point,
        plan.replicas.len(),
        pts
    );
    let cost = plan.estimated_point_steps();
    crate::outln!(
        "estimated cost: {:.2e} point-steps (~{} on one core at 5e7 point-steps/s; a rough estimate, {:.0e} steps per relaxation)",
        cost,
        human_secs(cost / 5e7),
        crate::sweep::plan::STEPS_PER_RELAXATION
    );
    let r = &plan.record;
    // the tables some replica writes, from the list the store writes by (snapshots below)
    use crate::io::schema::DataTable;
    let records: Vec<&str> = DataTable::ALL
        .into_iter()
        .rev()
        .filter(|&t| t != DataTable::Snapshots)
        .filter(|t| {
            plan.replicas
                .iter()
                .any(|j| crate::io::dataset::tables_for(j, r).contains(t))
        })
        .map(DataTable::name)
        .collect();
    let snaps = if r.snapshots_every > 0 {
        format!(
            ", snapshots every {} records for {} replicas",
            r.snapshots_every,
            plan.replicas.iter().filter(|j| j.snapshots).count()
        )
    } else {
        String::new()
    };
    crate::outln!("records: {}{snaps}", records.join(", "));
    for w in &plan.warnings {
        crate::outln!("warning: {w}");
    }
    if a.list {
        for j in &plan.replicas {
            let axes: Vec<String> = j
                .axis_values
                .iter()
                .map(|(k, v)| format!("{k}={v}"))
                .collect();
            crate::outln!(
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

impl RunArgs {
    /// The run options for `plan`: output directory, shard (from `--shard`, else from Slurm's
    /// array variables), progress.
    fn options(&self, plan: &Plan) -> Result<RunOptions> {
        let out = self
            .out
            .clone()
            .unwrap_or_else(|| PathBuf::from("results").join(&plan.name));
        let env = |k: &str| std::env::var(k).ok();
        let shard = match &self.shard {
            Some(s) => {
                let (i, n) = parse_shard(s)?;
                if let Some(m) = self.array_shards
                    && m != n
                {
                    bail!("--shard {s} and --array-shards {m} disagree on the number of shards");
                }
                Some((i, n))
            }
            None => super::slurm::shard_from_env(env, self.array_shards)?,
        };
        let mut opts = RunOptions::new(out);
        opts.threads = match self.threads {
            Some(t) => t,
            None => super::slurm::threads_from_env(env)?.unwrap_or(0),
        };
        opts.shard = shard;
        opts.force = self.force;
        opts.retry_failed = self.retry_failed;
        (opts.progress, opts.log_interval) = self.progress.mode();
        if let Some(k) = self.stop_after {
            // the hidden test hook: die like a killed process, finishing nothing else
            opts.on_written = Some(OnWritten(std::sync::Arc::new(move |w| {
                if w >= k {
                    std::process::exit(3);
                }
            })));
        }
        Ok(opts)
    }
}

/// `softgrain run`: the replicas, then (unless `--data-only` or a shard) the results;
/// [`exit::FAILED`] when a selected replica is written with status failed (by this run or an
/// earlier one).
pub fn run(a: RunArgs) -> Result<u8> {
    let plan = load_plan(a.sweep.as_deref())?;
    let opts = a.options(&plan)?;
    for w in &plan.warnings {
        crate::logln!("warning: {w}");
    }
    let r = run_plan(&plan, &opts)?;
    let quiet = a.progress.quiet;
    let orphans = if r.orphans > 0 {
        format!(
            "; {} part files of replicas not in this plan (older sweeps) remain in the dataset",
            r.orphans
        )
    } else {
        String::new()
    };
    let ran = r.done + r.failed;
    let work = if ran == 0 {
        "nothing to run".to_string()
    } else {
        format!(
            "{:.2e} point-steps ({:.2e}/s on {} thread{}); writing {:.1}% of CPU time ({:.1} s staging, {:.1} s compacting into {} file set{})",
            r.point_steps as f64,
            r.point_steps as f64 / r.wall_s.max(1e-9),
            r.threads,
            if r.threads == 1 { "" } else { "s" },
            100.0 * (r.write_s + r.compact_s) / (r.sim_s + r.write_s + r.compact_s).max(1e-12),
            r.write_s,
            r.compact_s,
            r.commits,
            if r.commits == 1 { "" } else { "s" },
        )
    };
    let shard = match opts.shard {
        Some((i, n)) => format!("shard {i} of {n}"),
        None => "this run".to_string(),
    };
    crate::logln!(
        "[softgrain] {}: {} done, {} failed, {} skipped (already written) of {} in {shard}; {:.1} s wall, {work}{orphans}",
        escape_controls(&opts.out.display().to_string()),
        r.done,
        r.failed,
        r.skipped,
        r.selected,
        r.wall_s,
    );
    let dir = quote(&opts.out.display().to_string());
    let failed = r.failed + r.failed_before;
    if failed > 0 {
        crate::logln!(
            "[softgrain] {failed} replicas of {shard} are written with status failed ({} by this run): `softgrain status {dir}` lists their stop reasons. A failure is an outcome of its parameters and seed (the same build fails the same way; `--retry-failed` runs them again); the results use the replicas that are done",
            r.failed
        );
    }
    let code = if failed > 0 { exit::FAILED } else { exit::OK };
    if a.data_only || opts.shard.is_some() {
        if !quiet {
            crate::logln!(
                "[softgrain] data only{}: `softgrain results {dir}` makes the aggregate tables, plots and report",
                if a.data_only { "" } else { " (a shard)" }
            );
        }
        return Ok(code);
    }
    let ro = crate::aggregate::AggregateOptions {
        progress: opts.progress,
        log_interval: opts.log_interval,
        ..Default::default()
    };
    match crate::results::results(&opts.out, &ro, false) {
        Ok(res) => {
            say_results(&res, quiet);
            Ok(code)
        }
        Err(e) => {
            crate::logln!(
                "error: the replicas are written, the results are not: {}",
                super::error_text(&anyhow::Error::new(e))
            );
            Ok(if failed > 0 {
                exit::FAILED
            } else {
                exit::ERROR
            })
        }
    }
}

/// What [`crate::results::results`] did, its last line naming the report.
fn say_results(r: &crate::results::ResultsReport, quiet: bool) {
    if !quiet {
        match &r.aggregate {
            Some(a) => crate::logln!(
                "[softgrain] aggregated {} replicas ({} skipped: failed, missing or damaged), {} contacts; {} plots",
                a.replicas,
                a.skipped,
                a.contacts,
                r.plots.len()
            ),
            None => crate::logln!(
                "[softgrain] results up to date (nothing changed since they were made; `softgrain results --force` remakes them)"
            ),
        }
    }
    crate::logln!(
        "[softgrain] report: {}",
        escape_controls(&r.report.display().to_string())
    );
}

/// `softgrain results`.
pub fn results(a: ResultsArgs) -> Result<()> {
    let (progress, log_interval) = a.progress.mode();
    let ro = crate::aggregate::AggregateOptions {
        allow_partial: a.allow_partial,
        skip_damaged: a.skip_damaged,
        progress,
        log_interval,
        ..Default::default()
    };
    let r = crate::results::results(&a.dir, &ro, a.force)
        .with_context(|| format!("making the results of {}", a.dir.display()))?;
    say_results(&r, a.progress.quiet);
    crate::outln!("{}", r.report.display());
    Ok(())
}

/// The exit code of a dataset's status: damaged, then failed, then pending (the most urgent
/// first), else complete.
fn status_code(s: &crate::io::dataset::StatusReport) -> u8 {
    if s.needs_repair() {
        exit::DAMAGED
    } else if s.failed > 0 {
        exit::FAILED
    } else if s.pending > 0 {
        exit::PENDING
    } else {
        exit::OK
    }
}

/// `softgrain status`: [`exit::OK`] when complete, else [`status_code`].
pub fn status(a: StatusArgs) -> Result<u8> {
    use crate::io::store::Verify;
    let verify = if a.quick { Verify::Quick } else { Verify::Full };
    let s = crate::io::dataset::status(&a.dir, verify)?;
    let code = status_code(&s);
    if a.json {
        let v = serde_json::json!({
            "dir": a.dir.display().to_string(),
            "sweep": s.sweep,
            "complete": code == exit::OK,
            "exit_code": code,
            "planned": s.planned,
            "done": s.done,
            "failed": s.failed,
            "pending": s.pending,
            "damaged": s.damaged.len(),
            "staged": s.staged,
            "compacted_file_sets": s.commits,
            "pending_ids": s.pending_ids,
            "failures": s.failures.iter().map(|(id, stop)| serde_json::json!({"id": id, "stop": stop})).collect::<Vec<_>>(),
            "damaged_replicas": s.damaged.iter().map(|(id, f, why)| serde_json::json!({"id": id, "file": f.display().to_string(), "reason": why})).collect::<Vec<_>>(),
            "writers": s.writers,
            "orphans": s.orphans,
            "foreign_files": s.foreign.iter().map(|f| f.display().to_string()).collect::<Vec<_>>(),
            "temporaries": s.temporaries,
            "damaged_metadata": s.metadata.iter().map(|d| serde_json::json!({"file": d.file.display().to_string(), "reason": d.reason, "repairable": d.repairable})).collect::<Vec<_>>(),
            "damaged_aggregates": s.agg.iter().map(|d| serde_json::json!({"file": d.file.display().to_string(), "reason": d.reason})).collect::<Vec<_>>(),
            "duplicates": s.duplicates.iter().map(|(id, stem)| serde_json::json!({"id": id, "commit": stem})).collect::<Vec<_>>(),
            "unfinished_commits": s.unfinished,
        });
        crate::outln!("{v}");
        return Ok(code);
    }
    crate::outln!(
        "sweep '{}' in {}: {} planned, {} done, {} failed, {} pending, {} damaged ({} not yet compacted, {} compacted file sets)",
        escape_controls(&s.sweep),
        escape_controls(&a.dir.display().to_string()),
        s.planned,
        s.done,
        s.failed,
        s.pending,
        s.damaged.len(),
        s.staged,
        s.commits
    );
    for (id, stop) in &s.failures {
        crate::outln!("  failed {id}: {}", escape_controls(stop));
    }
    const LISTED: usize = 20;
    for id in s.pending_ids.iter().take(LISTED) {
        crate::outln!("  pending {id}");
    }
    if s.pending_ids.len() > LISTED {
        crate::outln!(
            "  ... and {} more pending (`softgrain status --json` lists all)",
            s.pending_ids.len() - LISTED
        );
    }
    for (id, file, reason) in &s.damaged {
        crate::outln!(
            "  damaged {id}: {} ({}); `softgrain run` redoes it",
            escape_controls(&file.display().to_string()),
            escape_controls(reason)
        );
    }
    for w in &s.writers {
        crate::outln!("  running: {}", escape_controls(w));
    }
    if s.orphans > 0 {
        crate::outln!(
            "  {} replicas in the dataset are not in the plan",
            s.orphans
        );
    }
    for f in &s.foreign {
        crate::outln!(
            "  foreign {}: no commit lists it, but readers of data/ count its rows; `softgrain compact` moves it to _quarantine/",
            escape_controls(&f.display().to_string())
        );
    }
    for d in &s.metadata {
        crate::outln!(
            "  damaged {}: {}; {}",
            escape_controls(&d.file.display().to_string()),
            escape_controls(&d.reason),
            if d.repairable {
                "an intact copy holds it: `softgrain compact` (or `run`) repairs it"
            } else {
                "no intact copy: `softgrain run` redoes what it held"
            }
        );
    }
    for d in &s.agg {
        crate::outln!(
            "  damaged {}: {}; `softgrain aggregate` writes it again",
            escape_controls(&d.file.display().to_string()),
            escape_controls(&d.reason)
        );
    }
    for (id, stem) in &s.duplicates {
        crate::outln!(
            "  duplicate {id} in commit {stem}: read once here, twice by readers of data/; `softgrain compact` keeps one"
        );
    }
    if s.unfinished > 0 {
        crate::outln!(
            "  {} commits of a killed writer are not finished (readers of data/ do not see all of their replicas yet); `softgrain compact` finishes them",
            s.unfinished
        );
    }
    if s.temporaries > 0 {
        crate::outln!(
            "  {} temporary files of interrupted or running writes (ignored by readers; the next run removes stale ones)",
            s.temporaries
        );
    }
    Ok(code)
}

/// `softgrain slurm`.
pub fn slurm(a: SlurmArgs) -> Result<()> {
    use super::slurm::{SlurmJob, job_name};
    let plan = load_plan(a.sweep.as_deref())?;
    let sweep_text = match &a.sweep {
        Some(p) => {
            std::fs::read_to_string(p).with_context(|| format!("reading {}", p.display()))?
        }
        None => crate::sweep::DEMO_SWEEP.to_string(),
    };
    let out = a
        .out
        .clone()
        .unwrap_or_else(|| PathBuf::from("results").join(&plan.name));
    std::fs::create_dir_all(&out).with_context(|| format!("creating {}", out.display()))?;
    let out = std::path::absolute(&out).with_context(|| format!("resolving {}", out.display()))?;
    crate::io::dataset::check_owner(&out, &plan)?;
    let bin = match &a.bin {
        Some(b) => std::path::absolute(b)?,
        None => std::env::current_exe().context("finding this softgrain binary")?,
    };
    if a.shards > plan.replicas.len() {
        bail!(
            "--shards {}: the sweep has {} replicas; more shards would run nothing",
            a.shards,
            plan.replicas.len()
        );
    }
    let job = SlurmJob {
        out: out.clone(),
        bin,
        shards: a.shards,
        cpus_per_task: a.cpus_per_task,
        time: a.time.clone(),
        mem: a.mem.clone(),
        partition: a.partition.clone(),
        account: a.account.clone(),
        allow_partial: a.allow_partial,
        name: job_name(&plan.name),
    };
    let scripts = job.scripts()?;
    // the plan first, so that `status` counts every replica as pending until its shard runs
    crate::io::dataset::write_plan(&out, &plan, &crate::io::git_commit())?;
    let dir = out.join("slurm");
    std::fs::create_dir_all(dir.join("logs"))
        .with_context(|| format!("creating {}", dir.display()))?;
    crate::io::write_atomic(&dir.join("sweep.toml"), sweep_text.as_bytes())?;
    for (name, text) in &scripts {
        let p = dir.join(name);
        crate::io::write_atomic(&p, text.as_bytes())?;
        use std::os::unix::fs::PermissionsExt;
        std::fs::set_permissions(&p, std::fs::Permissions::from_mode(0o755))
            .with_context(|| format!("making {} executable", p.display()))?;
    }
    let submit = dir.join("submit.sh");
    crate::logln!(
        "[softgrain] wrote {} (array of {} shards, {} CPUs each; the final job {})",
        dir.display(),
        a.shards,
        a.cpus_per_task,
        if a.allow_partial {
            "makes the results of what finished"
        } else {
            "makes the results once no replica is pending or damaged"
        }
    );
    if !a.submit {
        crate::outln!("bash {}", quote(&submit.display().to_string()));
        return Ok(());
    }
    let st = std::process::Command::new("bash")
        .arg(&submit)
        .status()
        .with_context(|| format!("running {}", submit.display()))?;
    if !st.success() {
        bail!(
            "{} failed ({st}): is sbatch on PATH and the cluster up?",
            submit.display()
        );
    }
    Ok(())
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

/// `softgrain scene`.
pub fn scene(a: SceneArgs) -> Result<()> {
    let sc = Scenario::from_file(&a.file)?;
    for w in sc.warnings() {
        crate::logln!("warning: {w}");
    }
    if a.format == Format::Table {
        crate::outln!("{}", table_header());
    }
    let summary = run_replica(&sc.scene, &sc.protocol, &sc.relax, |rec, _| {
        let line = match a.format {
            Format::Table => table_row(rec),
            Format::Jsonl => crate::io::tables::record_json(rec).to_string(),
        };
        crate::outln!("{line}");
    })
    .with_context(|| format!("scene {}", a.file.display()))?;
    crate::logln!(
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
            a.file.display(),
            summary
                .failed_at_p_l0
                .map_or_else(|| "?".into(), |p| p.to_string()),
            summary.stop
        );
    }
    Ok(())
}

/// `softgrain aggregate`.
pub fn aggregate(a: AggregateArgs) -> Result<()> {
    if let Some(f) = &a.onset {
        crate::params::registry::check_fractions(f)
            .map_err(|m| anyhow::anyhow!("'--onset': {m}"))?;
    }
    let opts = crate::aggregate::AggregateOptions {
        fit: a.fit.spec()?.spec().clone(),
        p_bins: a.p_bins,
        z_bin_width: a.z_bin_width,
        skip_damaged: a.skip_damaged,
        allow_partial: a.allow_partial,
        include_flagged_k: a.include_flagged_k,
        include_unconverged: a.include_unconverged,
        onset: a.onset.clone(),
        out: match &a.out {
            Some(o) => Some(aggregate_out(o)?),
            None => None,
        },
        progress: a.progress.mode().0,
        log_interval: a.progress.mode().1,
        ..Default::default()
    };
    let t = std::time::Instant::now();
    let r = crate::aggregate::aggregate(&a.dir, &opts)
        .with_context(|| format!("aggregating {}", a.dir.display()))?;
    crate::logln!(
        "[softgrain] aggregated {} replicas ({} skipped: failed, missing or damaged; {} damaged), {} contacts ({} zero-force dropped), {} records that ran out of relax.max_steps {}, in {:.1} s, peak memory {}",
        r.replicas,
        r.skipped,
        r.damaged,
        r.contacts,
        r.zero_contacts,
        r.unconverged_records,
        if opts.include_unconverged {
            "included (--include-unconverged)"
        } else {
            "left out (--include-unconverged uses them)"
        },
        t.elapsed().as_secs_f64(),
        peak_memory()
    );
    for f in &r.files {
        crate::outln!("{}", f.display());
    }
    Ok(())
}

/// The directory `aggregate --out` replaces: new, empty, or an earlier aggregate (it holds
/// the aggregate's checksums), never a directory of other files.
fn aggregate_out(o: &Path) -> Result<PathBuf> {
    if let Ok(mut rd) = std::fs::read_dir(o)
        && rd.next().is_some()
        && !o.join(crate::io::dataset::AGG_CHECKSUMS).exists()
    {
        bail!(
            "--out {}: the directory holds other files; `aggregate` replaces its --out directory as a whole, so give a new or empty one, or an earlier aggregate",
            o.display()
        );
    }
    if o.exists() && !o.is_dir() {
        bail!("--out {}: not a directory", o.display());
    }
    if let Some(p) = o.parent().filter(|p| !p.as_os_str().is_empty()) {
        std::fs::create_dir_all(p).with_context(|| format!("creating {}", p.display()))?;
    }
    Ok(o.to_path_buf())
}

/// `softgrain fit`.
pub fn fit(a: FitFileArgs) -> Result<()> {
    use crate::aggregate::query::{Clusters, FitQuery};
    if let Some(out) = &a.out {
        // a FIFO, a device or a link is refused before any work
        crate::io::store::check_output(out)?;
    }
    let spec = a.fit.spec()?;
    let sources = crate::aggregate::query::resolve(&a.sources)?;
    let q = FitQuery {
        column: a.column.clone(),
        clusters: match a.cluster.as_deref() {
            None => Clusters::Auto,
            Some("none") => Clusters::None,
            Some(c) => Clusters::Column(c.to_string()),
        },
        normalize: a.normalize,
        filters: a.filters.clone(),
        by: a.by.clone(),
        skip_damaged: a.skip_damaged,
    };
    let (progress, interval) = a.progress.mode();
    let t = std::time::Instant::now();
    let r = crate::aggregate::query::fit_sources(&sources, &q, &spec, progress, interval)?;
    let names: Vec<String> = a.sources.iter().map(|p| p.display().to_string()).collect();
    crate::outln!(
        "'{}' from {} ({} source{}): {} rows read, {} kept{}; clusters: {}; {} group{} in {:.1} s",
        a.column,
        names.join(" "),
        sources.len(),
        if sources.len() == 1 { "" } else { "s" },
        r.rows_read,
        r.rows_kept,
        if r.damaged_skipped > 0 {
            format!(", {} damaged replicas skipped", r.damaged_skipped)
        } else {
            String::new()
        },
        r.cluster_column
            .as_deref()
            .unwrap_or("none (each sample its own)"),
        r.groups.len(),
        if r.groups.len() == 1 { "" } else { "s" },
        t.elapsed().as_secs_f64()
    );
    for g in &r.groups {
        let key: Vec<String> =
            r.by.iter()
                .zip(&g.key)
                .map(|(b, k)| format!("{}={k}", b.name))
                .collect();
        crate::outln!();
        crate::outln!(
            "{}{} samples ({} non-finite dropped), {} clusters",
            if key.is_empty() {
                String::new()
            } else {
                format!("[{}] ", key.join(" "))
            },
            g.n,
            g.dropped,
            g.clusters
        );
        print_fits(&g.rows);
    }
    if let Some(out) = &a.out {
        let filters: Vec<String> = a.filters.iter().map(|f| f.to_string()).collect();
        let prov = crate::io::provenance(serde_json::json!({ "fit_of": names, "column": a.column, "where": filters, "by": a.by, "cluster": r.cluster_column, "normalize": a.normalize, "fit": spec.spec().provenance() })).to_string();
        crate::io::tables::write_parquet(out, &crate::aggregate::query::batch(&r), &prov)?;
        crate::logln!("wrote {}", out.display());
    }
    Ok(())
}

/// The table of one group's tail fits.
fn print_fits(rows: &[crate::io::agg_schema::TailFitsRow]) {
    crate::outln!(
        "{:>7} {:>7} {:>9} {:>6} {:>10} {:>10} {:>10} {:>10} {:>12} {:>8} {:>8} {:>9} {:>9} {:>19} {:>10} {:>12} {:>26} {:>14}",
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
        "cluster 95% of z",
        "replicas",
        "verdict",
        "pooled z / lr p",
        "pooled verdict"
    );
    let o = |x: Option<f64>| x.map_or_else(|| "-".into(), |v| format!("{v:.4}"));
    for r in rows {
        let cmp = match (r.vuong_r_norm, r.nested_lr_p) {
            (Some(z), _) => format!(
                "pooled z={z:.2} p={}",
                r.vuong_p.map(|p| format!("{p:.2e}")).unwrap_or_default()
            ),
            (None, Some(p)) => format!("lr p={p:.2e}"),
            _ => "-".into(),
        };
        // the replica-cluster evidence first: a bootstrap over replicas of the normalised
        // statistic, and how many replicas favour this model on their own; the pooled test
        // treats correlated contacts as independent
        let cluster = match (r.vuong_norm_lo, r.vuong_norm_hi) {
            (Some(lo), Some(hi)) => format!("[{lo:.2}, {hi:.2}]"),
            _ => "-".into(),
        };
        let replicas = match (r.rep_llr_favour, r.rep_llr_n) {
            (Some(k), Some(n)) if n > 0 => format!("{k}/{n} for"),
            _ => "-".into(),
        };
        fn cat(c: &Option<crate::io::schema::Cat>) -> &str {
            c.as_ref().map_or("-", |v| v.0.as_str())
        }
        let ok = r.status == crate::tails::FitStatus::Ok;
        crate::outln!(
            "{:>7.3} {:>7} {:>9} {:>6} {:>10} {:>10} {:>10} {:>10} {:>12} {:>8} {:>8} {:>9} {:>9} {:>19} {:>10} {:>12} {:>26} {:>14}",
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
            crate::aggregate::fit::gof_p_text(r.gof_p, r.n_boot),
            r.vs_model,
            cluster,
            replicas,
            if ok {
                cat(&r.cluster_verdict)
            } else {
                r.status.name()
            },
            cmp,
            if ok { cat(&r.verdict) } else { r.status.name() }
        );
    }
}

/// `softgrain render`.
pub fn render(a: RenderArgs) -> Result<()> {
    use crate::plot::render;
    let (id, label, frames) = render::load_frames(&a.dir, a.replica.as_deref())?;
    let picked: Vec<&render::Frame> = if a.p_l0.len() > 1 {
        a.p_l0
            .iter()
            .map(|&p| render::pick(&frames, None, Some(p)))
            .collect::<std::result::Result<_, _>>()?
    } else {
        vec![render::pick(&frames, a.step, a.p_l0.first().copied())?]
    };
    let base = a.out.clone().unwrap_or_else(|| {
        let name = if picked.len() > 1 {
            format!("packings-{id}")
        } else {
            format!("packing-{id}-{}", render::frame_name(picked[0]))
        };
        a.dir.join("plots").join(name)
    });
    if let Some(d) = base.parent() {
        std::fs::create_dir_all(d).with_context(|| format!("creating {}", d.display()))?;
    }
    let out = a.figure.output(render::grid_size(picked.len()));
    for p in render::render_grid(&picked, &label, a.color, &base, &out)? {
        crate::outln!("{}", p.display());
    }
    Ok(())
}

/// `softgrain movie`.
pub fn movie(a: MovieArgs) -> Result<()> {
    use crate::plot::render;
    let (id, label, frames) = render::load_frames(&a.dir, a.replica.as_deref())?;
    let path = a
        .out
        .unwrap_or_else(|| a.dir.join("plots").join(format!("inflation-{id}.gif")));
    if let Some(d) = path.parent() {
        std::fs::create_dir_all(d).with_context(|| format!("creating {}", d.display()))?;
    }
    crate::outln!(
        "{}",
        render::movie(&frames, &label, a.color, &path, a.delay)?.display()
    );
    Ok(())
}

/// `softgrain report`.
pub fn report(a: ReportArgs) -> Result<()> {
    crate::outln!("{}", crate::report::report(&a.dir)?.display());
    Ok(())
}

/// `softgrain plot`.
pub fn plot(a: PlotArgs) -> Result<()> {
    let mut output = a.figure.output((900, 640));
    output.only = (!a.only.is_empty()).then(|| a.only.clone());
    let opts = crate::plot::charts::PlotOptions {
        output,
        out_dir: a.out.clone(),
        area_p_l0: a.area_p_l0,
    };
    let files = crate::plot::charts::plot_dataset(&a.dir, &opts)?;
    if files.is_empty() && !a.only.is_empty() {
        bail!(
            "--only {}: no figure of that name in this dataset (names are the file stems of a full `softgrain plot`, such as curves, pf_z, bulk_modulus)",
            a.only.join(",")
        );
    }
    for p in files {
        crate::outln!("{}", p.display());
    }
    Ok(())
}

/// `softgrain accuracy`.
pub fn accuracy(a: AccuracyArgs) -> Result<()> {
    use crate::accuracy::{accuracy, default_scene, markdown, save, summarise};
    let sc = match &a.scene {
        Some(p) => Scenario::from_file(p)?,
        None => {
            let (scene, protocol) = default_scene();
            Scenario {
                scene,
                protocol,
                relax: Default::default(),
            }
        }
    };
    crate::io::check_writable(&a.out)?;
    let seeds: Vec<u64> = (1..=a.seeds).collect();
    let t = std::time::Instant::now();
    let (mode, interval) = a.progress.mode();
    let meter = crate::progress::Meter::new("accuracy", 0, mode, interval);
    let rows = accuracy(&sc.scene, &sc.protocol, &sc.relax, &seeds, a.quick, &meter);
    meter.finish();
    crate::logln!(
        "[softgrain] accuracy: {} runs in {:.1} s",
        rows.len(),
        t.elapsed().as_secs_f64()
    );
    crate::out!("{}", markdown(&summarise(&rows)));
    let prov = crate::io::provenance(
        serde_json::json!({ "scene": sc.scene, "protocol": sc.protocol, "relax": sc.relax, "seeds": seeds }),
    );
    for p in save(&a.out, &rows, &prov)? {
        crate::logln!("wrote {}", p.display());
    }
    Ok(())
}

/// `softgrain compact`.
pub fn compact(a: CompactArgs) -> Result<()> {
    let r = crate::runner::compact_dataset(&a.dir, a.merge)?;
    for n in &r.recovered {
        crate::logln!("[softgrain] {n}");
    }
    for q in &r.quarantined {
        crate::logln!(
            "[softgrain] moved {} (no commit lists it) out of data/",
            q.display()
        );
    }
    crate::logln!(
        "[softgrain] {}: {} file sets written ({} replicas merged) in {:.1} s",
        a.dir.display(),
        r.commits,
        r.merged,
        r.wall_s
    );
    Ok(())
}

/// `softgrain schema`.
pub fn schema(a: SchemaArgs) -> Result<()> {
    if let Some(dir) = &a.dir {
        let p = dir.join("_schema.json");
        let text =
            std::fs::read_to_string(&p).with_context(|| format!("reading {}", p.display()))?;
        let v: serde_json::Value =
            serde_json::from_str(&text).with_context(|| format!("parsing {}", p.display()))?;
        crate::outln!(
            "dataset {}: sweep '{}', plan hash {}, softgrain {} (commit {}), physics version {}\n",
            dir.display(),
            v["sweep"].as_str().unwrap_or("?"),
            v["plan_hash"].as_str().unwrap_or("?"),
            v["engine_version"].as_str().unwrap_or("?"),
            v["git_commit"].as_str().unwrap_or("?"),
            v["physics_version"]
        );
    }
    crate::out!("{}", crate::io::schema::markdown_dictionary());
    Ok(())
}
