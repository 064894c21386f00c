//! One run of a variant: the last pressure relaxed from the seed's shared state, or (for the
//! points per membrane, which have no shared state) the whole schedule.

use super::variants::Job;
use crate::model::Packing;
use crate::params::{ProtocolParams, RelaxParams, SceneParams};
use crate::protocol::{StepRecord, relax_from, run_replica};
use std::time::Instant;

/// What one run gave: its last inflation record, how it ended, and its cost.
pub(super) struct Outcome {
    pub(super) last: Option<StepRecord>,
    pub(super) stop: String,
    pub(super) unconverged: u32,
    pub(super) point_steps: u64,
    /// Force evaluations (one per integration step) and the pressure steps they relaxed.
    pub(super) evals: u64,
    pub(super) pressures: u32,
    pub(super) wall_s: f64,
}

impl Outcome {
    /// A run that gave no record: why, and the seconds it took.
    fn failed(stop: String, wall_s: f64) -> Outcome {
        Outcome {
            last: None,
            stop,
            unconverged: 0,
            point_steps: 0,
            evals: 0,
            pressures: 0,
            wall_s,
        }
    }

    pub(super) fn evals_per_pressure(&self) -> f64 {
        if self.pressures == 0 {
            f64::NAN
        } else {
            self.evals as f64 / f64::from(self.pressures)
        }
    }
}

/// The last step only, from `start`.
pub(super) fn simulate_from(
    scene: &SceneParams,
    rp: &RelaxParams,
    start: &Packing,
    p_l0: f64,
) -> Outcome {
    let t = Instant::now();
    let mut pack = start.clone();
    let r = relax_from(scene, rp, &mut pack, p_l0);
    let wall_s = t.elapsed().as_secs_f64();
    match r {
        Ok(rec) => Outcome {
            stop: rec.stop.name().to_string(),
            unconverged: u32::from(rec.stop == crate::StopReason::MaxSteps),
            point_steps: rec.relax_steps * scene.n_total() as u64,
            evals: rec.relax_steps,
            pressures: 1,
            wall_s,
            last: Some(rec),
        },
        Err(e) => Outcome::failed(e.to_string(), wall_s),
    }
}

/// The state every restarted variant starts from: the schedule but its last pressure, relaxed
/// by `tight` (the placement when the schedule has one pressure).
pub(super) fn shared_start(
    scene: &SceneParams,
    proto: &ProtocolParams,
    tight: &RelaxParams,
) -> Option<Packing> {
    let n = proto.schedule.len();
    if n < 2 {
        return crate::model::placement::place(scene).ok();
    }
    let head = ProtocolParams {
        schedule: proto.schedule[..n - 1].into(),
        compress: None,
        ..proto.clone()
    };
    let mut last = None;
    let s = run_replica(scene, &head, tight, |_, p| last = Some(p.clone())).ok()?;
    (!s.stop.is_fatal()).then_some(last).flatten()
}

pub(super) fn simulate(scene: &SceneParams, proto: &ProtocolParams, rp: &RelaxParams) -> Outcome {
    let t = Instant::now();
    let mut last = None;
    let mut pressures = 0;
    let r = run_replica(scene, proto, rp, |rec, _| {
        if rec.stage == crate::Stage::Inflate {
            last = Some(rec.clone());
            pressures += 1;
        }
    });
    let wall_s = t.elapsed().as_secs_f64();
    match r {
        Ok(s) => Outcome {
            last,
            stop: s.stop.name().to_string(),
            unconverged: s.n_unconverged,
            point_steps: s.point_steps,
            evals: s.total_steps,
            pressures,
            wall_s,
        },
        Err(e) => Outcome::failed(e.to_string(), wall_s),
    }
}

/// Advances a meter by one when dropped (at every return of a run).
struct Tick<'a>(&'a crate::progress::Meter);

impl Drop for Tick<'_> {
    fn drop(&mut self) {
        self.0.inc(1);
    }
}

/// Runs `job` for `seed`: from `start` (the seed's shared state) where the job restarts, the
/// whole schedule where it does not.
pub(super) fn run(
    job: &Job,
    seed: u64,
    start: Option<&Packing>,
    p_last: f64,
    meter: &crate::progress::Meter,
) -> Outcome {
    let sc = SceneParams {
        seed,
        ..job.scene.clone()
    };
    let _done = Tick(meter);
    if !job.restart {
        return simulate(&sc, &job.protocol, &job.relax);
    }
    match start {
        Some(start) => simulate_from(&sc, &job.relax, start, p_last),
        None => Outcome::failed(
            "no shared start (the reference run failed before the last pressure)".into(),
            0.0,
        ),
    }
}
