//! Candidate pairs: a Verlet list with a skin, built from a cell list (the broad phase).
//!
//! The list holds every pair of points of *different* membranes closer than
//! `r_list = reach + skin` when it was built. Friction `high` uses these pairs directly
//! (`reach = d_c`, point-point terms). Friction `zero` builds them with `reach = d_c + l_max` (a
//! point within `d_c + skin` of a segment is within that of the segment's start point) and keeps
//! the *terms* closer than `d_c + skin`: a point against a segment, or against a point
//! ([`NeighborList::terms`]), about half of the three terms of every pair.
//!
//! The list stays valid while no two points have together closed the skin: `d_1 + d_2 < skin`,
//! with `d_1 >= d_2` the two largest displacements since the build (tighter than the usual
//! `2 d_1` when one point moves much faster than the rest, which is what triggers rebuilds in
//! large packings). A point-point distance changes by at most the displacements of its two
//! points, and a point-segment distance by at most the point's displacement plus the larger
//! of its end points' (the nearest point of the segment moves no more than its ends), so that
//! bound holds for both kinds of terms however far the springs stretch. Friction `zero` also
//! (and friction `mixed`, whose law-high pairs are kept apart in
//! [`NeighborList::hpairs`]) rebuilds when the longest spring has grown by the rest of the skin, which keeps its pairs
//! (reach `d_c + l_max`) complete as well: the terms alone would not need it.
//! [`NeighborList::needs_rebuild`] checks exactly that, so no interacting pair or term is ever
//! missed (the property tests in `tests/` compare against brute force). Building costs
//! O(points) with a counting-sort cell list; there is no all-pairs loop anywhere.

use super::laws::MixedLaws;
use super::terms::{RingIndex, segment_separation};
use crate::math::{Real, Vec2};

/// A Verlet list of point pairs `(a, b)`, `a < b`, from different membranes.
///
/// Pairs are keyed by their higher point: sorted by `b`, then by `a`. So a pass
/// that visits the rings in order can add the contacts of ring r's pairs as soon as ring r has
/// moved (every `a` is in an earlier ring, which has moved already), and a point's force is
/// final once the last ring it has a pair with is done: the finalisation schedule below.
#[derive(Clone, Debug, Default)]
pub struct NeighborList {
    /// Candidate pairs, sorted by `b` then by `a`.
    pub pairs: Vec<(u32, u32)>,
    /// `pairs[ring_pairs[r]..ring_pairs[r + 1]]` are the pairs whose `b` is on ring r.
    pub ring_pairs: Vec<u32>,
    /// After ring r's pairs, the forces on the rings
    /// `fin_rings[fin_start[r]..fin_start[r + 1]]` are final (each ring appears once, at the
    /// last ring it has a pair with, or at itself).
    pub fin_start: Vec<u32>,
    /// See [`NeighborList::fin_start`].
    pub fin_rings: Vec<u32>,
    /// Friction `zero`'s contact terms closer than `d_c + skin` at the build
    /// ([`NeighborList::build_terms`]; empty for friction `high`): `[p, s, q]` is point `p`
    /// against segment `[s, q]` of another membrane (`q` the ring successor of `s`), or against
    /// point `s` alone when `q = s` (the subtracted point term). In the order of `pairs` and, for
    /// each pair `(a, b)`: `a` against `b`'s segment, `b` against `a`'s segment, `a` against `b`.
    pub terms: Vec<[u32; 3]>,
    /// `terms[ring_terms[r]..ring_terms[r + 1]]` are the terms of the pairs whose `b` is on ring
    /// r (so they touch no later ring).
    pub ring_terms: Vec<u32>,
    /// Friction `mixed`'s point pairs of membranes in law `high` closer than `d_c + skin` at
    /// the build (law `high`; empty for the other frictions), in the order of `pairs`.
    pub hpairs: Vec<(u32, u32)>,
    /// `hpairs[ring_hpairs[r]..ring_hpairs[r + 1]]` are those whose `b` is on ring r.
    pub ring_hpairs: Vec<u32>,
    ref_pos: Vec<Vec2>,
    ref_lmax: Real,
    /// Exact `d_1 + d_2` at the last check (see [`NeighborList::disp_bound`]).
    span_checked: Real,
    /// Sum of the largest step of each move since the last check.
    step_sum: Real,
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

    /// True when the list may miss a pair or a term: the two largest displacements since the
    /// build, plus growth of the longest spring (when `lmax_matters`), have eaten the skin.
    pub fn needs_rebuild(&self, pos: &[Vec2], lmax: Real, lmax_matters: bool) -> bool {
        let (d1, d2) = self.largest_displacements(pos);
        self.needs_rebuild_span(pos.len(), d1 + d2, lmax, lmax_matters)
    }

    /// [`NeighborList::needs_rebuild`] from `span`, a bound on `|dx_i| + |dx_j|` over all pairs
    /// of points since the build, that the caller keeps.
    pub fn needs_rebuild_span(
        &self,
        n_pos: usize,
        span: Real,
        lmax: Real,
        lmax_matters: bool,
    ) -> bool {
        if self.ref_pos.len() != n_pos || !span.is_finite() {
            return true;
        }
        let grow = if lmax_matters {
            (lmax - self.ref_lmax).max(0.0)
        } else {
            0.0
        };
        span + grow >= self.skin
    }

    /// The caller's bookkeeping between exact checks: `(span, steps)` where `span` is the exact
    /// `d_1 + d_2` at the last check (0 right after a build) and `steps` the sum of the largest
    /// step of every move since, so that `span + 2 steps` bounds `|dx_i| + |dx_j|`.
    pub fn disp_bound(&self) -> (Real, Real) {
        (self.span_checked, self.step_sum)
    }

    /// Sets the bookkeeping of [`NeighborList::disp_bound`]; the caller guarantees the bound.
    pub fn set_disp_bound(&mut self, span: Real, steps: Real) {
        self.span_checked = span;
        self.step_sum = steps;
    }

    /// The exact two largest displacements `d_1 >= d_2` of distinct points from the reference
    /// positions (infinite before the first build, when the number of points changed, or for
    /// non-finite positions).
    pub fn largest_displacements(&self, pos: &[Vec2]) -> (Real, Real) {
        if self.ref_pos.len() != pos.len() {
            return (Real::INFINITY, Real::INFINITY);
        }
        let (mut a, mut b): (Real, Real) = (0.0, 0.0);
        for (p, q) in pos.iter().zip(&self.ref_pos) {
            let d2 = (*p - *q).norm2();
            if !(d2 <= b) {
                // NaN lands here and poisons both
                if !(d2 <= a) {
                    b = a;
                    a = d2;
                } else {
                    b = d2;
                }
            }
        }
        if a.is_nan() || b.is_nan() {
            return (Real::INFINITY, Real::INFINITY);
        }
        (a.sqrt(), b.sqrt())
    }

    /// Positions at the last build (empty before the first).
    pub fn ref_pos(&self) -> &[Vec2] {
        &self.ref_pos
    }

    /// Rebuilds the list: pairs of points of different membranes (membrane = index / `n_points`)
    /// closer than `reach + skin`. `lmax` is recorded for the rebuild criterion. Clears the
    /// terms (see [`NeighborList::build_terms`]).
    pub fn build(&mut self, pos: &[Vec2], n_points: usize, reach: Real, skin: Real, lmax: Real) {
        self.builds += 1;
        self.span_checked = 0.0;
        self.step_sum = 0.0;
        self.skin = skin;
        self.ref_lmax = lmax;
        self.r_list = reach + skin;
        self.terms.clear();
        self.ring_terms.clear();
        self.hpairs.clear();
        self.ring_hpairs.clear();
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
        // (in floating point, so that a span of 1e300 cells or NaN cannot overflow the count)
        let side = |span: Real| {
            ((span / cell).floor().min(max_cells_side as Real - 1.0)).max(0.0) as usize + 1
        };
        let (nx, ny) = (side(hi.x - lo.x), side(hi.y - lo.y));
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
        // Points are stored ring by ring: a belongs to an earlier membrane than b exactly when
        // a < the start of b's ring (no integer division in the candidate loop).
        let n_rings = np / n_points;
        self.ring_pairs.clear();
        self.ring_pairs.push(0);
        let mut ring_start = 0;
        for (b, pb) in pos.iter().enumerate() {
            if b == ring_start + n_points {
                ring_start = b;
                self.ring_pairs.push(self.pairs.len() as u32);
            }
            let first = self.pairs.len();
            let c = cell_of[b] as usize;
            let (cx, cy) = (c % nx, c / nx);
            for gy in cy.saturating_sub(1)..=(cy + 1).min(ny - 1) {
                let row = gy * nx;
                let (g0, g1) = (row + cx.saturating_sub(1), row + (cx + 1).min(nx - 1));
                // the cells of one row are contiguous in the counting sort
                let items = &self.cell_items
                    [self.cell_start[g0] as usize..self.cell_start[g1 + 1] as usize];
                for &a in items {
                    if (a as usize) >= ring_start {
                        continue;
                    }
                    if (pos[a as usize] - *pb).norm2() < r2 {
                        self.pairs.push((a, b as u32));
                    }
                }
            }
            // b's pairs in the order of a: the order in which forces are summed is then a
            // property of the pairs in range alone, not of the cell grid or of which other
            // pairs the list holds (so the skin, the rebuild schedule and the list's reach
            // leave every bit of the forces unchanged)
            self.pairs[first..].sort_unstable();
        }
        self.ring_pairs.push(self.pairs.len() as u32);
        debug_assert_eq!(self.ring_pairs.len(), n_rings + 1);
        // the finalisation schedule: ring q is final after the last ring it has a pair with
        let mut last: Vec<u32> = (0..n_rings as u32).collect();
        for r in 0..n_rings {
            let range = self.ring_pairs[r] as usize..self.ring_pairs[r + 1] as usize;
            for &(a, _) in &self.pairs[range] {
                let q = a as usize / n_points;
                last[q] = last[q].max(r as u32);
            }
        }
        self.fin_start.clear();
        self.fin_start.resize(n_rings + 1, 0);
        for &l in &last {
            self.fin_start[l as usize + 1] += 1;
        }
        for r in 0..n_rings {
            self.fin_start[r + 1] += self.fin_start[r];
        }
        self.fin_rings.clear();
        self.fin_rings.resize(n_rings, 0);
        let mut fill = self.fin_start.clone();
        for (q, &l) in last.iter().enumerate() {
            self.fin_rings[fill[l as usize] as usize] = q as u32;
            fill[l as usize] += 1;
        }
    }

    /// Friction `zero`'s terms ([`NeighborList::terms`]) from the pairs of the last build at the
    /// same positions: the terms closer than `range`, which is `d_c + skin` (plus a rounding
    /// margin) for a list built with `reach = d_c + l_max`.
    ///
    /// With `laws` (friction `mixed`), the pairs of membranes whose contact uses law `high`
    /// closer than `range` go to [`NeighborList::hpairs`] instead, and only the other pairs
    /// give terms.
    pub fn build_terms(
        &mut self,
        pos: &[Vec2],
        n_points: usize,
        range: Real,
        laws: Option<&MixedLaws>,
    ) {
        let ri = RingIndex::new(n_points);
        let r2 = range * range;
        // the pairs of one ring pair are many: remember the last ring pair's law
        let mut memo = (usize::MAX, usize::MAX, false);
        let mut high = |a: u32, b: u32| {
            let Some(l) = laws else { return false };
            let (ra, rb) = (a as usize / n_points, b as usize / n_points);
            if (ra, rb) != (memo.0, memo.1) {
                memo = (ra, rb, l.high(ra, rb));
            }
            memo.2
        };
        self.terms.clear();
        self.ring_terms.clear();
        self.ring_terms.push(0);
        self.hpairs.clear();
        self.ring_hpairs.clear();
        if laws.is_some() {
            self.ring_hpairs.push(0);
        }
        for r in 0..self.ring_pairs.len().saturating_sub(1) {
            let span = self.ring_pairs[r] as usize..self.ring_pairs[r + 1] as usize;
            for &(a, b) in &self.pairs[span] {
                let (pa, pb) = (pos[a as usize], pos[b as usize]);
                if high(a, b) {
                    if (pa - pb).norm2() < r2 {
                        self.hpairs.push((a, b));
                    }
                    continue;
                }
                let (na, nb) = (ri.next(a as usize) as u32, ri.next(b as usize) as u32);
                if segment_separation(pa, pb, pos[nb as usize]).0.norm2() < r2 {
                    self.terms.push([a, b, nb]);
                }
                if segment_separation(pb, pa, pos[na as usize]).0.norm2() < r2 {
                    self.terms.push([b, a, na]);
                }
                if (pa - pb).norm2() < r2 {
                    self.terms.push([a, b, b]);
                }
            }
            self.ring_terms.push(self.terms.len() as u32);
            if laws.is_some() {
                self.ring_hpairs.push(self.hpairs.len() as u32);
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
