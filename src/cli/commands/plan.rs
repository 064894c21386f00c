//! `softgrain plan`: a sweep's grid, cost and records without running it.

use super::*;
use crate::cli::args::PlanArgs;
use crate::progress::escape_controls;
use anyhow::Result;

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
