//! The scene (what a replica simulates) and the packing state (where its points are).
//!
//! [`SceneParams`] (defined in [`crate::params`]) is the validated, plain description of MODEL.md
//! sections 1-4: membranes, friction type, pressure law, contact and wall parameters. [`Packing`]
//! is the struct-of-arrays
//! hot state: positions, velocities and forces of all `N*n` points, membranes stored contiguously
//! (membrane `k` owns points `k*n .. (k+1)*n`, counter-clockwise). [`placement`] builds the seeded
//! initial state. It holds state, not forces or protocols: those are [`crate::forces`] and
//! [`crate::protocol`], which use it.

pub mod placement;

use crate::math::{Real, Vec2};
pub use crate::params::{Friction, ParamError, PressureLaw, SceneParams};
use std::fmt;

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
    /// Side L of the box [0, L]^2 (`[0, L s] x [0, L / s]` under pure shear s).
    pub box_size: Real,
    /// Pure-shear factor s of the box (1: square; see [`Packing::shear_box`]).
    pub box_shear: Real,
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
            n_points >= 3 && pos.len().is_multiple_of(n_points),
            "positions must fill whole membranes"
        );
        let np = pos.len();
        Packing {
            n_membranes: np / n_points,
            n_points,
            box_size,
            box_shear: 1.0,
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

    /// The box's sides `(L_x, L_y)`.
    pub fn sides(&self) -> (Real, Real) {
        crate::forces::box_sides(self.box_size, self.box_shear)
    }

    /// Deforms the box and all positions affinely about the origin to pure shear `s` (sides
    /// `L s` and `L / s`, the area unchanged) from the shear it has (shear protocol); velocities
    /// are zeroed.
    pub fn shear_box(&mut self, s: Real) {
        let (lx, ly) = self.sides();
        let (nx, ny) = crate::forces::box_sides(self.box_size, s);
        let (fx, fy) = (nx / lx, ny / ly);
        for p in &mut self.pos {
            *p = Vec2::new(p.x * fx, p.y * fy);
        }
        self.box_shear = s;
        for v in &mut self.vel {
            *v = Vec2::ZERO;
        }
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
