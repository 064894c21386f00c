//! Inflation: the pressure schedule walked quasi-statically, with a finite budget per pressure,
//! or as a continuous ramp of damped dynamics.

use super::record::Recorder;
use super::state::Runner;
use super::{Fatal, Mode, ProtocolParams, Stage, StepRecord};
use crate::math::Real;
use crate::model::Packing;
use crate::relax::{StopReason, damped_step};

/// Walks the schedule, one record per pressure; the first fatal stop ends it.
pub(super) fn inflate<F: FnMut(&StepRecord, &Packing)>(
    r: &mut Runner,
    protocol: &ProtocolParams,
    rec: &mut Recorder<F>,
) -> Result<(), Fatal> {
    let mut prev_p = protocol.schedule[0];
    for (k, &p_l0) in protocol.schedule.iter().enumerate() {
        if let Some(b) = r.burst_check(p_l0) {
            return Err((b, p_l0));
        }
        let (stop, steps) = match (protocol.mode, protocol.budget) {
            (Mode::Ramped, _) if k > 0 => r.ramp(prev_p, p_l0, protocol.rate),
            (Mode::Finite, Some(budget)) => {
                r.set_pressure(p_l0);
                r.relax_budget_here(p_l0, budget)
            }
            _ => {
                r.set_pressure(p_l0);
                r.relax_here(p_l0)
            }
        };
        prev_p = p_l0;
        if stop.is_fatal() {
            return Err((stop, p_l0));
        }
        rec.emit(r, Stage::Inflate, p_l0, stop, steps);
    }
    Ok(())
}

impl Runner<'_> {
    /// Damped dynamics from `p_from` to `p_to` at the ramp rate.
    pub(super) fn ramp(&mut self, p_from: Real, p_to: Real, rate: Real) -> (StopReason, u64) {
        let nsteps = (((p_to - p_from) / (rate * self.dt_md)).ceil() as u64).max(1);
        self.ff.compute(&self.pack.pos, &mut self.pack.force);
        for s in 1..=nsteps {
            let p = p_from + (p_to - p_from) * s as Real / nsteps as Real;
            if let Some(b) = self.burst_check(p) {
                self.total_steps += s;
                return (b, s);
            }
            self.set_pressure(p);
            damped_step(
                &mut self.pack,
                &mut self.ff,
                self.dt_md,
                self.gamma,
                self.scene.mass,
            );
            if s % 256 == 0 || s == nsteps {
                let fmax = crate::relax::max_force(&self.pack.force);
                if !fmax.is_finite() {
                    self.total_steps += s;
                    return (
                        StopReason::Diverged(format!("non-finite force during ramp at P*l0 = {p}")),
                        s,
                    );
                }
            }
        }
        self.total_steps += nsteps;
        (self.after(StopReason::Ramped), nsteps)
    }
}
