//! The linear moduli at the last pressure, one routine for both: the packing is strained both
//! ways at the strain and at half of it, relaxed and recorded each time; the modulus is the
//! central difference of the response, and the contacts at the ends of the larger step tell a
//! rearrangement from elasticity.
//!
//! * Compression (`protocol.compress = dL/L`): boxes L(1 -+ dL/L), response the mean wall
//!   pressure, K = -L^2 (p(+) - p(-)) / (L+^2 - L-^2).
//! * Pure shear (`protocol.shear = g`): boxes L(1 -+ g/2) x L/(1 -+ g/2), response the
//!   deviatoric wall pressure, G = (dev(+) - dev(-)) / (2 (gamma(+) - gamma(-))).

use super::record::Recorder;
use super::state::Runner;
use super::{Fatal, Stage, StepRecord, shear_strain};
use crate::math::Real;
use crate::model::Packing;

/// How the box is strained.
#[derive(Clone, Copy, Debug)]
pub(super) enum Deformation {
    /// Both sides scaled: the bulk modulus.
    Compress,
    /// Pure shear: the shear modulus.
    Shear,
}

/// A modulus at the strain and at half of it, and the contact changes across the larger step.
pub(super) struct Measured {
    pub(super) full: Real,
    pub(super) half: Real,
    pub(super) changes: u32,
}

impl Deformation {
    fn stage(self) -> Stage {
        match self {
            Deformation::Compress => Stage::Compress,
            Deformation::Shear => Stage::Shear,
        }
    }

    /// Strains `r`'s packing (a copy of the base state) by `sign * strain`; returns the strain
    /// coordinate the modulus differentiates by (the box side, or the shear strain gamma).
    fn apply(self, r: &mut Runner, sign: Real, strain: Real) -> Real {
        match self {
            Deformation::Compress => {
                let l = r.scene.box_size;
                r.pack.rescale_box(l * (1.0 + sign * strain));
                r.ff.params.box_size = r.pack.box_size;
                l * (1.0 + sign * strain)
            }
            Deformation::Shear => {
                let s = 1.0 + sign * 0.5 * strain;
                r.pack.shear_box(s);
                r.ff.params.box_shear = s;
                shear_strain(s)
            }
        }
    }

    /// The modulus from the responses and strain coordinates at `-` and `+`.
    fn modulus(self, l: Real, response: [(Real, Real, Real); 2], strain: Real) -> Real {
        match self {
            Deformation::Compress => {
                let (lm, lp) = (l * (1.0 - strain), l * (1.0 + strain));
                -(l * l) * (response[1].0 - response[0].0) / (lp * lp - lm * lm)
            }
            Deformation::Shear => {
                (response[1].1 - response[0].1) / (2.0 * (response[1].2 - response[0].2))
            }
        }
    }

    /// Puts the box back to the base state's.
    fn undo(self, r: &mut Runner) {
        match self {
            Deformation::Compress => r.ff.params.box_size = r.scene.box_size,
            Deformation::Shear => r.ff.params.box_shear = 1.0,
        }
    }
}

/// Measures one modulus at `p_l0` with strain step `step`, from the runner's state (restored
/// afterwards); a fatal stop in any of the four relaxations ends it.
pub(super) fn measure<F: FnMut(&StepRecord, &Packing)>(
    r: &mut Runner,
    d: Deformation,
    p_l0: Real,
    step: Real,
    rec: &mut Recorder<F>,
) -> Result<Measured, Fatal> {
    let base = r.pack.clone();
    let l = r.scene.box_size;
    let mut m = [0.0; 2];
    let mut ends = Vec::new();
    for (e, strain) in [step, 0.5 * step].into_iter().enumerate() {
        // (mean wall pressure, deviatoric wall pressure, strain coordinate) at - and +
        let mut response = [(0.0, 0.0, 0.0); 2];
        for (i, sign) in [-1.0, 1.0].into_iter().enumerate() {
            r.pack = base.clone();
            let x = d.apply(r, sign, strain);
            let (stop, steps) = r.relax_here(p_l0);
            if stop.is_fatal() {
                return Err((stop, p_l0));
            }
            let (p, dev, pairs) = rec.emit(r, d.stage(), p_l0, stop, steps);
            response[i] = (p, dev, x);
            if e == 0 {
                ends.push(pairs);
            }
        }
        m[e] = d.modulus(l, response, strain);
    }
    r.pack = base;
    d.undo(r);
    Ok(Measured {
        full: m[0],
        half: m[1],
        changes: ends[0].symmetric_difference(&ends[1]).count() as u32,
    })
}
