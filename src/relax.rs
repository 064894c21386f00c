//! Relaxers: FIRE 2.0 and damped velocity Verlet, and the stop reasons they return.
//!
//! Relaxation ends when the largest force on any point is below `tol * force_scale` (the scale is
//! P*l0, floored at `1e-3 E` so that P = 0 has a meaningful tolerance), or when the step budget
//! runs out. Stop reasons are data ([`StopReason`]), not errors: the protocol records them.
//!
//! The MD step is `dt_md = dt_frac * sqrt(m / k_max)` with `k_max` the stiffest of spring,
//! contact and wall constants; FIRE adapts its step in `[0.02, dt_max_factor] * dt_md`.
//! On the stiff bench scene FIRE must keep `dt_max_factor <= 5` (at 10 it folds membranes).
//!
//! ## References
//! * J. Guénolé, W. G. Nöhring, A. Vaid, F. Houllé, Z. Xie, A. Prakash, E. Bitzek,
//!   *Assessment and optimization of the fast inertial relaxation engine (FIRE) for energy
//!   minimization in atomistic simulations and its implementation in LAMMPS*,
//!   Comput. Mater. Sci. 175, 109584 (2020), doi:10.1016/j.commatsci.2020.109584 (FIRE 2.0,
//!   semi-implicit Euler variant, Algorithm 2).
//! * E. Bitzek et al., *Structural relaxation made simple*, PRL 97, 170201 (2006).

use crate::forces::{ForceField, Isa, Kick};
use crate::math::{Real, Vec2, bigger, flat};
use crate::model::{Packing, ParamError, check_range};
use serde::{Deserialize, Serialize};
use std::fmt;

/// Which relaxer.
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Method {
    /// FIRE 2.0 with adaptive step.
    Fire,
    /// Velocity Verlet with viscous damping.
    Damped,
}

impl fmt::Display for Method {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            Method::Fire => "fire",
            Method::Damped => "damped",
        })
    }
}

/// Numerical parameters of relaxation (not physics: results must not depend on them beyond `tol`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct RelaxParams {
    /// Relaxer (default: `fire`).
    pub method: Method,
    /// Largest point force relative to the force scale P*l0 at convergence (default: `1e-6`).
    pub tol: Real,
    /// Step budget per relaxation (default: `1000000`).
    pub max_steps: u64,
    /// MD step in units of sqrt(m / k_max) (default: `0.1`). Larger is faster and less stable.
    pub dt_frac: Real,
    /// FIRE's largest step in units of the MD step (default: `5`). 10 folds stiff membranes.
    pub fire_dt_max: Real,
    /// Damping rate of `damped` and of ramped runs, in units of sqrt(k_max/m) (default: `0.02`).
    pub damping: Real,
    /// Verlet-list skin in units of d_c (default: `0.3`). Larger means fewer rebuilds but more
    /// candidate pairs.
    pub skin: Real,
}

impl Default for RelaxParams {
    fn default() -> Self {
        RelaxParams {
            method: Method::Fire,
            tol: 1e-6,
            max_steps: 1_000_000,
            dt_frac: 0.1,
            fire_dt_max: 5.0,
            damping: 0.02,
            skin: 0.3,
        }
    }
}

impl RelaxParams {
    /// Checks every range; the error names the key and the allowed range.
    pub fn validate(&self) -> Result<(), ParamError> {
        check_range("relax.tol", self.tol, 1e-15, 1.0, false)?;
        if self.max_steps < 1 || self.max_steps > 1_000_000_000_000 {
            return Err(ParamError {
                key: "relax.max_steps",
                message: format!("must be an integer in [1, 1e12], got {}", self.max_steps),
            });
        }
        check_range("relax.dt_frac", self.dt_frac, 0.0, 1.0, true)?;
        check_range("relax.fire_dt_max", self.fire_dt_max, 1.0, 20.0, false)?;
        check_range("relax.damping", self.damping, 0.0, 10.0, true)?;
        check_range("relax.skin", self.skin, 0.0, 10.0, true)?;
        Ok(())
    }
}

/// Why a relaxation (or a run) stopped.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum StopReason {
    /// Largest force below tolerance.
    Converged,
    /// Step budget exhausted; the residual says how far from balance.
    MaxSteps,
    /// Recorded during ramped dynamics (not relaxed by design).
    Ramped,
    /// Law `area` at or beyond its burst pressure: no equilibrium exists.
    Burst(String),
    /// A point through another membrane, or a self-crossing membrane.
    Tangled(String),
    /// Non-finite forces or positions, or points far outside the box.
    Diverged(String),
}

impl StopReason {
    /// The short name used in records (`converged`, `max_steps`, ...).
    pub fn name(&self) -> &'static str {
        match self {
            StopReason::Converged => "converged",
            StopReason::MaxSteps => "max_steps",
            StopReason::Ramped => "ramped",
            StopReason::Burst(_) => "burst",
            StopReason::Tangled(_) => "tangled",
            StopReason::Diverged(_) => "diverged",
        }
    }
    /// True when the state is broken and the run must end.
    pub fn is_fatal(&self) -> bool {
        matches!(
            self,
            StopReason::Burst(_) | StopReason::Tangled(_) | StopReason::Diverged(_)
        )
    }
}

impl fmt::Display for StopReason {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            StopReason::Burst(m) | StopReason::Tangled(m) | StopReason::Diverged(m) => {
                write!(f, "{}: {m}", self.name())
            }
            _ => f.write_str(self.name()),
        }
    }
}

/// Result of one relaxation.
#[derive(Clone, Debug, PartialEq)]
pub struct RelaxOutcome {
    /// Why it stopped.
    pub stop: StopReason,
    /// Steps taken (force evaluations after the first).
    pub steps: u64,
    /// Largest point force at the end.
    pub residual: Real,
}

/// The MD time step of a scene: `dt_frac * sqrt(m / k_max)`.
pub fn md_step(dt_frac: Real, mass: Real, k_max: Real) -> Real {
    dt_frac * (mass / k_max).sqrt()
}

/// Largest |F| over points and a finiteness check of forces.
pub fn max_force(force: &[Vec2]) -> Real {
    let mut m: Real = 0.0;
    for f in force {
        let f2 = f.norm2();
        // `max` would drop NaN; keep it so the caller sees divergence.
        if !(f2 <= m) {
            m = f2;
        }
    }
    m.sqrt()
}

fn escaped(pack: &Packing) -> Option<String> {
    let l = pack.box_size;
    for (i, p) in pack.pos.iter().enumerate() {
        if !p.is_finite() {
            return Some(format!("point {i} has a non-finite position"));
        }
        if p.x < -l || p.x > 2.0 * l || p.y < -l || p.y > 2.0 * l {
            return Some(format!("point {i} left the box ({:.3}, {:.3})", p.x, p.y));
        }
    }
    None
}

/// F.v, sum |F|^2, sum |v|^2 and max |F|^2 in one pass over the flat component arrays, with
/// eight fixed lanes (so that the sums are the same whatever vector width the compiler picks);
/// a NaN anywhere makes the sums NaN (checked by the caller).
#[inline(always)]
fn fire_stats_body(force: &[Vec2], vel: &[Vec2]) -> (Real, Real, Real, Real) {
    const L: usize = 8;
    let (f, v) = (flat(force), flat(vel));
    let mut fv = [0.0; L];
    let mut ff = [0.0; L];
    let mut vv = [0.0; L];
    let mut fm = [0.0 as Real; L / 2];
    let fc = f.chunks_exact(L);
    let vc = v.chunks_exact(L);
    let (fr, vr) = (fc.remainder(), vc.remainder());
    for (f, v) in fc.zip(vc) {
        let mut q = [0.0; L];
        for k in 0..L {
            q[k] = f[k] * f[k];
            fv[k] += f[k] * v[k];
            ff[k] += q[k];
            vv[k] += v[k] * v[k];
        }
        for k in 0..L / 2 {
            fm[k] = bigger(fm[k], q[2 * k] + q[2 * k + 1]);
        }
    }
    // the remainder: whole points (x, y pairs), in lanes from 0
    for (k, (f, v)) in fr.chunks_exact(2).zip(vr.chunks_exact(2)).enumerate() {
        let q = [f[0] * f[0], f[1] * f[1]];
        for c in 0..2 {
            fv[2 * k + c] += f[c] * v[c];
            ff[2 * k + c] += q[c];
            vv[2 * k + c] += v[c] * v[c];
        }
        fm[k] = bigger(fm[k], q[0] + q[1]);
    }
    let sum = |a: [Real; L]| ((a[0] + a[1]) + (a[2] + a[3])) + ((a[4] + a[5]) + (a[6] + a[7]));
    let f2sum = sum(ff);
    let fmax2 = if f2sum.is_finite() {
        bigger(bigger(fm[0], fm[1]), bigger(fm[2], fm[3]))
    } else {
        Real::NAN
    };
    (sum(fv), f2sum, sum(vv), fmax2)
}

/// [`fire_stats_body`] in AVX2 intrinsics (the compiler's version of the body spilled its
/// accumulators and mixed scalar and vector code): the same products and sums in the same lanes,
/// so the same bits.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
fn fire_stats_avx2(force: &[Vec2], vel: &[Vec2]) -> (Real, Real, Real, Real) {
    use std::arch::x86_64::*;
    const L: usize = 8;
    let (f, v) = (flat(force), flat(vel));
    assert_eq!(f.len(), v.len());
    let whole = f.len() / L * L;
    let z = _mm256_setzero_pd();
    let (mut fv0, mut fv1, mut ff0, mut ff1, mut vv0, mut vv1, mut fm) = (z, z, z, z, z, z, z);
    let (fp, vp) = (f.as_ptr(), v.as_ptr());
    let mut j = 0;
    while j < whole {
        // SAFETY: j + 8 <= whole <= len of both arrays
        let (f0, f1, v0, v1) = unsafe {
            (
                _mm256_loadu_pd(fp.add(j)),
                _mm256_loadu_pd(fp.add(j + 4)),
                _mm256_loadu_pd(vp.add(j)),
                _mm256_loadu_pd(vp.add(j + 4)),
            )
        };
        let (q0, q1) = (_mm256_mul_pd(f0, f0), _mm256_mul_pd(f1, f1));
        fv0 = _mm256_add_pd(fv0, _mm256_mul_pd(f0, v0));
        fv1 = _mm256_add_pd(fv1, _mm256_mul_pd(f1, v1));
        ff0 = _mm256_add_pd(ff0, q0);
        ff1 = _mm256_add_pd(ff1, q1);
        vv0 = _mm256_add_pd(vv0, _mm256_mul_pd(v0, v0));
        vv1 = _mm256_add_pd(vv1, _mm256_mul_pd(v1, v1));
        // |F|^2 of the four points (in the order 0, 2, 1, 3: a maximum does not care)
        fm = _mm256_max_pd(_mm256_hadd_pd(q0, q1), fm);
        j += L;
    }
    let st = |a: __m256d, b: __m256d| {
        let mut o = [0.0; L];
        // SAFETY: an 8-element array
        unsafe {
            _mm256_storeu_pd(o.as_mut_ptr(), a);
            _mm256_storeu_pd(o.as_mut_ptr().add(4), b);
        }
        o
    };
    let (mut fva, mut ffa, mut vva) = (st(fv0, fv1), st(ff0, ff1), st(vv0, vv1));
    let fmo = st(fm, z);
    let mut fma = [fmo[0], fmo[1], fmo[2], fmo[3]];
    // the remainder: whole points (x, y pairs), in lanes from 0, as in the portable body
    for (k, (f, v)) in f[whole..]
        .chunks_exact(2)
        .zip(v[whole..].chunks_exact(2))
        .enumerate()
    {
        let q = [f[0] * f[0], f[1] * f[1]];
        for c in 0..2 {
            fva[2 * k + c] += f[c] * v[c];
            ffa[2 * k + c] += q[c];
            vva[2 * k + c] += v[c] * v[c];
        }
        fma[k] = bigger(fma[k], q[0] + q[1]);
    }
    let sum = |a: [Real; L]| ((a[0] + a[1]) + (a[2] + a[3])) + ((a[4] + a[5]) + (a[6] + a[7]));
    let f2sum = sum(ffa);
    let fmax2 = if f2sum.is_finite() {
        bigger(bigger(fma[0], fma[1]), bigger(fma[2], fma[3]))
    } else {
        Real::NAN
    };
    (sum(fva), f2sum, sum(vva), fmax2)
}

/// [`fire_stats_body`] on the instruction set the force field uses (same bits on all).
fn fire_stats(isa: Isa, force: &[Vec2], vel: &[Vec2]) -> (Real, Real, Real, Real) {
    match isa {
        #[cfg(target_arch = "x86_64")]
        // SAFETY: `Isa::Avx2` is only ever chosen after `is_x86_feature_detected!("avx2")`.
        Isa::Avx2 => unsafe { fire_stats_avx2(force, vel) },
        _ => fire_stats_body(force, vel),
    }
}

/// Everything a relaxation needs besides the state.
#[derive(Clone, Copy, Debug)]
pub struct RelaxContext {
    /// Point mass.
    pub mass: Real,
    /// MD step.
    pub dt_md: Real,
    /// Absolute force tolerance.
    pub tol_abs: Real,
    /// Damping rate gamma of `damped` (1/time).
    pub gamma: Real,
}

/// Relaxes `pack` in place with the chosen method. `pack.force` holds the forces at the end.
pub fn relax(
    pack: &mut Packing,
    ff: &mut ForceField,
    rp: &RelaxParams,
    ctx: RelaxContext,
) -> RelaxOutcome {
    for v in &mut pack.vel {
        *v = Vec2::ZERO;
    }
    match rp.method {
        Method::Fire => fire(pack, ff, rp, ctx),
        Method::Damped => damped(pack, ff, rp, ctx),
    }
}

/// The stop test shared by the relaxers: divergence (non-finite force, points far outside the
/// box), convergence, step budget.
fn check(
    pack: &Packing,
    steps: u64,
    fmax: Real,
    tol_abs: Real,
    max_steps: u64,
) -> Option<RelaxOutcome> {
    if !fmax.is_finite() {
        return Some(RelaxOutcome {
            stop: StopReason::Diverged(format!("non-finite force after {steps} steps")),
            steps,
            residual: Real::INFINITY,
        });
    }
    if steps % 256 == 0 {
        if let Some(m) = escaped(pack) {
            return Some(RelaxOutcome {
                stop: StopReason::Diverged(m),
                steps,
                residual: fmax,
            });
        }
    }
    if fmax < tol_abs {
        return Some(RelaxOutcome {
            stop: StopReason::Converged,
            steps,
            residual: fmax,
        });
    }
    if steps >= max_steps {
        return Some(RelaxOutcome {
            stop: StopReason::MaxSteps,
            steps,
            residual: fmax,
        });
    }
    None
}

fn fire(
    pack: &mut Packing,
    ff: &mut ForceField,
    rp: &RelaxParams,
    ctx: RelaxContext,
) -> RelaxOutcome {
    const ALPHA0: Real = 0.25;
    const F_ALPHA: Real = 0.99;
    const F_INC: Real = 1.1;
    const F_DEC: Real = 0.5;
    const N_DELAY: u64 = 20;
    let dt_max = rp.fire_dt_max * ctx.dt_md;
    let dt_min = 0.02 * ctx.dt_md;
    let inv_m = 1.0 / ctx.mass;
    let mut dt = ctx.dt_md;
    let mut alpha = ALPHA0;
    let mut n_pos: u64 = 0;
    ff.compute(&pack.pos, &mut pack.force);
    let mut steps: u64 = 0;
    loop {
        let (fv, f2sum, v2sum, fmax2) = fire_stats(ff.isa, &pack.force, &pack.vel);
        let fmax = fmax2.sqrt();
        if let Some(out) = check(pack, steps, fmax, ctx.tol_abs, rp.max_steps) {
            return out;
        }
        let mut reset = false;
        if fv > 0.0 {
            n_pos += 1;
            if n_pos > N_DELAY {
                dt = (dt * F_INC).min(dt_max);
                alpha *= F_ALPHA;
            }
        } else {
            n_pos = 0;
            if steps >= N_DELAY {
                if dt * F_DEC >= dt_min {
                    dt *= F_DEC;
                }
                alpha = ALPHA0;
            }
            reset = true;
        }
        // |v + dt F/m|^2 from the sums, with v = 0 after a reset.
        let h = dt * inv_m;
        let v2new = if reset {
            h * h * f2sum
        } else {
            v2sum + 2.0 * h * fv + h * h * f2sum
        };
        let mix = if f2sum > 0.0 {
            alpha * (v2new / f2sum).sqrt()
        } else {
            0.0
        };
        let keep = 1.0 - alpha;
        let c = h * keep + mix;
        let Packing {
            pos, vel, force, ..
        } = pack;
        let kick = if reset {
            // FIRE 2.0: step back half a step and stop (x -= dt v / 2, v = 0), then the MD step.
            Kick {
                keep: None,
                force: c,
                back: Some(-0.5 * dt),
                dt,
            }
        } else {
            Kick {
                keep: Some(keep),
                force: c,
                back: None,
                dt,
            }
        };
        ff.advance_and_compute(pos, vel, force, kick);
        steps += 1;
    }
}

fn damped(
    pack: &mut Packing,
    ff: &mut ForceField,
    rp: &RelaxParams,
    ctx: RelaxContext,
) -> RelaxOutcome {
    let dt = ctx.dt_md;
    let gamma = ctx.gamma;
    ff.compute(&pack.pos, &mut pack.force);
    let mut steps = 0;
    loop {
        let fmax = max_force(&pack.force);
        if let Some(out) = check(pack, steps, fmax, ctx.tol_abs, rp.max_steps) {
            return out;
        }
        damped_step(pack, ff, dt, gamma, ctx.mass);
        steps += 1;
    }
}

/// One step of damped velocity Verlet (`m dv/dt = F - m gamma v`); forces must be current.
pub fn damped_step(pack: &mut Packing, ff: &mut ForceField, dt: Real, gamma: Real, mass: Real) {
    let h = 0.5 * dt / mass;
    let shrink = 1.0 - 0.5 * dt * gamma;
    let Packing {
        pos, vel, force, ..
    } = pack;
    let kick = Kick {
        keep: Some(shrink),
        force: h,
        back: None,
        dt,
    };
    ff.advance_and_compute(pos, vel, force, kick);
    let grow = 1.0 / (1.0 + 0.5 * dt * gamma);
    for (v, f) in pack.vel.iter_mut().zip(&pack.force) {
        *v = (*v + *f * h) * grow;
    }
}

/// The damping rate gamma of a scene: `damping * sqrt(k_max / m)`.
pub fn damping_rate(rp: &RelaxParams, mass: Real, k_max: Real) -> Real {
    rp.damping * (k_max / mass).sqrt()
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{RngExt, SeedableRng};

    /// FIRE's reductions give the same bits on every instruction set, for every remainder of the
    /// eight lanes, and agree with plain sums; a NaN force is reported.
    #[test]
    fn fire_stats_same_bits_on_every_instruction_set() {
        let mut g = rand_pcg::Pcg64::seed_from_u64(7);
        for points in (1..40).chain([3200, 3201]) {
            let mut r = || Vec2::new(g.random::<f64>() - 0.5, g.random::<f64>() - 0.5) * 1e3;
            let f: Vec<Vec2> = (0..points).map(|_| r()).collect();
            let v: Vec<Vec2> = (0..points).map(|_| r() * 1e-3).collect();
            let base = fire_stats(Isa::Portable, &f, &v);
            for isa in Isa::available() {
                let s = fire_stats(isa, &f, &v);
                assert_eq!(
                    [s.0.to_bits(), s.1.to_bits(), s.2.to_bits(), s.3.to_bits()],
                    [base.0.to_bits(), base.1.to_bits(), base.2.to_bits(), base.3.to_bits()],
                    "{isa:?}, {points} points"
                );
            }
            let fv: Real = f.iter().zip(&v).map(|(a, b)| a.dot(*b)).sum();
            let ff: Real = f.iter().map(|a| a.norm2()).sum();
            let vv: Real = v.iter().map(|a| a.norm2()).sum();
            let fm = f.iter().map(|a| a.norm2()).fold(0.0, Real::max);
            assert!((base.0 - fv).abs() <= 1e-12 * ff.sqrt() * vv.sqrt());
            assert!((base.1 - ff).abs() <= 1e-13 * ff);
            assert!((base.2 - vv).abs() <= 1e-13 * vv);
            assert_eq!(base.3, fm);
            let mut bad = f.clone();
            bad[points / 2].y = Real::NAN;
            for isa in Isa::available() {
                assert!(fire_stats(isa, &bad, &v).3.is_nan(), "{isa:?}: NaN lost");
            }
        }
    }
}
