//! The scene (what a replica simulates) and the packing state (where its points are).
//!
//! [`SceneParams`] is the validated, plain description of MODEL.md sections 1-4: membranes,
//! friction type, pressure law, contact and wall parameters. [`Packing`] is the struct-of-arrays
//! hot state: positions, velocities and forces of all `N*n` points, membranes stored contiguously
//! (membrane `k` owns points `k*n .. (k+1)*n`, counter-clockwise). [`placement`] builds the seeded
//! initial state.

pub mod placement;

use crate::math::{Real, Vec2};
use serde::{Deserialize, Serialize};
use std::fmt;

/// How contact forces between membranes act (MODEL.md section 3).
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Friction {
    /// Paper's type I: central point-point repulsion; bumpy surfaces interlock.
    High,
    /// Paper's type II: point against the other membrane's polygon as a smooth surface.
    Zero,
}

/// How inflation pressure acts on a spring's end points (MODEL.md section 2).
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum PressureLaw {
    /// Paper's equation 1: a constant push `P*l0/2` per spring end (not conservative).
    L0,
    /// True hydrostatic pressure `-P dA/dx` (conservative, energy `-P*A`).
    Area,
}

impl fmt::Display for Friction {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            Friction::High => "high",
            Friction::Zero => "zero",
        })
    }
}

impl fmt::Display for PressureLaw {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            PressureLaw::L0 => "l0",
            PressureLaw::Area => "area",
        })
    }
}

/// A parameter outside its allowed range: which key, and why (used by the input layer to add the
/// file position).
#[derive(Clone, Debug, PartialEq)]
pub struct ParamError {
    /// The input key (`scene.eps_l0`, ...).
    pub key: &'static str,
    /// What is allowed and what was given.
    pub message: String,
}

impl fmt::Display for ParamError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "'{}': {}", self.key, self.message)
    }
}

impl std::error::Error for ParamError {}

pub(crate) fn check_range(
    key: &'static str,
    v: Real,
    lo: Real,
    hi: Real,
    lo_open: bool,
) -> Result<(), ParamError> {
    let ok_lo = if lo_open { v > lo } else { v >= lo };
    if !v.is_finite() || !ok_lo || v > hi {
        let lb = if lo_open { "(" } else { "[" };
        return Err(ParamError {
            key,
            message: format!("must be a finite number in {lb}{lo:e}, {hi:e}], got {v}"),
        });
    }
    Ok(())
}

/// Everything physical one replica needs (MODEL.md sections 1-4), in reduced units.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct SceneParams {
    /// N, membranes in the box (default: `50`).
    pub n_membranes: usize,
    /// n, mass points per membrane (default: `64`). Larger n resolves the contact geometry better
    /// at proportional cost.
    pub n_points: usize,
    /// r0, radius of an unstretched membrane (default: `1`).
    pub r0: Real,
    /// E = eps*l0, the paper's stiffness force (default: `1000`).
    pub eps_l0: Real,
    /// L, side of the square box [0, L]^2 (default: `18`).
    pub box_size: Real,
    /// Friction type (default: `high`).
    pub friction: Friction,
    /// Pressure law (default: `l0`).
    pub pressure_law: PressureLaw,
    /// d_c in units of l0 (default: `1`). Below about half the stretched spring length, points
    /// of one membrane slip through another (the scene tangles).
    pub contact_range: Real,
    /// k_c in units of eps (default: `10`). Stiffer contacts need smaller time steps.
    pub contact_stiffness: Real,
    /// k_w in units of eps (default: `10`).
    pub wall_stiffness: Real,
    /// m, mass of one point (default: `1`). Only the dynamics of ramped runs depend on it.
    pub mass: Real,
    /// Seed of the initial placement (default: `1`).
    pub seed: u64,
}

impl Default for SceneParams {
    fn default() -> Self {
        SceneParams {
            n_membranes: 50,
            n_points: 64,
            r0: 1.0,
            eps_l0: 1000.0,
            box_size: 18.0,
            friction: Friction::High,
            pressure_law: PressureLaw::L0,
            contact_range: 1.0,
            contact_stiffness: 10.0,
            wall_stiffness: 10.0,
            mass: 1.0,
            seed: 1,
        }
    }
}

impl SceneParams {
    /// Checks every range; the error names the key and the allowed range.
    pub fn validate(&self) -> Result<(), ParamError> {
        if self.n_membranes < 1 || self.n_membranes > 1_000_000 {
            return Err(ParamError {
                key: "scene.n_membranes",
                message: format!(
                    "must be an integer in [1, 1000000], got {}",
                    self.n_membranes
                ),
            });
        }
        if self.n_points < 3 || self.n_points > 65_536 {
            return Err(ParamError {
                key: "scene.n_points",
                message: format!("must be an integer in [3, 65536], got {}", self.n_points),
            });
        }
        check_range("scene.r0", self.r0, 0.0, 1e6, true)?;
        check_range("scene.eps_l0", self.eps_l0, 0.0, 1e12, true)?;
        check_range("scene.box", self.box_size, 0.0, 1e9, true)?;
        check_range("scene.contact_range", self.contact_range, 0.0, 100.0, true)?;
        check_range(
            "scene.contact_stiffness",
            self.contact_stiffness,
            0.0,
            1e9,
            true,
        )?;
        check_range("scene.wall_stiffness", self.wall_stiffness, 0.0, 1e9, true)?;
        check_range("scene.mass", self.mass, 0.0, 1e12, true)?;
        if (self.n_membranes as u64) * (self.n_points as u64) > 1u64 << 31 {
            return Err(ParamError {
                key: "scene.n_points",
                message: "n_membranes * n_points must stay below 2^31 points".into(),
            });
        }
        Ok(())
    }

    /// l0 = 2 r0 sin(pi/n), the rest length of one spring.
    pub fn l0(&self) -> Real {
        2.0 * self.r0 * (std::f64::consts::PI / self.n_points as Real).sin()
    }
    /// eps, the spring constant.
    pub fn eps(&self) -> Real {
        self.eps_l0 / self.l0()
    }
    /// d_c, the contact range (a length).
    pub fn dc(&self) -> Real {
        self.contact_range * self.l0()
    }
    /// k_c, the contact stiffness.
    pub fn kc(&self) -> Real {
        self.contact_stiffness * self.eps()
    }
    /// k_w, the wall stiffness.
    pub fn kw(&self) -> Real {
        self.wall_stiffness * self.eps()
    }
    /// Total number of points.
    pub fn n_total(&self) -> usize {
        self.n_membranes * self.n_points
    }
    /// The P*l0 at and above which law `area` has no equilibrium (MODEL.md section 2):
    /// P_burst = 2 eps tan(pi/n). `None` under law `l0`.
    pub fn burst_p_l0(&self) -> Option<Real> {
        match self.pressure_law {
            PressureLaw::Area => Some(crate::theory::burst_pressure(self) * self.l0()),
            PressureLaw::L0 => None,
        }
    }
    /// The stiffest spring constant in the scene (springs, contacts, walls), which bounds the step.
    pub fn k_max(&self) -> Real {
        self.eps().max(self.kc()).max(self.kw())
    }
}

/// Index of a membrane.
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub struct MembraneId(pub u32);

impl fmt::Display for MembraneId {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "membrane {}", self.0)
    }
}

/// The hot state: positions, velocities and forces of all points (struct of arrays).
#[derive(Clone, Debug)]
pub struct Packing {
    /// Number of membranes N.
    pub n_membranes: usize,
    /// Points per membrane n.
    pub n_points: usize,
    /// Side L of the box [0, L]^2.
    pub box_size: Real,
    /// Positions; membrane k owns `k*n .. (k+1)*n`, counter-clockwise.
    pub pos: Vec<Vec2>,
    /// Velocities.
    pub vel: Vec<Vec2>,
    /// Forces from the last evaluation.
    pub force: Vec<Vec2>,
}

impl Packing {
    /// A packing at rest from positions (membrane-major, each membrane counter-clockwise).
    pub fn from_positions(n_points: usize, box_size: Real, pos: Vec<Vec2>) -> Self {
        assert!(
            n_points >= 3 && pos.len() % n_points == 0,
            "positions must fill whole membranes"
        );
        let np = pos.len();
        Packing {
            n_membranes: np / n_points,
            n_points,
            box_size,
            pos,
            vel: vec![Vec2::ZERO; np],
            force: vec![Vec2::ZERO; np],
        }
    }

    /// The points of membrane `k`.
    #[inline]
    pub fn membrane(&self, k: usize) -> &[Vec2] {
        &self.pos[k * self.n_points..(k + 1) * self.n_points]
    }

    /// Total number of points.
    #[inline]
    pub fn len(&self) -> usize {
        self.pos.len()
    }

    /// True when there are no points.
    #[inline]
    pub fn is_empty(&self) -> bool {
        self.pos.is_empty()
    }

    /// Rescales the box and all positions affinely about the origin (compression protocol).
    pub fn rescale_box(&mut self, new_box: Real) {
        let s = new_box / self.box_size;
        for p in &mut self.pos {
            *p = *p * s;
        }
        self.box_size = new_box;
        for v in &mut self.vel {
            *v = Vec2::ZERO;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn defaults_validate_and_derived_lengths() {
        let s = SceneParams::default();
        s.validate().unwrap();
        let l0 = 2.0 * (std::f64::consts::PI / 64.0).sin();
        assert!((s.l0() - l0).abs() < 1e-15);
        assert!((s.eps() * s.l0() - 1000.0).abs() < 1e-9);
    }

    #[test]
    fn rejects_with_key_and_range() {
        let s = SceneParams {
            eps_l0: -3.0,
            ..Default::default()
        };
        let e = s.validate().unwrap_err();
        assert_eq!(e.key, "scene.eps_l0");
        assert_eq!(e.message, "must be a finite number in (0e0, 1e12], got -3");
        let s = SceneParams {
            n_points: 2,
            ..Default::default()
        };
        assert_eq!(
            s.validate().unwrap_err().to_string(),
            "'scene.n_points': must be an integer in [3, 65536], got 2"
        );
    }
}
