//! `softgrain run`, `results` and `slurm`: running a sweep and making its results.

use super::*;
use crate::cli::args::{ResultsArgs, RunArgs, SlurmArgs};
use crate::cli::exit;
use crate::cli::slurm::quote;
use crate::progress::escape_controls;
use crate::runner::{OnWritten, RunOptions, run_plan};
use crate::sweep::Plan;
use anyhow::{Context, Result, bail};
use std::path::PathBuf;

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
            None => crate::cli::slurm::shard_from_env(env, self.array_shards)?,
        };
        let mut opts = RunOptions::new(out);
        opts.threads = match self.threads {
            Some(t) => t,
            None => crate::cli::slurm::threads_from_env(env)?.unwrap_or(0),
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
                crate::cli::error_text(&anyhow::Error::new(e))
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

/// `softgrain slurm`.
pub fn slurm(a: SlurmArgs) -> Result<()> {
    use crate::cli::slurm::{SlurmJob, job_name};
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
