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
//! The hot path is [`ForceField::advance_and_compute`]: one sweep over the rings that, while a
//! ring is in cache, moves it, adds its springs, pressure and walls, then the contacts of the
//! Verlet pairs whose higher point is on it, and FIRE's reductions of the rings whose forces
//! are then final; the memory traffic per step is one read and one write of the state, whatever
//! N. [`ForceField::compute`] evaluates forces at any positions in separate passes, with the
//! same bits. [`ForceField::energy`] and [`ForceField::pair_forces`] reuse the same kernels for
//! tests and observables. Nothing here allocates per step.

#[cfg(target_arch = "x86_64")]
mod avx2;
pub mod neighbors;

use crate::math::{Real, Vec2, bigger, flat, flat_mut, rsqrt};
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

/// Ring arithmetic on point indices without integer division in the pair loops: `i mod n` by
/// Lemire's multiply-shift (D. Lemire, O. Kaser, N. Kurz, *Faster remainder by direct
/// computation*, Softw. Pract. Exp. 49, 953 (2019)), exact for indices below 2^32 (point indices
/// are `u32`).
#[derive(Clone, Copy, Debug)]
pub struct RingIndex {
    n: u64,
    m: u64,
}

impl RingIndex {
    /// Arithmetic for rings of `n >= 1` points.
    pub fn new(n: usize) -> Self {
        let n = n as u64;
        RingIndex {
            n,
            m: (u64::MAX / n).wrapping_add(1),
        }
    }

    /// `i mod n`, for `i < 2^32`.
    #[inline(always)]
    pub fn rem(self, i: usize) -> usize {
        debug_assert!(i as u64 <= u32::MAX as u64);
        let low = self.m.wrapping_mul(i as u64);
        ((low as u128 * self.n as u128) >> 64) as usize
    }

    /// Index of the next point on the same ring as point `i`.
    #[inline(always)]
    pub fn next(self, i: usize) -> usize {
        if self.rem(i + 1) == 0 {
            i + 1 - self.n as usize
        } else {
            i + 1
        }
    }
}

/// A point-point contact term: force on `a` (from `b`) and energy, or `None` out of range.
#[inline(always)]
pub fn point_term(pa: Vec2, pb: Vec2, dc: Real, kc: Real) -> Option<(Vec2, Real)> {
    let d = pa - pb;
    let r2 = d.norm2();
    if r2 < dc * dc && r2 > 0.0 {
        let inv = rsqrt(r2);
        let s = dc - r2 * inv;
        Some((d * (kc * (dc * inv - 1.0)), 0.5 * kc * s * s))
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
        let inv = rsqrt(r2);
        let s = dc - r2 * inv;
        Some((d * (kc * (dc * inv - 1.0)), t, 0.5 * kc * s * s))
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
    /// Instruction set of the ring pass ([`Isa::detect`] by default). Every choice gives
    /// bitwise-identical forces; `tests/physics.rs` checks it.
    pub isa: Isa,
    /// Steps as one sweep over the rings (default), or as separate passes over all points
    /// (kick and ring forces, list check, contacts, reductions): the same forces, for
    /// benchmarks and tests.
    pub fused: bool,
    /// Sweeps that stopped near the end of the list's life, checked it and went on (diagnostic).
    pub resumes: u64,
    /// Sweeps that stopped and redid the step with a new list (diagnostic).
    pub redos: u64,
    scratch: RingScratch,
    contact_scratch: ContactScratch,
}

/// Instruction set used by the ring pass. The arithmetic is the same IEEE operations in the same
/// order on all of them (fixed lanes, no fused multiply-add), so results do not depend on it.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Isa {
    /// Baseline code for the target (SSE2 on x86-64).
    Portable,
    /// 256-bit AVX2 vectors (x86-64 only, chosen at run time when the CPU has them).
    Avx2,
}

impl Isa {
    /// The widest supported instruction set of this CPU.
    pub fn detect() -> Isa {
        #[cfg(target_arch = "x86_64")]
        if std::arch::is_x86_feature_detected!("avx2") {
            return Isa::Avx2;
        }
        Isa::Portable
    }

    /// Every instruction set this CPU can run (for tests and benchmarks).
    pub fn available() -> Vec<Isa> {
        let mut v = vec![Isa::Portable];
        if Isa::detect() == Isa::Avx2 {
            v.push(Isa::Avx2);
        }
        v
    }
}

/// The integrator update of one step, applied to every Cartesian component of every point (x,
/// v: a component of a position and of its velocity, f: of the force from the last evaluation):
///
/// `v' = keep v + force f` (just `force f` when `keep` is `None`: a restart from rest), then
/// `x' = x + back v + dt v'` (`x + dt v'` when `back` is `None`).
///
/// FIRE's steps, its restarts (FIRE 2.0's half step back) and damped Verlet's first half are all
/// of this form; a plain description rather than a closure lets the vector kernels take it.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Kick {
    /// Factor on the old velocity (`None`: the old velocity is dropped).
    pub keep: Option<Real>,
    /// Factor on the force.
    pub force: Real,
    /// Factor on the old velocity in the position update (`None`: none).
    pub back: Option<Real>,
    /// Factor on the new velocity in the position update.
    pub dt: Real,
}

/// One component of [`Kick`]; returns the step `x' - x`.
#[inline(always)]
fn kick_one<const KEEP: bool, const BACK: bool>(
    k: &Kick,
    x: &mut Real,
    v: &mut Real,
    f: Real,
) -> Real {
    let vn = if KEEP {
        *v * k.keep.unwrap_or(0.0) + f * k.force
    } else {
        f * k.force
    };
    let old = *x;
    let xn = if BACK {
        old + (*v * k.back.unwrap_or(0.0) + vn * k.dt)
    } else {
        old + vn * k.dt
    };
    *x = xn;
    *v = vn;
    xn - old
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
            isa: Isa::detect(),
            fused: true,
            resumes: 0,
            redos: 0,
            scratch: RingScratch::default(),
            contact_scratch: ContactScratch::default(),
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

    /// Forces on all points (overwrites `force`) at any positions; updates
    /// [`ForceField::walls`] and [`ForceField::lmax`]. Cost O(points + candidate pairs): one
    /// fused pass over the rings (springs, pressure, walls), the exact displacement check of the
    /// Verlet list, then one pass over the candidate pairs.
    pub fn compute(&mut self, pos: &[Vec2], force: &mut [Vec2]) {
        debug_assert_eq!(pos.len(), force.len());
        let mut acc = RingAcc::new();
        self.ring_pass(pos, force, &mut acc);
        self.finish(pos, force, acc, None, false);
    }

    /// Springs, pressure and walls of every ring (overwrites `force`).
    fn ring_pass(&mut self, pos: &[Vec2], force: &mut [Vec2], acc: &mut RingAcc) {
        self.scratch.fit(self.params.n_points);
        let (params, sc) = (&self.params, &mut self.scratch);
        match self.isa {
            #[cfg(target_arch = "x86_64")]
            // SAFETY: `Isa::Avx2` is only ever chosen after `is_x86_feature_detected!("avx2")`.
            Isa::Avx2 => unsafe { rings_avx2(params, pos, force, acc) },
            _ => rings(params, sc, pos, force, acc),
        }
    }

    /// Moves every point by `kick` (applied to each Cartesian component, with the force of the
    /// last evaluation), then computes the new forces, in one sweep over the rings (see the
    /// module notes), and returns FIRE's reductions of the new forces and velocities. With the
    /// same Verlet list, bit for bit the same as the kick as a plain loop followed by
    /// [`ForceField::compute`] and [`ForceField::stats`] (`tests/neighbors.rs`).
    ///
    /// `pos` must hold the positions of the previous [`ForceField::compute`] or
    /// [`ForceField::advance_and_compute`] call (call `compute` after moving points any other
    /// way): the Verlet list is kept valid by adding up the largest step of each kick, and checks
    /// against its reference positions only when that bound reaches the skin. Debug builds
    /// check the bound against the exact displacement at every step.
    pub fn advance_and_compute(
        &mut self,
        pos: &mut [Vec2],
        vel: &mut [Vec2],
        force: &mut [Vec2],
        kick: Kick,
    ) -> PassStats {
        match (kick.keep.is_some(), kick.back.is_some()) {
            (true, false) => self.advance::<true, false>(pos, vel, force, &kick),
            (true, true) => self.advance::<true, true>(pos, vel, force, &kick),
            (false, false) => self.advance::<false, false>(pos, vel, force, &kick),
            (false, true) => self.advance::<false, true>(pos, vel, force, &kick),
        }
    }

    fn advance<const KEEP: bool, const BACK: bool>(
        &mut self,
        pos: &mut [Vec2],
        vel: &mut [Vec2],
        force: &mut [Vec2],
        kick: &Kick,
    ) -> PassStats {
        let n = self.params.n_points;
        let mut acc = RingAcc::new();
        let mut st = StatAcc::default();
        self.scratch.fit(n);
        if !self.fused {
            return self.advance_passes::<KEEP, BACK>(pos, vel, force, kick);
        }
        let zero = self.params.friction == Friction::Zero;
        let n_pos = pos.len();
        let (mut span, steps) = self.nl.disp_bound();
        let mut steps = steps;
        let mut from = (0, 0);
        let mut resumed = false;
        loop {
            let nl = &self.nl;
            // The list serves ring r's pairs if the points moved so far (rings <= r, the only
            // ones these pairs touch) have not used up the skin.
            let safe = |acc: &RingAcc| {
                let t = steps + acc.step_bound();
                !nl.needs_rebuild_span(n_pos, span + 2.0 * t, acc.l2max.sqrt(), zero)
            };
            let (params, sc, cs) = (&self.params, &mut self.scratch, &mut self.contact_scratch);
            let stopped = match self.isa {
                #[cfg(target_arch = "x86_64")]
                // SAFETY: `Isa::Avx2` is only ever chosen after `is_x86_feature_detected!`.
                Isa::Avx2 => unsafe {
                    fused_avx2::<KEEP, BACK>(
                        params, nl, cs, from, pos, vel, force, kick, safe, &mut acc, &mut st,
                    )
                },
                _ => fused::<KEEP, BACK>(
                    params, nl, sc, cs, from, pos, vel, force, kick, safe, &mut acc, &mut st,
                ),
            };
            let Some((done, moved)) = stopped else {
                let t = steps + acc.step_bound();
                debug_assert!({
                    let (d1, d2) = self.nl.largest_displacements(pos);
                    d1 + d2 <= (span + 2.0 * t) * (1.0 + 1e-9) + 1e-12
                });
                self.nl.set_disp_bound(span, t);
                self.lmax = acc.l2max.sqrt();
                self.walls = acc.walls;
                return st.finish();
            };
            // Stopped with rings below `moved` moved and their ring forces done, contacts
            // pending from ring `done`. Check the list exactly on the state as it is (the
            // later rings not moved yet): if it holds with room for a few more steps like this
            // one, go on from there, counting only the later rings' steps. Once per step: a
            // list that close to its end is rebuilt.
            if !resumed {
                let (d1, d2) = self.nl.largest_displacements(pos);
                let lmax = acc.l2max.sqrt();
                let room = 8.0 * acc.step_bound();
                if !self
                    .nl
                    .needs_rebuild_span(n_pos, d1 + d2 + room, lmax, zero)
                {
                    span = d1 + d2;
                    steps = 0.0;
                    acc.step2 = [0.0; LANES];
                    from = (done, moved);
                    resumed = true;
                    self.resumes += 1;
                    continue;
                }
            }
            // The list has expired, is about to, or was never built: move the other rings,
            // rebuild the list and evaluate every force again (the same bits as a sweep with
            // the new list).
            let start = moved * n;
            for ((ring, vring), fring) in pos[start..]
                .chunks_exact_mut(n)
                .zip(vel[start..].chunks_exact_mut(n))
                .zip(force[start..].chunks_exact(n))
            {
                let mut a = RingAcc::new();
                match self.isa {
                    #[cfg(target_arch = "x86_64")]
                    // SAFETY: as above.
                    Isa::Avx2 => unsafe {
                        avx2::kick_ring::<KEEP, BACK>(kick, ring, vring, fring, &mut a)
                    },
                    _ => kick_ring::<KEEP, BACK>(kick, ring, vring, fring, &mut a),
                }
            }
            self.redos += 1;
            let mut acc = RingAcc::new();
            self.ring_pass(pos, force, &mut acc);
            self.finish(pos, force, acc, None, true);
            return self.stats(force, vel);
        }
    }

    /// [`ForceField::advance_and_compute`] as separate passes over all points.
    fn advance_passes<const KEEP: bool, const BACK: bool>(
        &mut self,
        pos: &mut [Vec2],
        vel: &mut [Vec2],
        force: &mut [Vec2],
        kick: &Kick,
    ) -> PassStats {
        let n = self.params.n_points;
        let mut acc = RingAcc::new();
        let (params, sc) = (&self.params, &mut self.scratch);
        for ((ring, vring), fring) in pos
            .chunks_exact_mut(n)
            .zip(vel.chunks_exact_mut(n))
            .zip(force.chunks_exact_mut(n))
        {
            match self.isa {
                #[cfg(target_arch = "x86_64")]
                // SAFETY: `Isa::Avx2` is only ever chosen after `is_x86_feature_detected!`.
                Isa::Avx2 => unsafe {
                    avx2::kick_ring::<KEEP, BACK>(kick, ring, vring, fring, &mut acc);
                    match params.law {
                        PressureLaw::L0 => {
                            avx2::ring_forces::<false>(params, ring, fring, &mut acc)
                        }
                        PressureLaw::Area => {
                            avx2::ring_forces::<true>(params, ring, fring, &mut acc)
                        }
                    }
                },
                _ => {
                    kick_ring::<KEEP, BACK>(kick, ring, vring, fring, &mut acc);
                    one_ring(params, sc, ring, fring, &mut acc);
                }
            }
        }
        let step = acc.step_bound();
        self.finish(pos, force, acc, Some(step), false);
        self.stats(force, vel)
    }

    /// FIRE's reductions ([`PassStats`]) of `force` and `vel`, summed over the rings in the
    /// order in which [`ForceField::advance_and_compute`] finalises them (so the same bits).
    /// The list must be current ([`ForceField::compute`] keeps it so).
    pub fn stats(&self, force: &[Vec2], vel: &[Vec2]) -> PassStats {
        let n = self.params.n_points;
        let nr = force.len() / n;
        let mut st = StatAcc::default();
        let mut one = |q: usize| {
            let (f, v) = (&force[q * n..(q + 1) * n], &vel[q * n..(q + 1) * n]);
            match self.isa {
                #[cfg(target_arch = "x86_64")]
                // SAFETY: `Isa::Avx2` is only ever chosen after `is_x86_feature_detected!("avx2")`.
                Isa::Avx2 => unsafe { avx2::stats_ring(&mut st, f, v) },
                _ => stats_ring(&mut st, f, v),
            }
        };
        if self.nl.fin_rings.len() == nr {
            for &q in &self.nl.fin_rings {
                one(q as usize);
            }
        } else {
            for q in 0..nr {
                one(q);
            }
        }
        st.finish()
    }

    /// Keeps the Verlet list valid (`step`: the bound on this kick's largest step, `None` after
    /// an arbitrary move), then adds the contact forces.
    fn finish(
        &mut self,
        pos: &[Vec2],
        force: &mut [Vec2],
        acc: RingAcc,
        step: Option<Real>,
        rebuild: bool,
    ) {
        let lmax = acc.l2max.sqrt();
        self.lmax = lmax;
        self.walls = acc.walls;
        let zero = self.params.friction == Friction::Zero;
        let n_pos = pos.len();
        // Cheap path: the bound span + 2 (steps so far + this step) on |dx_i| + |dx_j|.
        let (span, steps) = self.nl.disp_bound();
        let cheap = step.map(|s| steps + s).filter(|&t| {
            !self
                .nl
                .needs_rebuild_span(n_pos, span + 2.0 * t, lmax, zero)
        });
        if let Some(t) = cheap {
            debug_assert!({
                let (d1, d2) = self.nl.largest_displacements(pos);
                d1 + d2 <= (span + 2.0 * t) * (1.0 + 1e-9) + 1e-12
            });
            self.nl.set_disp_bound(span, t);
        } else {
            let (d1, d2) = self.nl.largest_displacements(pos);
            if rebuild || self.nl.needs_rebuild_span(n_pos, d1 + d2, lmax, zero) {
                let reach = self.reach(lmax);
                self.nl
                    .build(pos, self.params.n_points, reach, self.skin, lmax);
            } else {
                self.nl.set_disp_bound(d1 + d2, 0.0);
            }
        }
        match self.params.friction {
            Friction::High => {
                let (fp, pairs, cs) = (&self.params, &self.nl.pairs, &mut self.contact_scratch);
                match self.isa {
                    #[cfg(target_arch = "x86_64")]
                    // SAFETY: `Isa::Avx2` is only chosen after `is_x86_feature_detected!("avx2")`.
                    Isa::Avx2 => unsafe { contacts_high_avx2(fp, pairs, pos, force, cs) },
                    _ => contacts_high(fp, pairs, pos, force, cs),
                }
            }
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
        let ri = RingIndex::new(n);
        for &(a, b) in &self.nl.pairs {
            let (a, b) = (a as usize, b as usize);
            match fp.friction {
                Friction::High => {
                    if let Some((_, u)) = point_term(pos[a], pos[b], fp.dc, fp.kc) {
                        e.contacts += u;
                    }
                }
                Friction::Zero => {
                    let (na, nb) = (ri.next(a), ri.next(b));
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
        let ri = RingIndex::new(n);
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
                    let (na, nb) = (ri.next(a), ri.next(b));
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

#[inline(always)]
fn one_ring(
    params: &ForceParams,
    sc: &mut RingScratch,
    ring: &[Vec2],
    fring: &mut [Vec2],
    acc: &mut RingAcc,
) {
    match params.law {
        PressureLaw::L0 => ring_forces::<false>(params, ring, fring, sc, acc),
        PressureLaw::Area => ring_forces::<true>(params, ring, fring, sc, acc),
    }
}

/// The ring pass of [`ForceField::compute`].
#[inline(always)]
fn rings(
    params: &ForceParams,
    sc: &mut RingScratch,
    pos: &[Vec2],
    force: &mut [Vec2],
    acc: &mut RingAcc,
) {
    let n = params.n_points;
    for (ring, fring) in pos.chunks_exact(n).zip(force.chunks_exact_mut(n)) {
        one_ring(params, sc, ring, fring, acc);
    }
}

/// The portable kick of one ring.
#[inline(always)]
fn kick_ring<const KEEP: bool, const BACK: bool>(
    kick: &Kick,
    ring: &mut [Vec2],
    vring: &mut [Vec2],
    fring: &[Vec2],
    acc: &mut RingAcc,
) {
    let (xs, vs, fs) = (flat_mut(ring), flat_mut(vring), flat(fring));
    let m = xs.len();
    let whole = m / LANES * LANES;
    let st = &mut acc.step2;
    for ((xc, vc), fc) in xs[..whole]
        .chunks_exact_mut(LANES)
        .zip(vs[..whole].chunks_exact_mut(LANES))
        .zip(fs[..whole].chunks_exact(LANES))
    {
        for k in 0..LANES {
            let e = kick_one::<KEEP, BACK>(kick, &mut xc[k], &mut vc[k], fc[k]);
            st[k] = bigger(st[k], e * e);
        }
    }
    // m is even: a remainder is one (x, y) pair, in lanes 0 and 1
    for j in whole..m {
        let e = kick_one::<KEEP, BACK>(kick, &mut xs[j], &mut vs[j], fs[j]);
        st[j - whole] = bigger(st[j - whole], e * e);
    }
}

/// The single sweep of [`ForceField::advance_and_compute`], ring by ring while the ring is in
/// cache: kick it, its springs, pressure and walls, the contacts of the pairs whose higher point
/// is on it (their other points are on rings already moved), and the reductions of the rings
/// whose forces are now final; in batches of [`SWEEP_BATCH`] rings. `from = (p, m)`: rings
/// below p are done, rings p..m are moved and have their ring forces. Returns `Some((p, m))`
/// when it stopped in that state because `safe` says the list may no longer hold every pair;
/// the caller checks the list and resumes, or finishes the step the long way.
#[inline(always)]
#[allow(clippy::too_many_arguments)]
fn sweep<K, R, C, S>(
    n: usize,
    nl: &NeighborList,
    from: (usize, usize),
    pos: &mut [Vec2],
    vel: &mut [Vec2],
    force: &mut [Vec2],
    safe: impl Fn(&RingAcc) -> bool,
    acc: &mut RingAcc,
    st: &mut StatAcc,
    mut kick: K,
    mut ring_forces: R,
    mut contacts: C,
    mut stats: S,
) -> Option<(usize, usize)>
where
    K: FnMut(&mut [Vec2], &mut [Vec2], &[Vec2], &mut RingAcc),
    R: FnMut(&[Vec2], &mut [Vec2], &mut RingAcc),
    C: FnMut(&[(u32, u32)], &[Vec2], &mut [Vec2]),
    S: FnMut(&mut StatAcc, &[Vec2], &[Vec2]),
{
    let nr = pos.len() / n;
    if nl.ring_pairs.len() != nr + 1 || nl.fin_start.len() != nr + 1 {
        // no list for these points
        return Some(from);
    }
    // prefetching pays only once the state has left the caches
    #[cfg(target_arch = "x86_64")]
    let far = std::mem::size_of_val(pos) * 3 > PREFETCH_ABOVE_BYTES;
    let (mut pending, mut next) = from;
    while pending < nr {
        let end = (pending + SWEEP_BATCH).min(nr).max(next);
        while next < end {
            let (lo, hi) = (next * n, (next + 1) * n);
            #[cfg(target_arch = "x86_64")]
            if far && next + PREFETCH_AHEAD < nr {
                // ask for a ring a little ahead, so that its state streams in while this one
                // is computed
                let ahead = (next + PREFETCH_AHEAD) * n;
                prefetch(&pos[ahead..ahead + n]);
                prefetch(&vel[ahead..ahead + n]);
                prefetch(&force[ahead..ahead + n]);
            }
            kick(&mut pos[lo..hi], &mut vel[lo..hi], &force[lo..hi], acc);
            ring_forces(&pos[lo..hi], &mut force[lo..hi], acc);
            next += 1;
        }
        if !safe(acc) {
            return Some((pending, next));
        }
        let hi = end * n;
        let pr = &nl.pairs[nl.ring_pairs[pending] as usize..nl.ring_pairs[end] as usize];
        contacts(pr, &pos[..hi], &mut force[..hi]);
        for &q in &nl.fin_rings[nl.fin_start[pending] as usize..nl.fin_start[end] as usize] {
            let q = q as usize;
            stats(st, &force[q * n..(q + 1) * n], &vel[q * n..(q + 1) * n]);
        }
        pending = end;
    }
    None
}

/// Rings per batch of the sweep: moved together, then their contacts in one call (a few rings'
/// state stays in L1; the per-call overhead of the contact pass is shared).
const SWEEP_BATCH: usize = 4;

/// State size (positions, velocities, forces) above which the sweep prefetches.
#[cfg(target_arch = "x86_64")]
const PREFETCH_ABOVE_BYTES: usize = 1 << 20;

/// Rings ahead of the sweep whose state is prefetched.
#[cfg(target_arch = "x86_64")]
const PREFETCH_AHEAD: usize = 2;

/// Prefetches every cache line of `v` into L1 (a hint: no effect on results).
#[cfg(target_arch = "x86_64")]
#[inline(always)]
fn prefetch(v: &[Vec2]) {
    use std::arch::x86_64::{_MM_HINT_T0, _mm_prefetch};
    let p = v.as_ptr() as *const i8;
    let bytes = std::mem::size_of_val(v);
    let mut off = 0;
    while off < bytes {
        // SAFETY: prefetching never faults, and the address is inside `v`
        unsafe { _mm_prefetch::<_MM_HINT_T0>(p.add(off)) };
        off += 64;
    }
}

/// [`sweep`] with the portable kernels.
#[allow(clippy::too_many_arguments)]
fn fused<const KEEP: bool, const BACK: bool>(
    params: &ForceParams,
    nl: &NeighborList,
    sc: &mut RingScratch,
    cs: &mut ContactScratch,
    from: (usize, usize),
    pos: &mut [Vec2],
    vel: &mut [Vec2],
    force: &mut [Vec2],
    kick: &Kick,
    safe: impl Fn(&RingAcc) -> bool,
    acc: &mut RingAcc,
    st: &mut StatAcc,
) -> Option<(usize, usize)> {
    sweep(
        params.n_points,
        nl,
        from,
        pos,
        vel,
        force,
        safe,
        acc,
        st,
        |x, v, f, a| kick_ring::<KEEP, BACK>(kick, x, v, f, a),
        |x, f, a| one_ring(params, sc, x, f, a),
        |pr, x, f| match params.friction {
            Friction::High => contacts_high(params, pr, x, f, cs),
            Friction::Zero => contacts_zero(params, pr, x, f),
        },
        stats_ring,
    )
}

/// [`sweep`] with the AVX2 kernels.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
#[allow(clippy::too_many_arguments)]
fn fused_avx2<const KEEP: bool, const BACK: bool>(
    params: &ForceParams,
    nl: &NeighborList,
    cs: &mut ContactScratch,
    from: (usize, usize),
    pos: &mut [Vec2],
    vel: &mut [Vec2],
    force: &mut [Vec2],
    kick: &Kick,
    safe: impl Fn(&RingAcc) -> bool,
    acc: &mut RingAcc,
    st: &mut StatAcc,
) -> Option<(usize, usize)> {
    // closures inherit this function's target features, so the AVX2 kernels are safe to call
    sweep(
        params.n_points,
        nl,
        from,
        pos,
        vel,
        force,
        safe,
        acc,
        st,
        |x, v, f, a| avx2::kick_ring::<KEEP, BACK>(kick, x, v, f, a),
        |x, f, a| avx2::ring_forces_for_law(params, x, f, a),
        |pr, x, f| match params.friction {
            Friction::High => contacts_high_avx2(params, pr, x, f, cs),
            Friction::Zero => contacts_zero(params, pr, x, f),
        },
        |s, f, v| avx2::stats_ring(s, f, v),
    )
}

/// [`rings`] with the AVX2 ring kernel.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
fn rings_avx2(params: &ForceParams, pos: &[Vec2], force: &mut [Vec2], acc: &mut RingAcc) {
    let n = params.n_points;
    for (ring, fring) in pos.chunks_exact(n).zip(force.chunks_exact_mut(n)) {
        avx2::ring_forces_for_law(params, ring, fring, acc);
    }
}

/// FIRE's reductions over the forces and velocities of a pass: `F.v`, `sum |F|^2`, `sum |v|^2`
/// and `max |F|^2` (NaN when a force is not finite).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct PassStats {
    /// `sum F.v`.
    pub fv: Real,
    /// `sum |F|^2`.
    pub f2sum: Real,
    /// `sum |v|^2`.
    pub v2sum: Real,
    /// `max |F|^2`, NaN if any force is not finite.
    pub fmax2: Real,
}

/// Lanes of [`PassStats`]' sums.
const STAT_LANES: usize = 8;

/// Accumulators of [`PassStats`] in fixed lanes (lane = flat component index mod 8 from each
/// ring's start), so that the sums are the same whatever vector width runs them.
#[derive(Clone, Copy, Debug, Default)]
pub(crate) struct StatAcc {
    fv: [Real; STAT_LANES],
    ff: [Real; STAT_LANES],
    vv: [Real; STAT_LANES],
    fm: [Real; STAT_LANES / 2],
}

impl StatAcc {
    fn finish(&self) -> PassStats {
        let sum = |a: [Real; STAT_LANES]| {
            ((a[0] + a[1]) + (a[2] + a[3])) + ((a[4] + a[5]) + (a[6] + a[7]))
        };
        let f2sum = sum(self.ff);
        let fm = &self.fm;
        let fmax2 = if f2sum.is_finite() {
            bigger(bigger(fm[0], fm[1]), bigger(fm[2], fm[3]))
        } else {
            Real::NAN
        };
        PassStats {
            fv: sum(self.fv),
            f2sum,
            v2sum: sum(self.vv),
            fmax2,
        }
    }
}

/// Adds one ring's forces and velocities to the reductions (portable).
#[inline(always)]
fn stats_ring(acc: &mut StatAcc, force: &[Vec2], vel: &[Vec2]) {
    const L: usize = STAT_LANES;
    let (f, v) = (flat(force), flat(vel));
    let StatAcc { fv, ff, vv, fm } = acc;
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
}

/// What the ring pass accumulates across rings.
struct RingAcc {
    l2max: Real,
    walls: WallForces,
    /// Largest squared step of the kick, per lane (lanes 0 and 2: x components, 1 and 3: y).
    step2: [Real; LANES],
}

impl RingAcc {
    fn new() -> Self {
        RingAcc {
            l2max: 0.0,
            walls: WallForces::default(),
            step2: [0.0; LANES],
        }
    }

    /// A bound on the largest displacement of a point in the kick: the largest x step and the
    /// largest y step, combined (never less than any one point's step).
    fn step_bound(&self) -> Real {
        (bigger(self.step2[0], self.step2[2]) + bigger(self.step2[1], self.step2[3])).sqrt()
    }
}

/// Lanes of the ring pass. Sums run over `LANES` fixed accumulators (lane = index mod `LANES`)
/// whatever the vector width the compiler picks, so results are bitwise the same on every
/// instruction set (and Rust never fuses multiply-add on its own).
const LANES: usize = 4;

/// Flat per-spring arrays of the ring pass, sized to one ring and padded to whole lanes, so that
/// the spring loop (a square root and a division per spring) vectorises.
#[derive(Clone, Debug, Default)]
pub(crate) struct RingScratch {
    dx: Vec<Real>,
    dy: Vec<Real>,
    l2: Vec<Real>,
    /// g_s as (x, y) pairs.
    g: Vec<Real>,
    /// h_{i-1} as (x, y) pairs at point i (one spring longer, for the shift).
    hs: Vec<Real>,
}

impl RingScratch {
    fn fit(&mut self, n: usize) {
        let len = n.div_ceil(LANES) * LANES;
        if self.dx.len() != len {
            for (v, l) in [
                (&mut self.dx, len),
                (&mut self.dy, len),
                (&mut self.l2, len),
                (&mut self.g, 2 * len),
                (&mut self.hs, 2 * len + 2),
            ] {
                v.clear();
                v.resize(l, 0.0);
            }
        }
    }
}

/// Springs, pressure and walls of one ring (overwrites `fring`) and the longest spring.
///
/// Per spring s (from point s to s+1, vector d_s): `a_s = sigma_s d_s / l_s` pulls point s
/// forward and s+1 back, and the pressure pushes both ends by `w_s`. Force on point i:
/// `g_i + h_{i-1}` with `g_s = a_s + w_s` and `h_s = w_s - a_s`, plus the walls. Three loops over
/// flat arrays, each of which vectorises: spring vectors, spring forces (across springs), and
/// point forces with the walls (across components).
#[inline(always)]
fn ring_forces<const AREA: bool>(
    fp: &ForceParams,
    ring: &[Vec2],
    fring: &mut [Vec2],
    sc: &mut RingScratch,
    acc: &mut RingAcc,
) {
    let n = ring.len();
    let len = sc.dx.len();
    debug_assert!(len >= n && len % LANES == 0 && sc.g.len() == 2 * len);
    let (eps, l0) = (fp.eps, fp.l0);
    let half_p = 0.5 * fp.p;
    let half_pl0 = 0.5 * fp.p * fp.l0;
    let h = 0.5 * fp.dc;
    let hi = fp.box_size - h;
    let kw = fp.kw;

    // 1. spring vectors d_s = x_{s+1} - x_s; the padding repeats spring 0 (finite, and no
    // longer than the longest spring).
    {
        let (dx, dy) = (&mut sc.dx[..], &mut sc.dy[..]);
        for s in 0..n - 1 {
            dx[s] = ring[s + 1].x - ring[s].x;
            dy[s] = ring[s + 1].y - ring[s].y;
        }
        dx[n - 1] = ring[0].x - ring[n - 1].x;
        dy[n - 1] = ring[0].y - ring[n - 1].y;
        for s in n..len {
            dx[s] = dx[0];
            dy[s] = dy[0];
        }
    }

    // 2. per spring: g_s into g[s], h_s into h[s + 1] (the point it acts on), both as (x, y)
    // pairs, and l_s^2 into l2. A plain indexed loop with no reduction: the loop vectoriser takes
    // it whole.
    {
        let RingScratch { dx, dy, g, hs, l2 } = sc;
        let (dx, dy, l2) = (&dx[..len], &dy[..len], &mut l2[..len]);
        let (g, hs) = (&mut g[..2 * len], &mut hs[2..2 * len + 2]);
        for s in 0..len {
            let (x, y) = (dx[s], dy[s]);
            let d2 = x * x + y * y;
            let inv = 1.0 / d2.sqrt();
            let t = eps * (1.0 - l0 * inv);
            let q = if AREA { half_p } else { half_pl0 * inv };
            let (ax, ay) = (x * t, y * t);
            let (wx, wy) = (y * q, -x * q);
            g[2 * s] = ax + wx;
            g[2 * s + 1] = ay + wy;
            hs[2 * s] = wx - ax;
            hs[2 * s + 1] = wy - ay;
            l2[s] = d2;
        }
    }
    // point 0 is acted on by the closing spring n-1
    sc.hs[0] = sc.hs[2 * n];
    sc.hs[1] = sc.hs[2 * n + 1];
    let mut lm = [0.0 as Real; LANES];
    for c in sc.l2.chunks_exact(LANES) {
        for k in 0..LANES {
            lm[k] = bigger(lm[k], c[k]);
        }
    }

    // 3. per component (x and y alternate): springs plus walls. Lanes 0 and 2 hold x
    // components, 1 and 3 y components, so the lane sums give the four wall forces.
    #[inline(always)]
    fn pos0(g: Real) -> Real {
        if g > 0.0 { g } else { 0.0 }
    }
    let m = 2 * n;
    let (pf, ff) = (flat(ring), flat_mut(fring));
    let (g, hs) = (&sc.g[..m], &sc.hs[..m]);
    let mut lo = [0.0 as Real; LANES];
    let mut up = [0.0 as Real; LANES];
    #[inline(always)]
    fn component(
        k: usize,
        (c, gj, hj): (Real, Real, Real),
        f: &mut Real,
        (h, hi, kw): (Real, Real, Real),
        lo: &mut [Real; LANES],
        up: &mut [Real; LANES],
    ) {
        let (a, b) = (kw * pos0(h - c), kw * pos0(c - hi));
        lo[k] += a;
        up[k] += b;
        *f = (gj + hj) + (a - b);
    }
    let wall = (h, hi, kw);
    let chunks = pf
        .chunks_exact(LANES)
        .zip(g.chunks_exact(LANES))
        .zip(hs.chunks_exact(LANES))
        .zip(ff.chunks_exact_mut(LANES));
    for (((pc, gc), hc), fc) in chunks {
        for k in 0..LANES {
            let x = (pc[k], gc[k], hc[k]);
            component(k, x, &mut fc[k], wall, &mut lo, &mut up);
        }
    }
    // m is even: a remainder is one (x, y) pair, in lanes 0 and 1
    let whole = m / LANES * LANES;
    for j in whole..m {
        let x = (pf[j], g[j], hs[j]);
        component(j - whole, x, &mut ff[j], wall, &mut lo, &mut up);
    }
    acc.walls.left += lo[0] + lo[2];
    acc.walls.bottom += lo[1] + lo[3];
    acc.walls.right += up[0] + up[2];
    acc.walls.top += up[1] + up[3];
    acc.l2max = bigger(
        acc.l2max,
        bigger(bigger(lm[0], lm[1]), bigger(lm[2], lm[3])),
    );
}

/// Pairs per block of the contact pass (its scratch stays in L1).
const CONTACT_BLOCK: usize = 256;

/// Per-block scratch of the contact pass: the pairs in range and their separations.
#[derive(Clone, Debug)]
pub(crate) struct ContactScratch {
    idx: [u32; CONTACT_BLOCK],
    dx: [Real; CONTACT_BLOCK],
    dy: [Real; CONTACT_BLOCK],
    r2: [Real; CONTACT_BLOCK],
}

impl Default for ContactScratch {
    fn default() -> Self {
        ContactScratch {
            idx: [0; CONTACT_BLOCK],
            dx: [0.0; CONTACT_BLOCK],
            dy: [0.0; CONTACT_BLOCK],
            r2: [1.0; CONTACT_BLOCK],
        }
    }
}

/// Friction `high`: central point-point repulsion over the candidate pairs. Per block of pairs:
/// a branch-free pass keeps the pairs in range (about half of the candidates, in no predictable
/// pattern), a vectorised pass computes their force factors, and a last pass adds the forces in
/// pair order. Same operations, in the same order, as the plain loop over pairs.
#[inline(always)]
fn contacts_high(
    fp: &ForceParams,
    pairs: &[(u32, u32)],
    pos: &[Vec2],
    force: &mut [Vec2],
    cs: &mut ContactScratch,
) {
    contacts_high_with(fp, pairs, pos, force, cs, select_high)
}

/// [`contacts_high`] given the selection pass: `select(block, pos, dc^2, cs)` stores the pairs
/// of `block` in range (index in the block, separation, `r^2`) at the front of `cs`, in block
/// order, and returns how many there are.
#[inline(always)]
fn contacts_high_with(
    fp: &ForceParams,
    pairs: &[(u32, u32)],
    pos: &[Vec2],
    force: &mut [Vec2],
    cs: &mut ContactScratch,
    select: impl Fn(&[(u32, u32)], &[Vec2], Real, &mut ContactScratch) -> usize,
) {
    let (dc, kc) = (fp.dc, fp.kc);
    for block in pairs.chunks(CONTACT_BLOCK) {
        let m = select(block, pos, dc * dc, cs);
        // force factor kc (dc - r) / r = kc (dc / r - 1), stored over r2 (as in `point_term`)
        for r2 in &mut cs.r2[..m] {
            *r2 = kc * (dc * rsqrt(*r2) - 1.0);
        }
        for j in 0..m {
            let (a, b) = block[cs.idx[j] as usize];
            let f = Vec2::new(cs.dx[j], cs.dy[j]) * cs.r2[j];
            force[a as usize] += f;
            force[b as usize] -= f;
        }
    }
}

/// The selection pass of [`contacts_high`], branch-free (see [`contacts_high_with`]).
#[inline(always)]
fn select_high(block: &[(u32, u32)], pos: &[Vec2], dc2: Real, cs: &mut ContactScratch) -> usize {
    select_high_from(block, 0, 0, pos, dc2, cs)
}

/// [`select_high`] of `block[from..]`, with `m` pairs already selected; returns the new count.
#[inline(always)]
fn select_high_from(
    block: &[(u32, u32)],
    from: usize,
    mut m: usize,
    pos: &[Vec2],
    dc2: Real,
    cs: &mut ContactScratch,
) -> usize {
    for (k, &(a, b)) in block.iter().enumerate().skip(from) {
        let d = pos[a as usize] - pos[b as usize];
        let r2 = d.norm2();
        cs.idx[m] = k as u32;
        cs.dx[m] = d.x;
        cs.dy[m] = d.y;
        cs.r2[m] = r2;
        m += usize::from(r2 < dc2 && r2 > 0.0);
    }
    m
}

/// [`contacts_high`] compiled for AVX2, with the selection in AVX2 intrinsics
/// ([`avx2::select_high`]: the same values in the same order, so the same bits).
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
fn contacts_high_avx2(
    fp: &ForceParams,
    pairs: &[(u32, u32)],
    pos: &[Vec2],
    force: &mut [Vec2],
    cs: &mut ContactScratch,
) {
    contacts_high_with(fp, pairs, pos, force, cs, |b, x, d, c| {
        avx2::select_high(b, x, d, c)
    })
}

/// Friction `zero`: each point against the other membrane's polygon, both ways.
fn contacts_zero(fp: &ForceParams, pairs: &[(u32, u32)], pos: &[Vec2], force: &mut [Vec2]) {
    let (dc, kc) = (fp.dc, fp.kc);
    let ri = RingIndex::new(fp.n_points);
    for &(a, b) in pairs {
        let (a, b) = (a as usize, b as usize);
        let (na, nb) = (ri.next(a), ri.next(b));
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

#[cfg(test)]
mod tests {
    use super::RingIndex;

    /// The AVX2 selection of friction `high`'s contacts stores exactly what the portable one
    /// stores, bit for bit, for every block length (whole groups of 4 and every remainder) and
    /// every pattern of pairs in range, out of range, at zero distance and at NaN.
    #[cfg(target_arch = "x86_64")]
    #[test]
    fn contact_selection_is_bitwise_the_same_on_every_instruction_set() {
        use super::{CONTACT_BLOCK, ContactScratch, avx2, select_high};
        use crate::math::Vec2;
        use rand::{RngExt, SeedableRng};
        if !std::arch::is_x86_feature_detected!("avx2") {
            eprintln!("no AVX2 on this machine: nothing to compare");
            return;
        }
        let mut rng = rand_pcg::Pcg64Mcg::seed_from_u64(7);
        let mut pos: Vec<Vec2> = (0..500)
            .map(|_| Vec2::new(rng.random::<f64>(), rng.random::<f64>()))
            .collect();
        pos[17] = pos[3]; // a pair at zero distance is not a contact
        pos[41] = Vec2::new(f64::NAN, 0.5);
        let dc2 = 0.3 * 0.3;
        let mut counts = [0usize; 2];
        for len in (0..=CONTACT_BLOCK)
            .step_by(7)
            .chain([1, 2, 3, 4, 5, CONTACT_BLOCK - 1])
        {
            let mut block: Vec<(u32, u32)> = (0..len)
                .map(|_| (rng.random_range(0..500u32), rng.random_range(0..500u32)))
                .collect();
            if len > 2 {
                block[0] = (3, 17);
                block[1] = (41, 2);
            }
            let (mut p, mut v) = (ContactScratch::default(), ContactScratch::default());
            let mp = select_high(&block, &pos, dc2, &mut p);
            // SAFETY: AVX2 is present (checked above)
            let mv = unsafe { avx2::select_high(&block, &pos, dc2, &mut v) };
            assert_eq!(mp, mv, "block of {len}: pairs in range");
            assert_eq!(p.idx[..mp], v.idx[..mv], "block of {len}: indices");
            for (name, a, b) in [
                ("dx", &p.dx, &v.dx),
                ("dy", &p.dy, &v.dy),
                ("r2", &p.r2, &v.r2),
            ] {
                let bits = |x: &[f64]| x.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
                assert_eq!(bits(&a[..mp]), bits(&b[..mv]), "block of {len}: {name}");
            }
            counts[0] += mp;
            counts[1] += len - mp;
        }
        // both outcomes occur often
        assert!(counts[0] > 300 && counts[1] > 300, "{counts:?}");
    }

    #[test]
    fn ring_index_equals_division() {
        for n in [1usize, 2, 3, 7, 8, 13, 24, 32, 64, 100, 256, 1000, 4096] {
            let ri = RingIndex::new(n);
            let probe = (0..5000usize).chain((0..64).map(|k| u32::MAX as usize - k));
            for i in probe {
                assert_eq!(ri.rem(i), i % n, "{i} mod {n}");
                if i < u32::MAX as usize {
                    let next = if (i + 1) % n == 0 { i + 1 - n } else { i + 1 };
                    assert_eq!(ri.next(i), next, "next of {i} on rings of {n}");
                }
            }
        }
    }
}
