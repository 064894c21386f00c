//! Forces and energies of MODEL.md sections 2-4.
//!
//! * springs: tension `sigma_s = eps (l_s - l0)`, energy `eps/2 (l_s - l0)^2`;
//! * inflation: each end of spring s is pushed by `P lambda_s / 2` along the outward normal,
//!   `lambda_s = l0` (law `l0`) or `l_s` (law `area`, energy `-P A`);
//! * contacts between different membranes, `u(d) = k_c/2 (d_c - d)^2` for `d < d_c`:
//!   friction `high` on point-point distances, friction `zero` as
//!   `sum_segments u(d_seg) - sum_points u(d_pt)` of a point against the other polygon, both ways;
//! * walls: `k_w (d_c/2 - h)` along the inward normal for a point at distance `h < d_c/2`.
//!
//! [`ForceField::compute`] is the hot path (one pass for springs and walls, one over the Verlet
//! list for contacts). [`ForceField::energy`] and [`ForceField::pair_forces`] reuse the same
//! kernels for tests and observables. Nothing here allocates per step.

pub mod neighbors;

use crate::math::{Real, Vec2};
use crate::model::{Friction, PressureLaw, SceneParams};
pub use neighbors::NeighborList;
use std::collections::BTreeMap;

/// Physical constants of the force field at one pressure and box size.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ForceParams {
    /// Spring constant eps.
    pub eps: Real,
    /// Spring rest length l0.
    pub l0: Real,
    /// Pressure P (a force per length; the paper's control parameter is P*l0).
    pub p: Real,
    /// Pressure law.
    pub law: PressureLaw,
    /// Friction type.
    pub friction: Friction,
    /// Contact range d_c.
    pub dc: Real,
    /// Contact stiffness k_c.
    pub kc: Real,
    /// Wall stiffness k_w.
    pub kw: Real,
    /// Box side L.
    pub box_size: Real,
    /// Points per membrane.
    pub n_points: usize,
}

impl ForceParams {
    /// The force field of `scene` at pressure `p_l0` (the force P*l0).
    pub fn new(scene: &SceneParams, p_l0: Real) -> Self {
        ForceParams {
            eps: scene.eps(),
            l0: scene.l0(),
            p: p_l0 / scene.l0(),
            law: scene.pressure_law,
            friction: scene.friction,
            dc: scene.dc(),
            kc: scene.kc(),
            kw: scene.kw(),
            box_size: scene.box_size,
            n_points: scene.n_points,
        }
    }
}

/// Normal force on each wall (positive: the points push the wall outward).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct WallForces {
    /// Wall x = 0.
    pub left: Real,
    /// Wall x = L.
    pub right: Real,
    /// Wall y = 0.
    pub bottom: Real,
    /// Wall y = L.
    pub top: Real,
}

impl WallForces {
    /// Sum of the four normal forces, F_w.
    pub fn total(&self) -> Real {
        self.left + self.right + self.bottom + self.top
    }
}

/// Energy split by term (only meaningful as a whole under law `area`).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Energy {
    /// Springs.
    pub springs: Real,
    /// Pressure, `-P sum A` (law `area` only; 0 under law `l0`, which has no energy).
    pub pressure: Real,
    /// Contacts.
    pub contacts: Real,
    /// Walls.
    pub walls: Real,
}

impl Energy {
    /// Sum of all terms.
    pub fn total(&self) -> Real {
        self.springs + self.pressure + self.contacts + self.walls
    }
}

/// Index of the next point on the same ring.
#[inline(always)]
fn next_on_ring(i: usize, n: usize) -> usize {
    if (i + 1) % n == 0 { i + 1 - n } else { i + 1 }
}

/// A point-point contact term: force on `a` (from `b`) and energy, or `None` out of range.
#[inline(always)]
pub fn point_term(pa: Vec2, pb: Vec2, dc: Real, kc: Real) -> Option<(Vec2, Real)> {
    let d = pa - pb;
    let r2 = d.norm2();
    if r2 < dc * dc && r2 > 0.0 {
        let r = r2.sqrt();
        let s = dc - r;
        Some((d * (kc * s / r), 0.5 * kc * s * s))
    } else {
        None
    }
}

/// A point-segment term of friction `zero`: point `a` against segment `[p, q]`. Returns the force
/// on `a`, the lever parameter `t` (the reaction is `-(1-t) F` on `p`, `-t F` on `q`) and the
/// energy, or `None` out of range.
#[inline(always)]
pub fn segment_term(a: Vec2, p: Vec2, q: Vec2, dc: Real, kc: Real) -> Option<(Vec2, Real, Real)> {
    let e = q - p;
    let e2 = e.norm2();
    let t = if e2 > 0.0 {
        ((a - p).dot(e) / e2).clamp(0.0, 1.0)
    } else {
        0.0
    };
    let d = a - (p + e * t);
    let r2 = d.norm2();
    if r2 < dc * dc && r2 > 0.0 {
        let r = r2.sqrt();
        let s = dc - r;
        Some((d * (kc * s / r), t, 0.5 * kc * s * s))
    } else {
        None
    }
}

/// Force that membrane B exerts on membrane A (A < B), summed over all active terms.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct PairForce {
    /// Vector sum of the contact forces B exerts on A's points.
    pub force: Vec2,
    /// Active contact terms.
    pub terms: u32,
}

/// The force field with its Verlet list: the one object the relaxers call.
#[derive(Clone, Debug)]
pub struct ForceField {
    /// Constants at the current pressure and box.
    pub params: ForceParams,
    /// Candidate pairs.
    pub nl: NeighborList,
    /// Verlet skin (a length).
    pub skin: Real,
    /// Wall forces from the last [`ForceField::compute`].
    pub walls: WallForces,
    /// Longest spring at the last [`ForceField::compute`].
    pub lmax: Real,
}

impl ForceField {
    /// A force field with an empty list (built on first use).
    pub fn new(params: ForceParams, skin: Real) -> Self {
        ForceField {
            params,
            nl: NeighborList::new(),
            skin,
            walls: WallForces::default(),
            lmax: 0.0,
        }
    }

    /// The distance beyond which no pair can interact, given the longest spring `lmax`.
    fn reach(&self, lmax: Real) -> Real {
        match self.params.friction {
            Friction::High => self.params.dc,
            Friction::Zero => self.params.dc + lmax,
        }
    }

    /// Rebuilds the Verlet list if the skin criterion asks for it.
    pub fn update_list(&mut self, pos: &[Vec2], lmax: Real) {
        let zero = self.params.friction == Friction::Zero;
        if self.nl.needs_rebuild(pos, lmax, zero) {
            // Reserve growth room for zero friction: a list built with l_max would be rebuilt at
            // once if springs keep stretching.
            let reach = self.reach(lmax);
            self.nl
                .build(pos, self.params.n_points, reach, self.skin, lmax);
        }
    }

    /// Forces on all points (overwrites `force`); updates [`ForceField::walls`] and
    /// [`ForceField::lmax`]. Cost O(points + candidate pairs): one fused pass over the rings
    /// (springs, pressure, walls, and the displacement check of the Verlet list), then one pass
    /// over the candidate pairs.
    pub fn compute(&mut self, pos: &[Vec2], force: &mut [Vec2]) {
        debug_assert_eq!(pos.len(), force.len());
        let n = self.params.n_points;
        let mut acc = RingAcc::new(self.nl.ref_pos().len() == pos.len());
        for (k, (ring, fring)) in pos
            .chunks_exact(n)
            .zip(force.chunks_exact_mut(n))
            .enumerate()
        {
            self.ring(k, ring, fring, &mut acc);
        }
        self.finish(pos, force, acc);
    }

    /// Moves every point with `kick(x, v, f)` (f: the force from the last evaluation), then
    /// computes the new forces, fused ring by ring so that each ring is updated and re-evaluated
    /// while it is in cache. Equivalent to a loop of `kick` followed by [`ForceField::compute`],
    /// bit for bit.
    pub fn advance_and_compute(
        &mut self,
        pos: &mut [Vec2],
        vel: &mut [Vec2],
        force: &mut [Vec2],
        mut kick: impl FnMut(&mut Vec2, &mut Vec2, Vec2),
    ) {
        let n = self.params.n_points;
        let mut acc = RingAcc::new(self.nl.ref_pos().len() == pos.len());
        for (k, ((ring, vring), fring)) in pos
            .chunks_exact_mut(n)
            .zip(vel.chunks_exact_mut(n))
            .zip(force.chunks_exact_mut(n))
            .enumerate()
        {
            for ((x, v), f) in ring.iter_mut().zip(vring.iter_mut()).zip(fring.iter()) {
                kick(x, v, *f);
            }
            self.ring(k, ring, fring, &mut acc);
        }
        self.finish(pos, force, acc);
    }

    #[inline(always)]
    fn ring(&self, k: usize, ring: &[Vec2], fring: &mut [Vec2], acc: &mut RingAcc) {
        let n = self.params.n_points;
        let rring = if acc.have_ref {
            &self.nl.ref_pos()[k * n..(k + 1) * n]
        } else {
            ring
        };
        match self.params.law {
            PressureLaw::L0 => ring_forces::<false>(&self.params, ring, rring, fring, acc),
            PressureLaw::Area => ring_forces::<true>(&self.params, ring, rring, fring, acc),
        }
    }

    fn finish(&mut self, pos: &[Vec2], force: &mut [Vec2], acc: RingAcc) {
        let lmax = acc.l2max.sqrt();
        self.lmax = lmax;
        self.walls = acc.walls;
        let disp2 = if acc.have_ref {
            acc.disp2
        } else {
            Real::INFINITY
        };
        let zero = self.params.friction == Friction::Zero;
        if self.nl.needs_rebuild_after(pos.len(), disp2, lmax, zero) {
            let reach = self.reach(lmax);
            self.nl
                .build(pos, self.params.n_points, reach, self.skin, lmax);
        }
        match self.params.friction {
            Friction::High => contacts_high(&self.params, &self.nl.pairs, pos, force),
            Friction::Zero => contacts_zero(&self.params, &self.nl.pairs, pos, force),
        }
    }

    /// Energy of every conservative term at `pos` (uses and refreshes the Verlet list).
    pub fn energy(&mut self, pos: &[Vec2]) -> Energy {
        let fp = self.params;
        let n = fp.n_points;
        let mut e = Energy::default();
        let mut lmax: Real = 0.0;
        for m in 0..pos.len() / n {
            let ring = &pos[m * n..(m + 1) * n];
            let mut area = 0.0;
            for s in 0..n {
                let (p, q) = (ring[s], ring[(s + 1) % n]);
                let l = (q - p).norm();
                lmax = lmax.max(l);
                e.springs += 0.5 * fp.eps * (l - fp.l0) * (l - fp.l0);
                area += 0.5 * p.cross(q);
            }
            if fp.law == PressureLaw::Area {
                e.pressure -= fp.p * area;
            }
        }
        let h = 0.5 * fp.dc;
        for p in pos {
            for g in [
                h - p.x,
                h - p.y,
                p.x - (fp.box_size - h),
                p.y - (fp.box_size - h),
            ] {
                if g > 0.0 {
                    e.walls += 0.5 * fp.kw * g * g;
                }
            }
        }
        self.update_list(pos, lmax);
        for &(a, b) in &self.nl.pairs {
            let (a, b) = (a as usize, b as usize);
            match fp.friction {
                Friction::High => {
                    if let Some((_, u)) = point_term(pos[a], pos[b], fp.dc, fp.kc) {
                        e.contacts += u;
                    }
                }
                Friction::Zero => {
                    let (na, nb) = (next_on_ring(a, n), next_on_ring(b, n));
                    if let Some((_, _, u)) = segment_term(pos[a], pos[b], pos[nb], fp.dc, fp.kc) {
                        e.contacts += u;
                    }
                    if let Some((_, _, u)) = segment_term(pos[b], pos[a], pos[na], fp.dc, fp.kc) {
                        e.contacts += u;
                    }
                    if let Some((_, u)) = point_term(pos[a], pos[b], fp.dc, fp.kc) {
                        e.contacts -= 2.0 * u;
                    }
                }
            }
        }
        e
    }

    /// Contact force between every pair of membranes in contact, keyed `(A, B)` with `A < B`:
    /// the force B exerts on A and the number of active terms. Uses the current list, which
    /// [`ForceField::compute`] keeps valid.
    pub fn pair_forces(&self, pos: &[Vec2]) -> BTreeMap<(u32, u32), PairForce> {
        let fp = self.params;
        let n = fp.n_points;
        let mut out: BTreeMap<(u32, u32), PairForce> = BTreeMap::new();
        for &(a, b) in &self.nl.pairs {
            let (a, b) = (a as usize, b as usize);
            let key = ((a / n) as u32, (b / n) as u32);
            let mut f = Vec2::ZERO;
            let mut terms = 0;
            match fp.friction {
                Friction::High => {
                    if let Some((fa, _)) = point_term(pos[a], pos[b], fp.dc, fp.kc) {
                        f += fa;
                        terms += 1;
                    }
                }
                Friction::Zero => {
                    let (na, nb) = (next_on_ring(a, n), next_on_ring(b, n));
                    if let Some((fa, _, _)) = segment_term(pos[a], pos[b], pos[nb], fp.dc, fp.kc) {
                        f += fa;
                        terms += 1;
                    }
                    // b against A's segment: the reaction on A's points is -F_b.
                    if let Some((fb, _, _)) = segment_term(pos[b], pos[a], pos[na], fp.dc, fp.kc) {
                        f -= fb;
                        terms += 1;
                    }
                    if let Some((fa, _)) = point_term(pos[a], pos[b], fp.dc, fp.kc) {
                        f -= fa * 2.0;
                    }
                }
            }
            if terms > 0 {
                let e = out.entry(key).or_default();
                e.force += f;
                e.terms += terms;
            }
        }
        out
    }
}

/// What the ring pass accumulates across rings.
struct RingAcc {
    l2max: Real,
    walls: WallForces,
    /// Largest squared displacement from the list's reference positions.
    disp2: Real,
    have_ref: bool,
}

impl RingAcc {
    fn new(have_ref: bool) -> Self {
        RingAcc {
            l2max: 0.0,
            walls: WallForces::default(),
            disp2: 0.0,
            have_ref,
        }
    }
}

/// Springs, pressure and walls of one ring (overwrites `fring`), the longest spring, and the
/// largest displacement since the Verlet list was built (`rring`: reference positions).
#[inline(always)]
fn ring_forces<const AREA: bool>(
    fp: &ForceParams,
    ring: &[Vec2],
    rring: &[Vec2],
    fring: &mut [Vec2],
    acc: &mut RingAcc,
) {
    let n = ring.len();
    let (eps, l0) = (fp.eps, fp.l0);
    let half_p = 0.5 * fp.p;
    let half_pl0 = 0.5 * fp.p * fp.l0;
    let h = 0.5 * fp.dc;
    let hi = fp.box_size - h;
    let kw = fp.kw;
    // Per spring s: a_s = sigma_s eta_s (pulls x_s forward), w_s = pressure push on both ends.
    // Force on point i: a_i + w_i - a_{i-1} + w_{i-1}, plus the walls. Maxima use a plain
    // compare-select (NaN is caught by the relaxers' finiteness check on forces).
    #[inline(always)]
    fn bigger(m: Real, x: Real) -> Real {
        if x > m { x } else { m }
    }
    let spring = |d: Vec2| -> (Vec2, Vec2, Real) {
        let l2 = d.norm2();
        let l = l2.sqrt();
        let inv = 1.0 / l;
        let a = d * (eps * (1.0 - l0 * inv));
        let w = d.perp_right() * if AREA { half_p } else { half_pl0 * inv };
        (a, w, l2)
    };
    let mut w = acc.walls;
    let mut disp2 = acc.disp2;
    let mut l2max = acc.l2max;
    let mut point = |p: Vec2, r: Vec2, a: Vec2, sw: Vec2, pa: Vec2, pw: Vec2| -> Vec2 {
        let wl = kw * (h - p.x).max(0.0);
        let wr = kw * (p.x - hi).max(0.0);
        let wb = kw * (h - p.y).max(0.0);
        let wt = kw * (p.y - hi).max(0.0);
        w.left += wl;
        w.right += wr;
        w.bottom += wb;
        w.top += wt;
        disp2 = bigger(disp2, (p - r).norm2());
        a + sw - pa + pw + Vec2::new(wl - wr, wb - wt)
    };
    let (first_a, first_w, l2) = spring(ring[0] - ring[n - 1]);
    l2max = bigger(l2max, l2);
    let (mut pa, mut pw) = (first_a, first_w);
    for s in 0..n - 1 {
        let p = ring[s];
        let (a, sw, l2) = spring(ring[s + 1] - p);
        l2max = bigger(l2max, l2);
        fring[s] = point(p, rring[s], a, sw, pa, pw);
        pa = a;
        pw = sw;
    }
    // the closing spring (n-1 -> 0) is the one computed first
    fring[n - 1] = point(ring[n - 1], rring[n - 1], first_a, first_w, pa, pw);
    acc.walls = w;
    acc.disp2 = disp2;
    acc.l2max = l2max;
}

/// Friction `high`: central point-point repulsion over the candidate pairs.
fn contacts_high(fp: &ForceParams, pairs: &[(u32, u32)], pos: &[Vec2], force: &mut [Vec2]) {
    let (dc, kc) = (fp.dc, fp.kc);
    let dc2 = dc * dc;
    for &(a, b) in pairs {
        let (a, b) = (a as usize, b as usize);
        let d = pos[a] - pos[b];
        let r2 = d.norm2();
        if r2 < dc2 && r2 > 0.0 {
            let r = r2.sqrt();
            let f = d * (kc * (dc - r) / r);
            force[a] += f;
            force[b] -= f;
        }
    }
}

/// Friction `zero`: each point against the other membrane's polygon, both ways.
fn contacts_zero(fp: &ForceParams, pairs: &[(u32, u32)], pos: &[Vec2], force: &mut [Vec2]) {
    let (dc, kc) = (fp.dc, fp.kc);
    let n = fp.n_points;
    for &(a, b) in pairs {
        let (a, b) = (a as usize, b as usize);
        let (na, nb) = (next_on_ring(a, n), next_on_ring(b, n));
        if let Some((f, t, _)) = segment_term(pos[a], pos[b], pos[nb], dc, kc) {
            force[a] += f;
            force[b] -= f * (1.0 - t);
            force[nb] -= f * t;
        }
        if let Some((f, t, _)) = segment_term(pos[b], pos[a], pos[na], dc, kc) {
            force[b] += f;
            force[a] -= f * (1.0 - t);
            force[na] -= f * t;
        }
        if let Some((f, _)) = point_term(pos[a], pos[b], dc, kc) {
            force[a] -= f * 2.0;
            force[b] += f * 2.0;
        }
    }
}

/// Net inflation force on each membrane summed over all membranes (MODEL.md section 2): zero under
/// law `area`, generally not under law `l0`.
pub fn inflation_net_force(fp: &ForceParams, pos: &[Vec2]) -> Vec2 {
    let n = fp.n_points;
    let mut sum = Vec2::ZERO;
    for ring in pos.chunks_exact(n) {
        for s in 0..n {
            let d = ring[(s + 1) % n] - ring[s];
            let w = match fp.law {
                PressureLaw::Area => d.perp_right() * (0.5 * fp.p),
                PressureLaw::L0 => d.perp_right() * (0.5 * fp.p * fp.l0 / d.norm()),
            };
            sum += w * 2.0;
        }
    }
    sum
}
