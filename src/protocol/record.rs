//! Records: every state the protocol reaches is observed, counted in the replica's summary and
//! handed to the caller at once, so that records stream and survive a later failure.

use super::state::Runner;
use super::{ReplicaSummary, Stage, StepRecord, deviatoric_pressure};
use crate::math::Real;
use crate::model::Packing;
use crate::observables::observe;
use crate::relax::StopReason;
use std::collections::BTreeSet;

/// What a record gives the moduli: the mean wall pressure, the deviatoric wall pressure and
/// the contacting pairs.
pub(super) type Response = (Real, Real, BTreeSet<(u32, u32)>);

/// The replica's summary and the caller's callback.
pub(super) struct Recorder<F: FnMut(&StepRecord, &Packing)> {
    pub(super) on_record: F,
    pub(super) summary: ReplicaSummary,
}

impl<F: FnMut(&StepRecord, &Packing)> Recorder<F> {
    /// Observes the runner's state as the next record of `stage`, counts it (and an
    /// unconverged relaxation) and hands it on.
    pub(super) fn emit(
        &mut self,
        r: &mut Runner,
        stage: Stage,
        p_l0: Real,
        stop: StopReason,
        steps: u64,
    ) -> Response {
        let obs = observe(r.scene, &r.pack, &mut r.ff, p_l0);
        if stop == StopReason::MaxSteps {
            self.summary.n_unconverged += 1;
        }
        let rec = StepRecord {
            step: self.summary.n_records,
            stage,
            p_l0,
            box_size: r.pack.box_size,
            box_shear: r.pack.box_shear,
            stop,
            relax_steps: steps,
            obs,
            channels: None,
        };
        self.summary.n_records += 1;
        (self.on_record)(&rec, &r.pack);
        let pairs: BTreeSet<(u32, u32)> = rec.obs.contacts.iter().map(|c| (c.i, c.j)).collect();
        (
            rec.obs.p_wall,
            deviatoric_pressure(&rec.obs, r.pack.sides()),
            pairs,
        )
    }
}
