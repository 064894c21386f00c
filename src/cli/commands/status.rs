//! `softgrain status` and `compact`: the state of a dataset and its compaction.

use crate::cli::args::{CompactArgs, StatusArgs};
use crate::cli::exit;
use crate::progress::escape_controls;
use anyhow::Result;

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
