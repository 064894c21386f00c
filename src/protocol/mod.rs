//! Protocols (MODEL.md section 5): inflation (quasi-static, finite or ramped), then the bulk and
//! shear moduli at the last pressure.
//!
//! [`run_replica`] is the one entry point: place the membranes, walk the pressure schedule,
//! relax (or ramp) to each pressure, check the state for bursts and tangles, observe, and hand
//! each [`StepRecord`] to a callback as soon as it exists, so that a caller can stream records and
//! keep everything finished even when a later step fails. A replica is a pure function of its
//! scene, protocol and relaxation parameters.
//!
//! The phases, one module each: [`state`] (the replica's packing and force field and the
//! relaxation steps on them), [`inflate`] (the schedule), [`moduli`] (compression and shear,
//! one routine), [`record`] (observing and handing on each record). This layer knows nothing
//! of files, sweeps or the command line.

mod inflate;
mod moduli;
mod record;
mod state;

use crate::forces::{ForceField, ForceParams};
use crate::math::Real;
use crate::model::Packing;
use crate::model::placement::{PlacementError, place};
use crate::observables::{Observation, observe};
use crate::params::SceneParams;
pub use crate::params::{Mode, ParamError, ProtocolParams};
use crate::relax::{RelaxParams, StopReason, damping_rate, md_step};
use moduli::Deformation;
use record::Recorder;
use state::Runner;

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

/// A fatal stop and the pressure it happened at.
type Fatal = (StopReason, Real);

/// Runs one replica; calls `on_record` with each finished record and the state it describes.
/// Fatal stops (burst, tangle, divergence) end the run and are reported in the summary; the
/// records emitted before them stand.
pub fn run_replica(
    scene: &SceneParams,
    protocol: &ProtocolParams,
    rp: &RelaxParams,
    on_record: impl FnMut(&StepRecord, &Packing),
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
    let mut rec = Recorder {
        on_record,
        summary: ReplicaSummary {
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
        },
    };
    if let Err((stop, p_l0)) = stages(&mut r, protocol, &mut rec) {
        rec.summary.stop = stop;
        rec.summary.failed_at_p_l0 = Some(p_l0);
    }
    let mut s = rec.summary;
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
    Ok(s)
}

/// Inflation, then the moduli the protocol asks for (after settling a ramped or finite
/// inflation at the last pressure).
fn stages<F: FnMut(&StepRecord, &Packing)>(
    r: &mut Runner,
    protocol: &ProtocolParams,
    rec: &mut Recorder<F>,
) -> Result<(), Fatal> {
    inflate::inflate(r, protocol, rec)?;
    let p_l0 = *protocol.schedule.last().expect("validated non-empty");
    if let Some(dl) = protocol.compress {
        r.set_pressure(p_l0);
        if let Some(stop) = r.settle(protocol.mode, p_l0, &mut rec.summary) {
            return Err((stop, p_l0));
        }
        let k = moduli::measure(r, Deformation::Compress, p_l0, dl, rec)?;
        let s = &mut rec.summary;
        s.bulk_modulus = Some(k.full);
        s.bulk_modulus_half = Some(k.half);
        s.bulk_contact_changes = Some(k.changes);
        s.bulk_flag = Some(BulkFlag::judge(k.full, k.half, k.changes));
    }
    if let Some(g) = protocol.shear {
        r.set_pressure(p_l0);
        if protocol.compress.is_none()
            && let Some(stop) = r.settle(protocol.mode, p_l0, &mut rec.summary)
        {
            return Err((stop, p_l0));
        }
        let m = moduli::measure(r, Deformation::Shear, p_l0, g, rec)?;
        let s = &mut rec.summary;
        s.shear_modulus = Some(m.full);
        s.shear_modulus_half = Some(m.half);
        s.shear_contact_changes = Some(m.changes);
        s.shear_flag = Some(BulkFlag::judge_with_floor(
            m.full,
            m.half,
            m.changes,
            BulkFlag::SHEAR_FLOOR * r.scene.eps_l0 / (2.0 * r.scene.r0),
        ));
    }
    Ok(())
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
