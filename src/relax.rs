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

use crate::forces::{ForceField, Kick, PassStats};
use crate::math::{Real, Vec2};
use crate::model::Packing;
pub use crate::params::{Method, RelaxParams};
use serde::{Deserialize, Serialize};
use std::fmt;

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
    /// The fixed step budget of finite relaxation ended it (not relaxed by design; the
    /// residual says how far from balance).
    Budget,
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
            StopReason::Budget => "budget",
            StopReason::Burst(_) => "burst",
            StopReason::Tangled(_) => "tangled",
            StopReason::Diverged(_) => "diverged",
        }
    }
    /// The names a record can carry (relaxations that did not end the run).
    pub const RECORD_NAMES: &'static [&'static str] =
        &["converged", "max_steps", "ramped", "budget"];
    /// The record stops that are data of their protocol: relaxed, ramped or ended by the
    /// finite-relaxation budget by design. `max_steps` is not among them: `relax.max_steps` ran
    /// out by accident, short of the tolerance the protocol asked for.
    pub const DATA_NAMES: &'static [&'static str] = &["converged", "ramped", "budget"];
    /// The names of the fatal reasons.
    pub const FATAL_NAMES: &'static [&'static str] = &["burst", "tangled", "diverged"];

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
    let (lx, ly) = pack.sides();
    let l = lx.max(ly);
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

/// Finite relaxation: [`relax`] with at most `budget` steps, stopping as [`StopReason::Budget`]
/// (not [`StopReason::MaxSteps`]) when they run out; `relax.max_steps` plays no part.
pub fn relax_budget(
    pack: &mut Packing,
    ff: &mut ForceField,
    rp: &RelaxParams,
    ctx: RelaxContext,
    budget: u64,
) -> RelaxOutcome {
    let rp = RelaxParams {
        max_steps: budget,
        ..rp.clone()
    };
    let mut out = relax(pack, ff, &rp, ctx);
    if out.stop == StopReason::MaxSteps {
        out.stop = StopReason::Budget;
    }
    out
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
    if steps.is_multiple_of(256)
        && let Some(m) = escaped(pack)
    {
        return Some(RelaxOutcome {
            stop: StopReason::Diverged(m),
            steps,
            residual: fmax,
        });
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
    let mut stats = ff.stats(&pack.force, &pack.vel);
    let mut steps: u64 = 0;
    loop {
        let PassStats {
            fv,
            f2sum,
            v2sum,
            fmax2,
        } = stats;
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
        stats = ff.advance_and_compute(pos, vel, force, kick);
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
