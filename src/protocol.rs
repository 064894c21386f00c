//! Protocols (MODEL.md section 5): inflation, quasi-static or ramped, and compression.
//!
//! [`run_replica`] is the one entry point: place the membranes, walk the pressure schedule,
//! relax (or ramp) to each pressure, check the state for bursts and tangles, observe, and hand
//! each [`StepRecord`] to a callback as soon as it exists, so that a caller can stream records and
//! keep everything finished even when a later step fails. A replica is a pure function of its
//! scene, protocol and relaxation parameters.

use crate::forces::{ForceField, ForceParams};
use crate::math::Real;
use crate::model::Packing;
use crate::model::placement::{PlacementError, place};
use crate::observables::{Observation, observe};
use crate::params::SceneParams;
pub use crate::params::{Mode, ParamError, ProtocolParams};
use crate::relax::{
    RelaxContext, RelaxParams, StopReason, damped_step, damping_rate, md_step, relax, relax_budget,
};
use crate::topology::find_tangle;

crate::choice! {
    /// Which part of the protocol a record belongs to.
    Stage {
        /// The inflation schedule.
        Inflate = "inflate",
        /// Compression at the last pressure (box L(1 +- dL/L)).
        Compress = "compress",
        /// Pure shear at the last pressure (box L(1 +- g/2) x L/(1 +- g/2)).
        Shear = "shear",
    }
}

/// One recorded step.
#[derive(Clone, Debug, PartialEq)]
pub struct StepRecord {
    /// Position in the record sequence (0, 1, ...).
    pub step: u32,
    /// Inflation or compression.
    pub stage: Stage,
    /// Pressure force P*l0.
    pub p_l0: Real,
    /// Box side at this record.
    pub box_size: Real,
    /// Pure-shear factor s of the box at this record (sides L s and L / s; 1: square).
    pub box_shear: Real,
    /// Why the relaxation (or ramp segment) stopped.
    pub stop: StopReason,
    /// Integration steps spent reaching this record.
    pub relax_steps: u64,
    /// Measurements.
    pub obs: Observation,
    /// The open channels of the state, when a sweep asks for them (filled in by the runner).
    pub channels: Option<crate::channels::Channels>,
}

/// How a replica ended.
#[derive(Clone, Debug, PartialEq)]
pub struct ReplicaSummary {
    /// `Converged` when every relaxation converged; `MaxSteps` when some ran out of
    /// `relax.max_steps`; `Ramped` for a completed ramp, `Budget` for completed finite
    /// relaxation; otherwise the fatal reason that ended the run.
    pub stop: StopReason,
    /// Records emitted.
    pub n_records: u32,
    /// Relaxations that ran out of steps.
    pub n_unconverged: u32,
    /// Integration steps in total.
    pub total_steps: u64,
    /// Point-steps (integration steps times points).
    pub point_steps: u64,
    /// Pressure at which a fatal stop happened.
    pub failed_at_p_l0: Option<Real>,
    /// Bulk modulus K = -V dp_w/dV from the compression protocol, at the strain dL/L.
    pub bulk_modulus: Option<Real>,
    /// The same at half the strain.
    pub bulk_modulus_half: Option<Real>,
    /// Membrane pairs in contact at one end of the strain step and not at the other.
    pub bulk_contact_changes: Option<u32>,
    /// Whether K can be trusted.
    pub bulk_flag: Option<BulkFlag>,
    /// Shear modulus G from the pure-shear protocol, at the strain g.
    pub shear_modulus: Option<Real>,
    /// The same at half the strain.
    pub shear_modulus_half: Option<Real>,
    /// Membrane pairs in contact at one end of the shear step and not at the other.
    pub shear_contact_changes: Option<u32>,
    /// Whether G can be trusted.
    pub shear_flag: Option<BulkFlag>,
}

crate::choice! {
    /// Whether a bulk modulus measures the linear response of one packing.
    BulkFlag {
        /// Linear (the two strains agree) with the same contacts at both ends.
        Ok = "ok",
        /// The contact network changed across the strain step: a rearrangement, not elasticity.
        Rearranged = "rearranged",
        /// The two strains disagree by more than [`BulkFlag::LINEAR_TOLERANCE`].
        Nonlinear = "nonlinear",
    }
}

impl BulkFlag {
    /// Largest relative difference of K at the strain and at half of it that still counts as
    /// linear.
    pub const LINEAR_TOLERANCE: Real = 0.1;

    /// The flag of K measured at a strain (`k`) and at half of it (`k_half`), with `changes`
    /// contact changes across the step.
    pub fn judge(k: Real, k_half: Real, changes: u32) -> BulkFlag {
        BulkFlag::judge_with_floor(k, k_half, changes, 0.0)
    }

    /// Largest difference of G at the strain and at half of it, as a fraction of the bulk scale
    /// E / (2 r0), that still counts as linear when G itself is that small: G near zero (the
    /// free energy's prediction) is measured to that resolution, not to 10% of itself.
    pub const SHEAR_FLOOR: Real = 0.01;

    /// [`BulkFlag::judge`] with an absolute `floor`: linear when the two moduli differ by at
    /// most 10% of the smaller strain's, or by at most `floor`.
    pub fn judge_with_floor(k: Real, k_half: Real, changes: u32, floor: Real) -> BulkFlag {
        let d = (k - k_half).abs();
        if changes > 0 {
            BulkFlag::Rearranged
        } else if !(d <= BulkFlag::LINEAR_TOLERANCE * k_half.abs() || d <= floor) {
            BulkFlag::Nonlinear
        } else {
            BulkFlag::Ok
        }
    }
}

/// Why a replica could not start.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum SimError {
    /// A parameter out of range.
    #[error("invalid parameter {0}")]
    Param(#[from] ParamError),
    /// No initial placement.
    #[error(transparent)]
    Placement(#[from] PlacementError),
}

struct Runner<'a> {
    scene: &'a SceneParams,
    rp: &'a RelaxParams,
    pack: Packing,
    ff: ForceField,
    dt_md: Real,
    gamma: Real,
    total_steps: u64,
}

impl Runner<'_> {
    fn ctx(&self, p_l0: Real) -> RelaxContext {
        let scale = p_l0.max(1e-3 * self.scene.eps_l0);
        RelaxContext {
            mass: self.scene.mass,
            dt_md: self.dt_md,
            tol_abs: self.rp.tol * scale,
            gamma: self.gamma,
        }
    }

    fn set_pressure(&mut self, p_l0: Real) {
        self.ff.params.p = p_l0 / self.scene.l0();
    }

    fn burst_check(&self, p_l0: Real) -> Option<StopReason> {
        let pb = self.scene.burst_p_l0()?;
        (p_l0 >= pb).then(|| {
            StopReason::Burst(format!(
                "P*l0 = {p_l0} is at or beyond the burst pressure 2 eps tan(pi/n) * l0 = {pb:.6} of law 'area'"
            ))
        })
    }

    /// Relax at the current pressure, then check topology.
    fn relax_here(&mut self, p_l0: Real) -> (StopReason, u64) {
        let ctx = self.ctx(p_l0);
        let out = relax(&mut self.pack, &mut self.ff, self.rp, ctx);
        self.total_steps += out.steps;
        (self.after(out.stop), out.steps)
    }

    /// Finite relaxation at the current pressure (at most `budget` steps), then check topology.
    fn relax_budget_here(&mut self, p_l0: Real, budget: u64) -> (StopReason, u64) {
        let ctx = self.ctx(p_l0);
        let out = relax_budget(&mut self.pack, &mut self.ff, self.rp, ctx, budget);
        self.total_steps += out.steps;
        (self.after(out.stop), out.steps)
    }

    /// Before the compression or shear protocol: a ramped or finite inflation ends out of
    /// balance, and the moduli are the linear response of a relaxed packing, so relax fully at
    /// the last pressure first (a quasi-static inflation is relaxed already). Returns a fatal
    /// stop; a relaxation that runs out of `relax.max_steps` counts as unconverged.
    fn settle(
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

    fn after(&self, stop: StopReason) -> StopReason {
        if stop.is_fatal() {
            return stop;
        }
        match find_tangle(&self.pack) {
            Some(t) => StopReason::Tangled(t.to_string()),
            None => stop,
        }
    }

    /// Damped dynamics from `p_from` to `p_to` at the ramp rate.
    fn ramp(&mut self, p_from: Real, p_to: Real, rate: Real) -> (StopReason, u64) {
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

/// The force field of `scene` (with the law of each membrane pair under friction `mixed`).
pub fn scene_force_field(scene: &SceneParams, fp: ForceParams, skin: Real) -> ForceField {
    let mut ff = ForceField::new(fp, skin);
    if scene.friction == crate::params::Friction::Mixed {
        ff.set_mixed_laws(crate::forces::MixedLaws::of_scene(scene));
    }
    ff
}

/// One quasi-static step from a given state: relaxes `pack` at `p_l0` exactly as a replica's
/// step does (force field, tolerance scale, topology check) and measures it. For studies that
/// restart several relaxers from one shared state (`softgrain accuracy`); `pack` is left
/// relaxed.
pub fn relax_from(
    scene: &SceneParams,
    rp: &RelaxParams,
    pack: &mut Packing,
    p_l0: Real,
) -> Result<StepRecord, SimError> {
    scene.validate()?;
    rp.validate()?;
    let mut r = Runner {
        scene,
        rp,
        pack: pack.clone(),
        ff: scene_force_field(
            scene,
            ForceParams {
                box_shear: pack.box_shear,
                ..ForceParams::new(scene, p_l0)
            },
            rp.skin * scene.dc(),
        ),
        dt_md: md_step(rp.dt_frac, scene.mass, scene.k_max()),
        gamma: damping_rate(rp, scene.mass, scene.k_max()),
        total_steps: 0,
    };
    let (stop, steps) = r.relax_here(p_l0);
    let obs = observe(scene, &r.pack, &mut r.ff, p_l0);
    *pack = r.pack;
    Ok(StepRecord {
        step: 0,
        stage: Stage::Inflate,
        p_l0,
        box_size: pack.box_size,
        box_shear: pack.box_shear,
        stop,
        relax_steps: steps,
        obs,
        channels: None,
    })
}

/// Runs one replica; calls `on_record` with each finished record and the state it describes.
/// Fatal stops (burst, tangle, divergence) end the run and are reported in the summary; the
/// records emitted before them stand.
pub fn run_replica(
    scene: &SceneParams,
    protocol: &ProtocolParams,
    rp: &RelaxParams,
    mut on_record: impl FnMut(&StepRecord, &Packing),
) -> Result<ReplicaSummary, SimError> {
    scene.validate()?;
    protocol.validate()?;
    rp.validate()?;
    crate::params::check_ramp(scene, protocol, rp)?;
    let pack = place(scene)?;
    let fp = ForceParams::new(scene, protocol.schedule[0]);
    let dt_md = md_step(rp.dt_frac, scene.mass, scene.k_max());
    let mut r = Runner {
        scene,
        rp,
        pack,
        ff: scene_force_field(scene, fp, rp.skin * scene.dc()),
        dt_md,
        gamma: damping_rate(rp, scene.mass, scene.k_max()),
        total_steps: 0,
    };
    let mut summary = ReplicaSummary {
        stop: StopReason::Converged,
        n_records: 0,
        n_unconverged: 0,
        total_steps: 0,
        point_steps: 0,
        failed_at_p_l0: None,
        bulk_modulus: None,
        bulk_modulus_half: None,
        bulk_contact_changes: None,
        bulk_flag: None,
        shear_modulus: None,
        shear_modulus_half: None,
        shear_contact_changes: None,
        shear_flag: None,
    };
    let mut emit = |r: &mut Runner,
                    stage: Stage,
                    p_l0: Real,
                    stop: StopReason,
                    steps: u64,
                    summary: &mut ReplicaSummary| {
        let obs = observe(r.scene, &r.pack, &mut r.ff, p_l0);
        if stop == StopReason::MaxSteps {
            summary.n_unconverged += 1;
        }
        let rec = StepRecord {
            step: summary.n_records,
            stage,
            p_l0,
            box_size: r.pack.box_size,
            box_shear: r.pack.box_shear,
            stop,
            relax_steps: steps,
            obs,
            channels: None,
        };
        summary.n_records += 1;
        on_record(&rec, &r.pack);
        let pairs: std::collections::BTreeSet<(u32, u32)> =
            rec.obs.contacts.iter().map(|c| (c.i, c.j)).collect();
        (
            rec.obs.p_wall,
            deviatoric_pressure(&rec.obs, r.pack.sides()),
            pairs,
        )
    };
    let finish = |r: &Runner, mut s: ReplicaSummary| {
        s.total_steps = r.total_steps;
        s.point_steps = r.total_steps * scene.n_total() as u64;
        if !s.stop.is_fatal() {
            s.stop = match (protocol.mode, s.n_unconverged) {
                (_, k) if k > 0 => StopReason::MaxSteps,
                (Mode::Ramped, _) => StopReason::Ramped,
                (Mode::Finite, _) => StopReason::Budget,
                _ => StopReason::Converged,
            };
        }
        s
    };
    let mut prev_p = protocol.schedule[0];
    for (k, &p_l0) in protocol.schedule.iter().enumerate() {
        if let Some(b) = r.burst_check(p_l0) {
            summary.stop = b;
            summary.failed_at_p_l0 = Some(p_l0);
            return Ok(finish(&r, summary));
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
            summary.stop = stop;
            summary.failed_at_p_l0 = Some(p_l0);
            return Ok(finish(&r, summary));
        }
        emit(&mut r, Stage::Inflate, p_l0, stop, steps, &mut summary);
    }
    if let Some(dl) = protocol.compress {
        let p_l0 = *protocol.schedule.last().expect("validated non-empty");
        r.set_pressure(p_l0);
        if let Some(stop) = r.settle(protocol.mode, p_l0, &mut summary) {
            summary.stop = stop;
            summary.failed_at_p_l0 = Some(p_l0);
            return Ok(finish(&r, summary));
        }
        let base = r.pack.clone();
        let l = scene.box_size;
        // K at the strain dL/L and at half of it: two central differences, so that a response
        // that is not linear over the step shows; and the contacts at the two ends of the
        // larger step, so that a rearrangement inside it shows
        let mut k = [0.0; 2];
        let mut ends = Vec::new();
        for (e, strain) in [dl, 0.5 * dl].into_iter().enumerate() {
            let mut pw = [0.0; 2];
            for (i, sign) in [-1.0, 1.0].into_iter().enumerate() {
                r.pack = base.clone();
                r.pack.rescale_box(l * (1.0 + sign * strain));
                r.ff.params.box_size = r.pack.box_size;
                let (stop, steps) = r.relax_here(p_l0);
                if stop.is_fatal() {
                    summary.stop = stop;
                    summary.failed_at_p_l0 = Some(p_l0);
                    return Ok(finish(&r, summary));
                }
                let (p, _, pairs) = emit(&mut r, Stage::Compress, p_l0, stop, steps, &mut summary);
                pw[i] = p;
                if e == 0 {
                    ends.push(pairs);
                }
            }
            let (lm, lp) = (l * (1.0 - strain), l * (1.0 + strain));
            k[e] = -(l * l) * (pw[1] - pw[0]) / (lp * lp - lm * lm);
        }
        let changes = ends[0].symmetric_difference(&ends[1]).count() as u32;
        summary.bulk_modulus = Some(k[0]);
        summary.bulk_modulus_half = Some(k[1]);
        summary.bulk_contact_changes = Some(changes);
        summary.bulk_flag = Some(BulkFlag::judge(k[0], k[1], changes));
        r.pack = base;
        r.ff.params.box_size = l;
    }
    if let Some(g) = protocol.shear {
        let p_l0 = *protocol.schedule.last().expect("validated non-empty");
        r.set_pressure(p_l0);
        if protocol.compress.is_none()
            && let Some(stop) = r.settle(protocol.mode, p_l0, &mut summary)
        {
            summary.stop = stop;
            summary.failed_at_p_l0 = Some(p_l0);
            return Ok(finish(&r, summary));
        }
        let base = r.pack.clone();
        // G at the strain g and at half of it, each a central difference of the deviatoric
        // wall pressure over boxes L(1 -+ g/2) x L/(1 -+ g/2); contacts at the ends of the
        // larger step
        let mut modulus = [0.0; 2];
        let mut ends = Vec::new();
        for (e, strain) in [g, 0.5 * g].into_iter().enumerate() {
            let mut dev = [0.0; 2];
            let mut gamma = [0.0; 2];
            for (i, sign) in [-1.0, 1.0].into_iter().enumerate() {
                let s = 1.0 + sign * 0.5 * strain;
                r.pack = base.clone();
                r.pack.shear_box(s);
                r.ff.params.box_shear = s;
                let (stop, steps) = r.relax_here(p_l0);
                if stop.is_fatal() {
                    summary.stop = stop;
                    summary.failed_at_p_l0 = Some(p_l0);
                    return Ok(finish(&r, summary));
                }
                let (_, d, pairs) = emit(&mut r, Stage::Shear, p_l0, stop, steps, &mut summary);
                dev[i] = d;
                gamma[i] = shear_strain(s);
                if e == 0 {
                    ends.push(pairs);
                }
            }
            modulus[e] = (dev[1] - dev[0]) / (2.0 * (gamma[1] - gamma[0]));
        }
        let changes = ends[0].symmetric_difference(&ends[1]).count() as u32;
        summary.shear_modulus = Some(modulus[0]);
        summary.shear_modulus_half = Some(modulus[1]);
        summary.shear_contact_changes = Some(changes);
        summary.shear_flag = Some(BulkFlag::judge_with_floor(
            modulus[0],
            modulus[1],
            changes,
            BulkFlag::SHEAR_FLOOR * scene.eps_l0 / (2.0 * scene.r0),
        ));
        r.pack = base;
        r.ff.params.box_shear = 1.0;
    }
    Ok(finish(&r, summary))
}

/// The engineering shear strain `gamma = eps_xx - eps_yy = 2 ln s` of a box under pure shear
/// `s` (sides `L s`, `L / s`), about `g` for `s = 1 + g/2`.
pub fn shear_strain(s: Real) -> Real {
    2.0 * s.ln()
}

/// The deviatoric wall pressure `p_y - p_x` of a record in a box of sides `(L_x, L_y)`:
/// `p_x = (F_left + F_right) / (2 L_y)`, the normal force per length on the walls x = 0 and
/// x = L_x, and `p_y` the same on the other pair. In a linear solid `p_y - p_x = 2 G gamma`.
pub fn deviatoric_pressure(obs: &Observation, (lx, ly): (Real, Real)) -> Real {
    let px = (obs.f_wall_left + obs.f_wall_right) / (2.0 * ly);
    let py = (obs.f_wall_bottom + obs.f_wall_top) / (2.0 * lx);
    py - px
}
