//! The order in which replicas start and the worker threads that run them. The order of work
//! never reaches the data.

use super::{RunError, Schedule};
use crate::sweep::ReplicaJob;

/// Cost of a friction `zero` replica relative to a `high` one of the same scene: on the demo
/// sweep (`softgrain run`, mean wall_time_s of its replicas, 2026-12-18) 1.8 at E = 300 and 2.3
/// at E = 1000 (1.65 per point-step; zero needs more steps there).
const ZERO_FRICTION_COST: f64 = 2.0;

/// A relative cost estimate for scheduling the longest replicas first: points x recorded
/// pressures x steps per unit time (1/dt_md grows with sqrt(k_max / m)) x the relative cost per
/// replica of the friction type. On the demo sweep it orders the four kinds of replica as
/// their measured wall times do.
pub fn expected_cost(j: &ReplicaJob) -> f64 {
    let friction = match j.scene.friction {
        crate::Friction::Zero | crate::Friction::Mixed => ZERO_FRICTION_COST,
        crate::Friction::High => 1.0,
    };
    j.scene.n_total() as f64
        * j.protocol.schedule.len() as f64
        * (j.scene.k_max() / j.scene.mass).sqrt()
        / j.relax.dt_frac
        * friction
}

/// The replicas to run in the order they start: longest expected first, each worker taking
/// the next replica when it is free (greedy list scheduling), so that the expensive replicas
/// do not run alone at the end of a sweep; or plan order.
pub(super) fn queue<'a>(todo: &[&'a ReplicaJob], schedule: Schedule) -> Vec<&'a ReplicaJob> {
    let mut queue = todo.to_vec();
    if schedule == Schedule::LongestFirst {
        queue.sort_by(|a, b| {
            expected_cost(b)
                .total_cmp(&expected_cost(a))
                .then(a.index.cmp(&b.index))
        });
    }
    queue
}

/// Worker threads for `asked` (0: one per core).
pub(super) fn threads(asked: usize) -> usize {
    if asked == 0 {
        std::thread::available_parallelism()
            .map(|n| n.get())
            .unwrap_or(1)
    } else {
        asked
    }
}

/// The pool of `threads` workers.
pub(super) fn pool(threads: usize) -> Result<rayon::ThreadPool, RunError> {
    rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build()
        .map_err(|e| RunError::Pool {
            threads,
            message: e.to_string(),
        })
}
