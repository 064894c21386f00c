//! The Slurm path: shards from a job array's own variables (refusing arrays that would skip
//! shards), threads from `SLURM_CPUS_PER_TASK`, and `softgrain slurm`, which writes the batch
//! scripts of a sweep (every path and value single-quoted for the shell, never re-parsed) and
//! can submit them: an array of N shards, then a final job that runs after every task and fails
//! (naming pending and failed replicas) unless the dataset is complete or a partial aggregate
//! was asked for. Submitting the same scripts again finishes what is missing.

use anyhow::{Context, Result, bail};
use std::path::{Path, PathBuf};

/// The shard (index, count) of this array task from Slurm's variables, `None` outside an array.
/// The index is the task's position in the array ((ID - MIN) / STEP), so `--array=1-4` and
/// `--array=0-6:2` both run shards 0 to 3 of 4. An array with gaps (a list such as `0,2,5`), a
/// task id off the array's step, or a count other than `expect` (the shards the scripts were
/// written for) is refused: it would leave shards unrun.
pub fn shard_from_env(
    get: impl Fn(&str) -> Option<String>,
    expect: Option<usize>,
) -> Result<Option<(usize, usize)>> {
    let Some(id) = get("SLURM_ARRAY_TASK_ID") else {
        if let Some(n) = expect {
            bail!(
                "--array-shards {n}: this is not a Slurm array task (SLURM_ARRAY_TASK_ID is not set); submit the array script, or run shards with --shard I/{n}"
            );
        }
        return Ok(None);
    };
    let num = |name: &str| -> Result<usize> {
        let v = get(name).with_context(|| {
            format!(
                "SLURM_ARRAY_TASK_ID is set but {name} is not: run inside a Slurm array, or give --shard I/N"
            )
        })?;
        v.trim()
            .parse()
            .with_context(|| format!("{name}='{v}' is not a non-negative integer"))
    };
    let id: usize = id
        .trim()
        .parse()
        .with_context(|| format!("SLURM_ARRAY_TASK_ID='{id}' is not a non-negative integer"))?;
    let count = num("SLURM_ARRAY_TASK_COUNT")?;
    let min = num("SLURM_ARRAY_TASK_MIN")?;
    let max = num("SLURM_ARRAY_TASK_MAX")?;
    let step = match get("SLURM_ARRAY_TASK_STEP") {
        Some(_) => num("SLURM_ARRAY_TASK_STEP")?,
        None => 1,
    };
    if count == 0 || step == 0 || max < min || id < min || id > max {
        bail!(
            "the Slurm array variables do not describe an array (task {id}, count {count}, min {min}, max {max}, step {step})"
        );
    }
    let span = (max - min) / step + 1;
    if !(max - min).is_multiple_of(step) || span != count || !(id - min).is_multiple_of(step) {
        bail!(
            "the Slurm array {min}-{max}:{step} has {count} tasks, not {span}: an array with gaps (a list, or a range with tasks left out) would skip shards; submit --array=0-{} (or use --shard I/N)",
            count.max(1) - 1
        );
    }
    if let Some(n) = expect
        && n != count
    {
        bail!(
            "this array has {count} tasks but the sweep was split into {n} shards (--array-shards {n}): submit --array=0-{} so that no shard is skipped",
            n - 1
        );
    }
    Ok(Some(((id - min) / step, count)))
}

/// Worker threads from `SLURM_CPUS_PER_TASK` (`None` when unset; an error when not a count).
pub fn threads_from_env(get: impl Fn(&str) -> Option<String>) -> Result<Option<usize>> {
    match get("SLURM_CPUS_PER_TASK") {
        None => Ok(None),
        Some(v) => match v.trim().parse::<usize>() {
            Ok(n) if (1..=1024).contains(&n) => Ok(Some(n)),
            _ => bail!("SLURM_CPUS_PER_TASK='{v}' is not a CPU count in [1, 1024]"),
        },
    }
}

/// `s` as one word for a POSIX shell: single-quoted, with each `'` written as `'\''`.
pub fn quote(s: &str) -> String {
    format!("'{}'", s.replace('\'', r"'\''"))
}

fn text(p: &Path, what: &str) -> Result<String> {
    p.to_str().map(str::to_string).with_context(|| {
        format!(
            "{what} {}: not valid UTF-8, which batch scripts cannot carry",
            p.display()
        )
    })
}

/// What `softgrain slurm` writes.
pub struct SlurmJob {
    /// The dataset directory (absolute).
    pub out: PathBuf,
    /// The softgrain binary the jobs run (absolute).
    pub bin: PathBuf,
    /// Shards (array tasks).
    pub shards: usize,
    /// CPUs per array task.
    pub cpus_per_task: usize,
    /// Time limit per task (Slurm's format), or the partition's.
    pub time: Option<String>,
    /// Memory per task, or the partition's.
    pub mem: Option<String>,
    /// Partition, or the cluster's default.
    pub partition: Option<String>,
    /// Account, or the user's default.
    pub account: Option<String>,
    /// The final job makes the results of whatever finished.
    pub allow_partial: bool,
    /// The job name (the sweep's name, reduced to letters, digits, `-`, `_`, `.`).
    pub name: String,
}

fn check_value(flag: &str, v: &Option<String>) -> Result<()> {
    if let Some(v) = v
        && (v.is_empty()
            || !v
                .chars()
                .all(|c| c.is_ascii_alphanumeric() || ":-_.,=+".contains(c)))
    {
        bail!(
            "--{flag} '{}': use letters, digits and : - _ . , = + only",
            v.escape_default()
        );
    }
    Ok(())
}

impl SlurmJob {
    /// The scripts: `array.sh` (one shard per task), `finish.sh` (status, compact, aggregate),
    /// `submit.sh` (sbatch both, the final job after every task).
    pub fn scripts(&self) -> Result<[(String, String); 3]> {
        check_value("time", &self.time)?;
        check_value("mem", &self.mem)?;
        check_value("partition", &self.partition)?;
        check_value("account", &self.account)?;
        let out = text(&self.out, "the dataset directory")?;
        let bin = quote(&text(&self.bin, "the softgrain binary")?);
        let dir = self.out.join("slurm");
        let sweep = quote(&text(&dir.join("sweep.toml"), "the sweep copy")?);
        let logs = text(&dir.join("logs"), "the log directory")?;
        let q_out = quote(&out);
        let n = self.shards;
        let array = format!(
            "#!/usr/bin/env bash\n\
             # One shard of sweep '{name}' per array task (written by `softgrain slurm`; submit\n\
             # with submit.sh). The shard is the task's position in the array; an array of\n\
             # another size, or with gaps, is refused. Threads follow SLURM_CPUS_PER_TASK.\n\
             set -euo pipefail\n\
             echo \"softgrain: array task ${{SLURM_ARRAY_TASK_ID:-?}} of job ${{SLURM_ARRAY_JOB_ID:-?}} on $(hostname)\" >&2\n\
             exec {bin} run {sweep} --out {q_out} --array-shards {n} --data-only --log-every 60\n",
            name = self.name
        );
        let submit_sh = quote(&text(&dir.join("submit.sh"), "the submit script")?);
        let partial = if self.allow_partial {
            " --allow-partial --skip-damaged"
        } else {
            ""
        };
        let incomplete = if self.allow_partial {
            "  echo \"softgrain: making the results of a partial dataset (status exit $code, listed above)\" >&2\n".to_string()
        } else {
            format!(
                "  echo \"softgrain: replicas are pending or damaged (status exit $code, listed above): no results made. Submit again to run what is missing (finished replicas are skipped): bash \"{submit_sh}\"; or make the results of what finished: \"{bin}\" results \"{q_out}\" --allow-partial --skip-damaged\" >&2\n  exit \"$code\"\n"
            )
        };
        let finish_cmds = format!(
            "{bin} compact {q_out}\n\
             code=0\n\
             {bin} status {q_out} || code=$?\n\
             case \"$code\" in\n\
             0) ;;\n\
             10)\n\
             \x20 echo \"softgrain: some replicas failed (listed above with their stop reasons). A failure is an outcome of the replica's parameters and seed: submitting again does not change it (\"{bin}\" run \"{sweep}\" --out \"{q_out}\" --retry-failed runs them again). The results use the replicas that are done.\" >&2 ;;\n\
             *)\n{incomplete}\x20 ;;\n\
             esac\n\
             {bin} compact {q_out} --merge\n\
             {bin} results {q_out} --log-every 60{partial}\n\
             exit \"$code\"\n"
        );
        let finish = format!(
            "#!/usr/bin/env bash\n\
             # The final job of sweep '{name}': runs after every array task (afterany), checks\n\
             # the dataset, merges its files and makes the results (aggregate tables, plots,\n\
             # report.html), stopping at the first step that fails. It exits with status's code\n\
             # (10: some replicas failed; their results are made from the done ones).\n\
             # `compact` first finishes what killed shards left and repairs damaged metadata.{partial}\n\
             set -euo pipefail\n\
             {finish_cmds}",
            name = self.name,
            partial = if self.allow_partial {
                " Partial: makes the results of what finished."
            } else {
                " Fails while replicas are pending or damaged."
            }
        );
        let mut res = vec![format!("--cpus-per-task={}", self.cpus_per_task)];
        for (flag, v) in [
            ("time", &self.time),
            ("mem", &self.mem),
            ("partition", &self.partition),
            ("account", &self.account),
        ] {
            if let Some(v) = v {
                res.push(format!("--{flag}={v}"));
            }
        }
        let res: Vec<String> = res.iter().map(|r| quote(r)).collect();
        let mut fin = vec!["--cpus-per-task=1".to_string()];
        for (flag, v) in [
            ("time", &self.time),
            ("partition", &self.partition),
            ("account", &self.account),
        ] {
            if let Some(v) = v {
                fin.push(format!("--{flag}={v}"));
            }
        }
        let fin: Vec<String> = fin.iter().map(|r| quote(r)).collect();
        // Slurm expands % in file names: a literal % is %%
        let log = |f: &str| quote(&format!("--output={}/{f}", logs.replace('%', "%%")));
        let submit = format!(
            "#!/usr/bin/env bash\n\
             # Submits sweep '{name}': an array of {n} shards, then the final job after every\n\
             # task. Running it again finishes what is missing (finished replicas are skipped).\n\
             set -euo pipefail\n\
             mkdir -p -- {q_logs}\n\
             array=$(sbatch --parsable --array=0-{last} {job} {res} {alog} {array_sh})\n\
             array=${{array%%;*}}\n\
             final=$(sbatch --parsable --dependency=afterany:\"$array\" {fjob} {fin} {flog} {finish_sh})\n\
             final=${{final%%;*}}\n\
             echo \"softgrain: array job $array ({n} shards) and final job $final; logs in \"{q_logs}\n",
            name = self.name,
            last = n - 1,
            job = quote(&format!("--job-name=softgrain-{}", self.name)),
            fjob = quote(&format!("--job-name=softgrain-{}-final", self.name)),
            res = res.join(" "),
            fin = fin.join(" "),
            q_logs = quote(&logs),
            alog = log("shard-%A_%a.log"),
            flog = log("final-%j.log"),
            array_sh = quote(&text(&dir.join("array.sh"), "the array script")?),
            finish_sh = quote(&text(&dir.join("finish.sh"), "the final script")?),
        );
        Ok([
            ("array.sh".into(), array),
            ("finish.sh".into(), finish),
            ("submit.sh".into(), submit),
        ])
    }
}

/// A job name from a sweep name: letters, digits, `-`, `_`, `.` (others become `_`).
pub fn job_name(sweep: &str) -> String {
    let s: String = sweep
        .chars()
        .take(64)
        .map(|c| {
            if c.is_ascii_alphanumeric() || "-_.".contains(c) {
                c
            } else {
                '_'
            }
        })
        .collect();
    if s.is_empty() { "sweep".into() } else { s }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::collections::HashMap;

    fn env(pairs: &[(&str, &str)]) -> impl Fn(&str) -> Option<String> {
        let m: HashMap<String, String> = pairs
            .iter()
            .map(|(k, v)| (k.to_string(), v.to_string()))
            .collect();
        move |k| m.get(k).cloned()
    }

    fn array(
        id: usize,
        count: usize,
        min: usize,
        max: usize,
        step: usize,
    ) -> Vec<(String, String)> {
        vec![
            ("SLURM_ARRAY_TASK_ID".into(), id.to_string()),
            ("SLURM_ARRAY_TASK_COUNT".into(), count.to_string()),
            ("SLURM_ARRAY_TASK_MIN".into(), min.to_string()),
            ("SLURM_ARRAY_TASK_MAX".into(), max.to_string()),
            ("SLURM_ARRAY_TASK_STEP".into(), step.to_string()),
        ]
    }

    fn shard(v: &[(String, String)], expect: Option<usize>) -> Result<Option<(usize, usize)>> {
        let pairs: Vec<(&str, &str)> = v.iter().map(|(a, b)| (a.as_str(), b.as_str())).collect();
        shard_from_env(env(&pairs), expect)
    }

    #[test]
    fn every_shard_of_a_range_runs_once() {
        // --array=1-4, --array=0-6:2, --array=0-3: shards 0..4 of 4 each
        for (min, max, step) in [(1, 4, 1), (0, 6, 2), (0, 3, 1), (5, 20, 5)] {
            let mut got: Vec<usize> = (min..=max)
                .step_by(step)
                .map(|id| {
                    shard(&array(id, 4, min, max, step), Some(4))
                        .unwrap()
                        .unwrap()
                })
                .map(|(i, n)| {
                    assert_eq!(n, 4);
                    i
                })
                .collect();
            got.sort();
            assert_eq!(got, vec![0, 1, 2, 3], "{min}-{max}:{step}");
        }
    }

    #[test]
    fn arrays_that_would_skip_shards_are_refused() {
        // a list 0,2,5: count 3, min 0, max 5, step 1
        let e = shard(&array(2, 3, 0, 5, 1), None).unwrap_err().to_string();
        assert!(e.contains("gaps"), "{e}");
        // the scripts were written for 4 shards, the array has 2
        let e = shard(&array(1, 2, 0, 1, 1), Some(4))
            .unwrap_err()
            .to_string();
        assert!(e.contains("--array=0-3"), "{e}");
        // an id off the step
        assert!(shard(&array(1, 4, 0, 6, 2), None).is_err());
        // a task id without the count is not "every replica"
        let e = shard_from_env(env(&[("SLURM_ARRAY_TASK_ID", "1")]), None)
            .unwrap_err()
            .to_string();
        assert!(e.contains("SLURM_ARRAY_TASK_COUNT"), "{e}");
        assert!(shard_from_env(env(&[("SLURM_ARRAY_TASK_ID", "x")]), None).is_err());
        // outside an array: no shard, unless the scripts' shard count says there must be one
        assert_eq!(shard_from_env(env(&[]), None).unwrap(), None);
        assert!(shard_from_env(env(&[]), Some(3)).is_err());
    }

    #[test]
    fn threads_follow_the_cpus_of_the_task() {
        assert_eq!(threads_from_env(env(&[])).unwrap(), None);
        assert_eq!(
            threads_from_env(env(&[("SLURM_CPUS_PER_TASK", "8")])).unwrap(),
            Some(8)
        );
        assert!(threads_from_env(env(&[("SLURM_CPUS_PER_TASK", "0")])).is_err());
        assert!(threads_from_env(env(&[("SLURM_CPUS_PER_TASK", "lots")])).is_err());
    }

    #[test]
    fn the_final_job_stops_at_the_first_failing_step() {
        // a stand-in binary that logs its command and fails at `compact --merge`
        let d = std::env::temp_dir().join(format!("softgrain-finish-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        std::fs::create_dir_all(d.join("slurm")).unwrap();
        let log = d.join("log");
        let fake = d.join("fake");
        std::fs::write(
            &fake,
            format!(
                "#!/bin/sh\necho \"$1 $3\" >> {}\n[ \"$1 $3\" = \"compact --merge\" ] && exit 1\nexit 0\n",
                quote(log.to_str().unwrap())
            ),
        )
        .unwrap();
        use std::os::unix::fs::PermissionsExt;
        std::fs::set_permissions(&fake, std::fs::Permissions::from_mode(0o755)).unwrap();
        for partial in [false, true] {
            let job = SlurmJob {
                out: d.clone(),
                bin: fake.clone(),
                shards: 2,
                cpus_per_task: 1,
                time: None,
                mem: None,
                partition: None,
                account: None,
                allow_partial: partial,
                name: "t".into(),
            };
            let scripts = job.scripts().unwrap();
            let finish = &scripts.iter().find(|(n, _)| n == "finish.sh").unwrap().1;
            let _ = std::fs::remove_file(&log);
            let st = std::process::Command::new("bash")
                .arg("-c")
                .arg(finish)
                .status()
                .unwrap();
            assert!(
                !st.success(),
                "partial {partial}: a failed merge must fail the job"
            );
            let ran = std::fs::read_to_string(&log).unwrap();
            let steps: Vec<&str> = ran.lines().map(|l| l.split(' ').next().unwrap()).collect();
            assert_eq!(
                steps,
                ["compact", "status", "compact"],
                "partial {partial}: {ran}"
            );
        }
        let _ = std::fs::remove_dir_all(d);
    }

    #[test]
    fn quoting_survives_the_shell() {
        for s in [
            "plain",
            "x'; touch INJECTED; '",
            "a b\tc\nd",
            "$(touch X) `touch Y` $HOME \\ \" ' ''",
            "",
        ] {
            let out = std::process::Command::new("sh")
                .arg("-c")
                .arg(format!("printf %s {}", quote(s)))
                .output()
                .unwrap();
            assert_eq!(String::from_utf8(out.stdout).unwrap(), s);
        }
    }
}
