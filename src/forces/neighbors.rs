//! Candidate pairs: a Verlet list with a skin, built from a cell list (the broad phase).
//!
//! The list holds every pair of points of *different* membranes closer than
//! `r_list = reach + skin` when it was built, where `reach` is the largest distance at which a
//! pair can matter: `d_c` for friction `high` (point-point terms) and `d_c + l_max` for friction
//! `zero` (a point against a segment whose start point may be up to a segment length further
//! away). The list stays valid while `2 * max displacement + (l_max - l_max_at_build) < skin`;
//! [`NeighborList::needs_rebuild`] checks exactly that, so no interacting pair is ever missed
//! (the property test in `tests/` compares against brute force). Building costs O(points) with a
//! counting-sort cell list; there is no all-pairs loop anywhere.

use crate::math::{Real, Vec2};

/// A Verlet list of point pairs `(a, b)`, `a < b`, from different membranes.
#[derive(Clone, Debug, Default)]
pub struct NeighborList {
    /// Candidate pairs, sorted by `a` then by cell order of `b`.
    pub pairs: Vec<(u32, u32)>,
    ref_pos: Vec<Vec2>,
    ref_lmax: Real,
    /// An upper bound on the largest displacement since the build (see
    /// [`NeighborList::disp_bound`]).
    disp_bound: Real,
    skin: Real,
    r_list: Real,
    cell_start: Vec<u32>,
    cell_items: Vec<u32>,
    /// How many times the list was built (for benchmarks and diagnostics).
    pub builds: u64,
}

impl NeighborList {
    /// An empty list; call [`NeighborList::build`] before use.
    pub fn new() -> Self {
        Self::default()
    }

    /// The cut-off radius used at the last build.
    pub fn r_list(&self) -> Real {
        self.r_list
    }

    /// True when the list may miss a pair: displacement since the build, plus growth of the
    /// longest spring (which matters only when `lmax_matters`), has eaten the skin.
    pub fn needs_rebuild(&self, pos: &[Vec2], lmax: Real, lmax_matters: bool) -> bool {
        if self.ref_pos.len() != pos.len() {
            return true;
        }
        let mut d2max: Real = 0.0;
        for (p, q) in pos.iter().zip(&self.ref_pos) {
            d2max = d2max.max((*p - *q).norm2());
        }
        self.needs_rebuild_after(pos.len(), d2max, lmax, lmax_matters)
    }

    /// [`NeighborList::needs_rebuild`] from a largest squared displacement since the build that
    /// the caller measured against [`NeighborList::ref_pos`] (the force pass fuses it with the
    /// spring loop, saving a pass over memory).
    pub fn needs_rebuild_after(
        &self,
        n_pos: usize,
        d2max: Real,
        lmax: Real,
        lmax_matters: bool,
    ) -> bool {
        if self.ref_pos.len() != n_pos || !d2max.is_finite() {
            return true;
        }
        let grow = if lmax_matters {
            (lmax - self.ref_lmax).max(0.0)
        } else {
            0.0
        };
        2.0 * d2max.sqrt() + grow >= self.skin
    }

    /// An upper bound on the largest displacement of any point from [`NeighborList::ref_pos`],
    /// kept by the caller (0 right after a build).
    pub fn disp_bound(&self) -> Real {
        self.disp_bound
    }

    /// Sets the displacement bound: the caller guarantees that no point is further than `d` from
    /// its reference position.
    pub fn set_disp_bound(&mut self, d: Real) {
        self.disp_bound = d;
    }

    /// The exact largest displacement from the reference positions (infinite before the first
    /// build, or when the number of points changed, or for non-finite positions).
    pub fn max_displacement(&self, pos: &[Vec2]) -> Real {
        if self.ref_pos.len() != pos.len() {
            return Real::INFINITY;
        }
        let mut d2max: Real = 0.0;
        for (p, q) in pos.iter().zip(&self.ref_pos) {
            let d2 = (*p - *q).norm2();
            if !(d2 <= d2max) {
                d2max = d2;
            }
        }
        d2max.sqrt()
    }

    /// Positions at the last build (empty before the first).
    pub fn ref_pos(&self) -> &[Vec2] {
        &self.ref_pos
    }

    /// Rebuilds the list: pairs of points of different membranes (membrane = index / `n_points`)
    /// closer than `reach + skin`. `lmax` is recorded for the rebuild criterion.
    pub fn build(&mut self, pos: &[Vec2], n_points: usize, reach: Real, skin: Real, lmax: Real) {
        self.builds += 1;
        self.disp_bound = 0.0;
        self.skin = skin;
        self.ref_lmax = lmax;
        self.r_list = reach + skin;
        self.ref_pos.clear();
        self.ref_pos.extend_from_slice(pos);
        self.pairs.clear();
        let np = pos.len();
        if np == 0 {
            return;
        }
        let (mut lo, mut hi) = (pos[0], pos[0]);
        for p in pos {
            lo.x = lo.x.min(p.x);
            lo.y = lo.y.min(p.y);
            hi.x = hi.x.max(p.x);
            hi.y = hi.y.max(p.y);
        }
        let cell = self.r_list;
        // Cap the grid so that a runaway point cannot make it explode; the cap only coarsens
        // cells (more candidates), never loses a pair.
        let max_cells_side = ((4 * np) as f64).sqrt().ceil().max(1.0) as usize;
        let nx = (((hi.x - lo.x) / cell).floor() as usize + 1).min(max_cells_side);
        let ny = (((hi.y - lo.y) / cell).floor() as usize + 1).min(max_cells_side);
        let cx_of = |v: Real| (((v - lo.x) / cell) as usize).min(nx - 1);
        let cy_of = |v: Real| (((v - lo.y) / cell) as usize).min(ny - 1);
        let ncell = nx * ny;
        self.cell_start.clear();
        self.cell_start.resize(ncell + 1, 0);
        let mut cell_of = Vec::with_capacity(np);
        for p in pos {
            let c = cy_of(p.y) * nx + cx_of(p.x);
            cell_of.push(c as u32);
            self.cell_start[c + 1] += 1;
        }
        for c in 0..ncell {
            self.cell_start[c + 1] += self.cell_start[c];
        }
        self.cell_items.clear();
        self.cell_items.resize(np, 0);
        let mut fill = self.cell_start.clone();
        for (i, &c) in cell_of.iter().enumerate() {
            self.cell_items[fill[c as usize] as usize] = i as u32;
            fill[c as usize] += 1;
        }
        let r2 = self.r_list * self.r_list;
        // Points are stored ring by ring: b belongs to a later membrane than a exactly when
        // b >= the end of a's ring (no integer division in the candidate loop).
        let mut ring_end = 0;
        for (a, pa) in pos.iter().enumerate() {
            if a == ring_end {
                ring_end += n_points;
            }
            let c = cell_of[a] as usize;
            let (cx, cy) = (c % nx, c / nx);
            for gy in cy.saturating_sub(1)..=(cy + 1).min(ny - 1) {
                let row = gy * nx;
                let (g0, g1) = (row + cx.saturating_sub(1), row + (cx + 1).min(nx - 1));
                // the cells of one row are contiguous in the counting sort
                let items = &self.cell_items
                    [self.cell_start[g0] as usize..self.cell_start[g1 + 1] as usize];
                for &b in items {
                    if (b as usize) < ring_end {
                        continue;
                    }
                    if (pos[b as usize] - *pa).norm2() < r2 {
                        self.pairs.push((a as u32, b));
                    }
                }
            }
        }
    }
}

/// All pairs of points of different membranes closer than `r` by brute force (tests only).
pub fn brute_force_pairs(pos: &[Vec2], n_points: usize, r: Real) -> Vec<(u32, u32)> {
    let mut out = Vec::new();
    for a in 0..pos.len() {
        for b in a + 1..pos.len() {
            if a / n_points != b / n_points && (pos[a] - pos[b]).norm2() < r * r {
                out.push((a as u32, b as u32));
            }
        }
    }
    out
}
