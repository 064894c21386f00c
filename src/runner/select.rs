//! The start of a run: the directory checked, the writer's lock taken, the plan and the empty
//! tables written, what an interrupted run left repaired, damaged replicas (and with `force`
//! or `retry_failed` the chosen ones) taken out of their commits, and the replicas to run.

use super::{RunError, RunOptions, RunReport};
use crate::io::dataset::{check_owner, write_manifest, write_plan};
use crate::io::store::{self, Lock, ReplicaState, StoreState, Verify};
use crate::io::{DataTable, check_writable, git_commit};
use crate::sweep::{Plan, ReplicaJob};
use std::collections::BTreeSet;
use std::path::Path;

/// What a run works on: its lock (held while the session lives), the writer's commit, its
/// selection, what it runs, and the counts of the report so far.
pub(super) struct Session<'a> {
    _lock: Lock,
    /// The commit of this build.
    pub git: String,
    /// The replicas of this shard.
    pub selected: Vec<&'a ReplicaJob>,
    /// Those to run now, in plan order.
    pub todo: Vec<&'a ReplicaJob>,
    /// Planned, selected, skipped, failed before, orphans, damaged, recovered.
    pub report: RunReport,
}

/// Opens the run of `plan` into `opts.out`.
pub(super) fn open<'a>(plan: &'a Plan, opts: &RunOptions) -> Result<Session<'a>, RunError> {
    if let Some((i, n)) = opts.shard
        && (n == 0 || i >= n)
    {
        return Err(RunError::Shard { i, n });
    }
    let out = &opts.out;
    check_layout(out)?;
    check_owner(out, plan)?;
    let (si, sn) = opts.shard.unwrap_or((0, 1));
    let lock = Lock::acquire(out, plan, (si, sn))?;
    let git = git_commit();
    write_plan(out, plan, &git)?;
    store::write_empty_tables(out)?;
    let selected: Vec<&ReplicaJob> = plan.shard(si, sn).collect();
    let mine: BTreeSet<&str> = selected.iter().map(|j| j.id.as_str()).collect();
    // this writer's own lock is one of the live writers
    let others_live = store::live_writers(out).len() > 1;
    let recovered = store::recover(out, &mine, !others_live)?;
    let mut state = store::scan(out, plan, Verify::Full)?;
    let (damaged, kept_damaged) = redo_damaged(out, &state, &selected, &mine, others_live)?;
    let retried = redo_chosen(out, &state, &selected, &mine, opts)?;
    if damaged > 0 || opts.force || retried || !state.damaged_commits.is_empty() {
        state = store::scan(out, plan, Verify::Quick)?;
    }
    let finished = |j: &ReplicaJob| {
        matches!(
            state.replicas.get(&j.id),
            Some(ReplicaState::Staged { .. } | ReplicaState::Committed { .. })
        )
    };
    let todo: Vec<&ReplicaJob> = selected
        .iter()
        .copied()
        .filter(|j| !finished(j) && !kept_damaged.contains(&j.id))
        .collect();
    let report = RunReport {
        planned: plan.replicas.len(),
        selected: selected.len(),
        skipped: selected.len() - todo.len(),
        failed_before: failed_before(&selected, &todo, &state),
        orphans: state.orphans,
        damaged,
        recovered,
        ..Default::default()
    };
    write_manifest(out, plan, &state, &git)?;
    Ok(Session {
        _lock: lock,
        git,
        selected,
        todo,
        report,
    })
}

/// Every directory of the layout is a directory, and the ones a run writes are writable.
fn check_layout(out: &Path) -> Result<(), RunError> {
    for d in store::layout_dirs(out) {
        store::check_dir(&d)?;
    }
    for d in ["_staging", "_commits", "_locks"]
        .iter()
        .map(|d| out.join(d))
        .chain(
            DataTable::ALL
                .iter()
                .map(|t| out.join("data").join(t.name())),
        )
    {
        check_writable(&d).map_err(|source| RunError::Unwritable {
            dir: out.to_path_buf(),
            source,
        })?;
    }
    Ok(())
}

/// Damaged replicas of this selection run again: a damaged staged copy is dropped; the intact
/// replicas of a damaged commit are re-staged and the commit removed (when no other writer
/// could be reading its replicas). Returns the damaged replicas of the selection and those
/// left in a commit another writer may be reading.
fn redo_damaged(
    out: &Path,
    state: &StoreState,
    selected: &[&ReplicaJob],
    mine: &BTreeSet<&str>,
    others_live: bool,
) -> Result<(usize, BTreeSet<String>), RunError> {
    let mut kept: BTreeSet<String> = BTreeSet::new();
    for stem in &state.damaged_commits {
        let c = &state.commits[stem];
        if !others_live
            || c.replicas
                .iter()
                .all(|r| mine.contains(r.replica_id.as_str()))
        {
            store::salvage(out, c)?;
        } else {
            // another writer may be reading it: leave it, and its damaged replicas, for later
            kept.extend(c.replicas.iter().map(|r| r.replica_id.clone()));
        }
    }
    let mut damaged = 0;
    for j in selected {
        if matches!(
            state.replicas.get(&j.id),
            Some(ReplicaState::Damaged { .. })
        ) {
            damaged += 1;
            if !kept.contains(&j.id) {
                // a damaged staged copy is dropped (a committed one went with its commit)
                store::unstage(out, &j.id);
            }
        }
    }
    Ok((damaged, kept))
}

/// With `force`, every replica of the selection; with `retry_failed`, its failed ones: taken
/// out of their commits (the others of those commits are staged again) and unstaged. Returns
/// whether failed replicas are retried.
fn redo_chosen(
    out: &Path,
    state: &StoreState,
    selected: &[&ReplicaJob],
    mine: &BTreeSet<&str>,
    opts: &RunOptions,
) -> Result<bool, RunError> {
    if opts.force {
        for c in state.commits.values() {
            if c.replicas
                .iter()
                .any(|r| mine.contains(r.replica_id.as_str()))
            {
                store::salvage(out, c)?;
            }
        }
        for j in selected {
            store::unstage(out, &j.id);
        }
    }
    let failed_ids: BTreeSet<&str> = selected
        .iter()
        .filter(|j| state.replicas.get(&j.id).and_then(|s| s.status()) == Some("failed"))
        .map(|j| j.id.as_str())
        .collect();
    let retry = opts.retry_failed && !opts.force && !failed_ids.is_empty();
    if retry {
        for c in state.commits.values() {
            if c.replicas
                .iter()
                .any(|r| failed_ids.contains(r.replica_id.as_str()))
            {
                store::salvage(out, c)?;
            }
        }
        for id in &failed_ids {
            store::unstage(out, id);
        }
    }
    Ok(retry)
}

/// Replicas of `selected` not to run now that are written with status failed.
fn failed_before(selected: &[&ReplicaJob], todo: &[&ReplicaJob], state: &StoreState) -> usize {
    let run: BTreeSet<&str> = todo.iter().map(|j| j.id.as_str()).collect();
    selected
        .iter()
        .filter(|j| !run.contains(j.id.as_str()))
        .filter(|j| state.replicas.get(&j.id).and_then(|s| s.status()) == Some("failed"))
        .count()
}
