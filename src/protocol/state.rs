//! A replica while it runs: its packing and force field, and the relaxation steps on them
//! (relax to balance, relax within a budget, settle before the moduli), each followed by the
//! topology check.

use crate::forces::ForceField;
use crate::math::Real;
use crate::model::Packing;
use crate::params::SceneParams;
use crate::protocol::{Mode, ReplicaSummary};
use crate::relax::{RelaxContext, RelaxParams, StopReason, relax, relax_budget};
use crate::topology::find_tangle;

/// The state of one replica.
pub(super) struct Runner<'a> {
    pub(super) scene: &'a SceneParams,
    pub(super) rp: &'a RelaxParams,
    pub(super) pack: Packing,
    pub(super) ff: ForceField,
    pub(super) dt_md: Real,
    pub(super) gamma: Real,
    pub(super) total_steps: u64,
}

impl Runner<'_> {
    pub(super) fn ctx(&self, p_l0: Real) -> RelaxContext {
        let scale = p_l0.max(1e-3 * self.scene.eps_l0);
        RelaxContext {
            mass: self.scene.mass,
            dt_md: self.dt_md,
            tol_abs: self.rp.tol * scale,
            gamma: self.gamma,
        }
    }

    pub(super) fn set_pressure(&mut self, p_l0: Real) {
        self.ff.params.p = p_l0 / self.scene.l0();
    }

    pub(super) fn burst_check(&self, p_l0: Real) -> Option<StopReason> {
        let pb = self.scene.burst_p_l0()?;
        (p_l0 >= pb).then(|| {
            StopReason::Burst(format!(
                "P*l0 = {p_l0} is at or beyond the burst pressure 2 eps tan(pi/n) * l0 = {pb:.6} of law 'area'"
            ))
        })
    }

    /// Relax at the current pressure, then check topology.
    pub(super) fn relax_here(&mut self, p_l0: Real) -> (StopReason, u64) {
        let ctx = self.ctx(p_l0);
        let out = relax(&mut self.pack, &mut self.ff, self.rp, ctx);
        self.total_steps += out.steps;
        (self.after(out.stop), out.steps)
    }

    /// Finite relaxation at the current pressure (at most `budget` steps), then check topology.
    pub(super) fn relax_budget_here(&mut self, p_l0: Real, budget: u64) -> (StopReason, u64) {
        let ctx = self.ctx(p_l0);
        let out = relax_budget(&mut self.pack, &mut self.ff, self.rp, ctx, budget);
        self.total_steps += out.steps;
        (self.after(out.stop), out.steps)
    }

    /// Before the compression or shear protocol: a ramped or finite inflation ends out of
    /// balance, and the moduli are the linear response of a relaxed packing, so relax fully at
    /// the last pressure first (a quasi-static inflation is relaxed already). Returns a fatal
    /// stop; a relaxation that runs out of `relax.max_steps` counts as unconverged.
    pub(super) fn settle(
        &mut self,
        mode: Mode,
        p_l0: Real,
        summary: &mut ReplicaSummary,
    ) -> Option<StopReason> {
        if mode == Mode::Quasistatic {
            return None;
        }
        let (stop, _) = self.relax_here(p_l0);
        if stop == StopReason::MaxSteps {
            summary.n_unconverged += 1;
        }
        stop.is_fatal().then_some(stop)
    }

    pub(super) fn after(&self, stop: StopReason) -> StopReason {
        if stop.is_fatal() {
            return stop;
        }
        match find_tangle(&self.pack) {
            Some(t) => StopReason::Tangled(t.to_string()),
            None => stop,
        }
    }
}
