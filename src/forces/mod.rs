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
//!
//! ## Layout
//! * [`terms`]: the contact terms of one point pair or point-segment pair, ring arithmetic, the
//!   net inflation force;
//! * `ring`: springs, pressure and walls of one ring;
//! * `contacts`: the contact passes over the candidate pairs;
//! * `reduce`: FIRE's reductions ([`PassStats`]);
//! * `step`: the integrator update ([`Kick`]) and the one-sweep step;
//! * [`kernels`]: instruction sets as capabilities ([`Isa`]) and the kernels each one provides;
//!   `avx2`: the AVX2 intrinsics;
//! * [`neighbors`]: the Verlet list built from a cell list, with its sweep schedule.

#[cfg(target_arch = "x86_64")]
mod avx2;
mod contacts;
pub mod kernels;
pub mod laws;
pub mod neighbors;
mod reduce;
mod ring;
mod step;
pub mod terms;

use crate::math::{Real, Vec2};
use crate::params::{Friction, PressureLaw, SceneParams};
use contacts::ContactScratch;
#[cfg(target_arch = "x86_64")]
pub use kernels::Avx2Token;
pub use kernels::Isa;
use kernels::{Kernels, with_kernels};
pub use laws::MixedLaws;
pub use neighbors::NeighborList;
pub use reduce::PassStats;
use reduce::StatAcc;
use ring::{RingAcc, RingScratch};
use std::collections::BTreeMap;
pub use step::Kick;
pub use terms::{RingIndex, inflation_net_force, point_term, segment_term};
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
    /// Box side L (the box is `[0, L]^2`, or `[0, L s] x [0, L / s]` under pure shear).
    pub box_size: Real,
    /// Pure-shear factor s of the box (1: square).
    pub box_shear: Real,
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
            box_shear: 1.0,
            n_points: scene.n_points,
        }
    }

    /// The box's sides `(L_x, L_y)` = `(L s, L / s)`, exactly `(L, L)` for a square box.
    pub fn sides(&self) -> (Real, Real) {
        box_sides(self.box_size, self.box_shear)
    }
}

/// Sides `(L s, L / s)` of a box of side `L` under pure shear `s` (area `L^2`).
pub fn box_sides(l: Real, s: Real) -> (Real, Real) {
    (l * s, l / s)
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
    /// Instruction set of the kernels ([`Isa::detect`] by default; [`ForceField::set_isa`]).
    isa: Isa,
    /// Steps as one sweep over the rings (default), or as separate passes over all points
    /// (kick and ring forces, list check, contacts, reductions): the same forces, for
    /// benchmarks and tests.
    pub fused: bool,
    /// Sweeps that stopped near the end of the list's life, checked it and went on (diagnostic).
    pub resumes: u64,
    /// Sweeps that stopped and redid the step with a new list (diagnostic).
    pub redos: u64,
    /// Friction `mixed`: the law of each membrane pair (see [`ForceField::set_mixed_laws`]).
    laws: MixedLaws,
    /// Per-ring reductions of the fused sweep.
    ring_stats: Vec<StatAcc>,
    scratch: RingScratch,
    contact_scratch: ContactScratch,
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
            laws: MixedLaws::default(),
            ring_stats: Vec::new(),
            scratch: RingScratch::default(),
            contact_scratch: ContactScratch::default(),
        }
    }

    /// Friction `mixed`: the law of each membrane pair. The list is rebuilt at the next
    /// evaluation; other frictions ignore it. Until it is set, no pair uses law `high`.
    pub fn set_mixed_laws(&mut self, laws: MixedLaws) {
        self.laws = laws;
        self.nl = NeighborList::new();
    }

    /// Friction `mixed` with rule `both` and these per-membrane flags (see
    /// [`ForceField::set_mixed_laws`]).
    pub fn set_frictional(&mut self, flags: Vec<bool>) {
        self.set_mixed_laws(MixedLaws::Membranes {
            flags,
            either: false,
        });
    }

    /// The laws of [`ForceField::set_mixed_laws`].
    pub fn mixed_laws(&self) -> &MixedLaws {
        &self.laws
    }

    /// Whether membrane `k`'s own surface is frictional: every membrane for friction `high`,
    /// none for `zero`, its flag for `mixed` under rules `both` and `either`; `None` under rule
    /// `pairs`, where the law belongs to each pair of membranes and not to a membrane.
    pub fn membrane_is_frictional(&self, k: usize) -> Option<bool> {
        match self.params.friction {
            Friction::High => Some(true),
            Friction::Zero => Some(false),
            Friction::Mixed => self.laws.membrane(k),
        }
    }

    /// True when the contact between membranes `a` and `b` uses law `high`.
    pub fn pair_is_high(&self, a: usize, b: usize) -> bool {
        match self.params.friction {
            Friction::High => true,
            Friction::Zero => false,
            Friction::Mixed => self.laws.high(a, b),
        }
    }

    /// True when the list's reach grows with the longest spring (segment terms).
    fn lmax_matters(&self) -> bool {
        self.params.friction != Friction::High
    }

    /// What rounding can add to one point's displacement in one move beyond the step it was
    /// given: half an ulp of each coordinate, for points within a few box sides of the origin
    /// (the walls keep them there). Added to every step of the Verlet-list bound.
    fn round_step(&self) -> Real {
        let (lx, ly) = self.params.sides();
        4.0 * Real::EPSILON * lx.max(ly)
    }

    /// The distance beyond which no pair can interact, given the longest spring `lmax`.
    fn reach(&self, lmax: Real) -> Real {
        match self.params.friction {
            Friction::High => self.params.dc,
            Friction::Zero | Friction::Mixed => self.params.dc + lmax,
        }
    }

    /// Rebuilds the Verlet list if the skin criterion asks for it.
    pub fn update_list(&mut self, pos: &[Vec2], lmax: Real) {
        if self.nl.needs_rebuild(pos, lmax, self.lmax_matters()) {
            self.rebuild_list(pos, lmax);
        }
    }

    /// Builds the Verlet list at `pos` (and friction `zero`'s terms), `lmax` the longest spring.
    fn rebuild_list(&mut self, pos: &[Vec2], lmax: Real) {
        let (n, dc) = (self.params.n_points, self.params.dc);
        self.nl.build(pos, n, self.reach(lmax), self.skin, lmax);
        // a margin for the rounding of the separations computed here and in the passes
        let range = dc + self.skin + 16.0 * self.round_step();
        match self.params.friction {
            Friction::High => {}
            Friction::Zero => self.nl.build_terms(pos, n, range, None),
            Friction::Mixed => self.nl.build_terms(pos, n, range, Some(&self.laws)),
        }
    }

    /// Forces on all points (overwrites `force`) at any positions; updates
    /// [`ForceField::walls`] and [`ForceField::lmax`]. Cost O(points + candidate pairs): one
    /// fused pass over the rings (springs, pressure, walls), the exact displacement check of the
    /// Verlet list, then one pass over the candidate pairs.
    pub fn compute(&mut self, pos: &[Vec2], force: &mut [Vec2]) {
        debug_assert_eq!(pos.len(), force.len());
        with_kernels!(self.isa, k => {
            let mut acc = RingAcc::new();
            self.ring_pass_with(k, pos, force, &mut acc);
            self.finish_with(k, pos, force, acc, None, false);
        })
    }

    /// The instruction set of the kernels.
    pub fn isa(&self) -> Isa {
        self.isa
    }

    /// Runs the kernels of `isa` (every choice gives the same bits; an [`Isa`] exists only for
    /// a CPU that runs it).
    pub fn set_isa(&mut self, isa: Isa) {
        self.isa = isa;
    }

    /// Springs, pressure and walls of every ring (overwrites `force`).
    fn ring_pass_with<K: Kernels>(
        &mut self,
        k: K,
        pos: &[Vec2],
        force: &mut [Vec2],
        acc: &mut RingAcc,
    ) {
        let n = self.params.n_points;
        self.scratch.fit(n);
        for (ring, fring) in pos.chunks_exact(n).zip(force.chunks_exact_mut(n)) {
            k.ring_forces(&self.params, &mut self.scratch, ring, fring, acc);
        }
    }

    /// FIRE's reductions ([`PassStats`]) of `force` and `vel`: per ring, then summed over the
    /// rings in ring order, as [`ForceField::advance_and_compute`] does (so the same bits).
    pub fn stats(&self, force: &[Vec2], vel: &[Vec2]) -> PassStats {
        with_kernels!(self.isa, k => self.stats_with(k, force, vel))
    }

    fn stats_with<K: Kernels>(&self, k: K, force: &[Vec2], vel: &[Vec2]) -> PassStats {
        let n = self.params.n_points;
        let mut st = StatAcc::default();
        for (f, v) in force.chunks_exact(n).zip(vel.chunks_exact(n)) {
            let mut ring = StatAcc::default();
            k.stats_ring(&mut ring, f, v);
            st.add(&ring);
        }
        st.finish()
    }

    /// Keeps the Verlet list valid (`step`: the bound on this kick's largest step, `None` after
    /// an arbitrary move), then adds the contact forces.
    fn finish_with<K: Kernels>(
        &mut self,
        k: K,
        pos: &[Vec2],
        force: &mut [Vec2],
        acc: RingAcc,
        step: Option<Real>,
        rebuild: bool,
    ) {
        let lmax = acc.l2max.sqrt();
        self.lmax = lmax;
        self.walls = acc.walls;
        let zero = self.lmax_matters();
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
                d1 + d2 <= (span + 2.0 * t) * (1.0 + 1e-9)
                    || pos.iter().any(|p| !(p.x.is_finite() && p.y.is_finite()))
            });
            self.nl.set_disp_bound(span, t);
        } else {
            let (d1, d2) = self.nl.largest_displacements(pos);
            if rebuild || self.nl.needs_rebuild_span(n_pos, d1 + d2, lmax, zero) {
                self.rebuild_list(pos, lmax);
            } else {
                self.nl.set_disp_bound(d1 + d2, 0.0);
            }
        }
        step::contacts(
            k,
            &self.params,
            &self.nl,
            None,
            pos,
            force,
            &mut self.contact_scratch,
        );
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
        let (lx, ly) = fp.sides();
        for p in pos {
            for g in [h - p.x, h - p.y, p.x - (lx - h), p.y - (ly - h)] {
                if g > 0.0 {
                    e.walls += 0.5 * fp.kw * g * g;
                }
            }
        }
        self.update_list(pos, lmax);
        let high_pairs = match fp.friction {
            Friction::High => &self.nl.pairs[..],
            _ => &self.nl.hpairs[..],
        };
        for &(a, b) in high_pairs {
            if let Some((_, u)) = point_term(pos[a as usize], pos[b as usize], fp.dc, fp.kc) {
                e.contacts += u;
            }
        }
        match fp.friction {
            Friction::High => {}
            Friction::Zero | Friction::Mixed => {
                for &[p, s, q] in &self.nl.terms {
                    let (x, y, z) = (pos[p as usize], pos[s as usize], pos[q as usize]);
                    if q == s {
                        if let Some((_, u)) = point_term(x, y, fp.dc, fp.kc) {
                            e.contacts -= 2.0 * u;
                        }
                    } else if let Some((_, _, u)) = segment_term(x, y, z, fp.dc, fp.kc) {
                        e.contacts += u;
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
        let n = fp.n_points as u32;
        let mut out: BTreeMap<(u32, u32), PairForce> = BTreeMap::new();
        let mut add = |(a, b): (u32, u32), f: Vec2, terms: u32| {
            if terms > 0 {
                let e = out.entry((a / n, b / n)).or_default();
                e.force += f;
                e.terms += terms;
            }
        };
        let high_pairs = match fp.friction {
            Friction::High => &self.nl.pairs[..],
            _ => &self.nl.hpairs[..],
        };
        for &(a, b) in high_pairs {
            if let Some((fa, _)) = point_term(pos[a as usize], pos[b as usize], fp.dc, fp.kc) {
                add((a, b), fa, 1);
            }
        }
        match fp.friction {
            Friction::High => {}
            Friction::Zero | Friction::Mixed => {
                // the terms of one point pair (a, b) are consecutive: sum them, then add the sum
                let mut cur = None;
                let (mut f, mut terms) = (Vec2::ZERO, 0);
                for &[p, s, q] in &self.nl.terms {
                    let pair = (p.min(s), p.max(s));
                    if cur != Some(pair) {
                        if let Some(c) = cur {
                            add(c, f, terms);
                        }
                        (cur, f, terms) = (Some(pair), Vec2::ZERO, 0);
                    }
                    let (x, y, z) = (pos[p as usize], pos[s as usize], pos[q as usize]);
                    if q == s {
                        if let Some((fa, _)) = point_term(x, y, fp.dc, fp.kc) {
                            f -= fa * 2.0;
                        }
                    } else if let Some((fp_, _, _)) = segment_term(x, y, z, fp.dc, fp.kc) {
                        // the force on p; when p is on B (p > s) the reaction on A is -F_p
                        if p < s {
                            f += fp_;
                        } else {
                            f -= fp_;
                        }
                        terms += 1;
                    }
                }
                if let Some(c) = cur {
                    add(c, f, terms);
                }
            }
        }
        out
    }
}
#[cfg(test)]
mod tests {

    /// Friction `zero`'s blocked contact pass adds exactly the forces of the plain loop over
    /// its terms, bit for bit, on every instruction set, and the terms of a list of pairs add
    /// exactly what the pairs' three terms add: for lists of every length around the block size
    /// and the groups of 4, terms in range and out of range, at zero distance, on zero-length
    /// segments and at NaN.
    #[test]
    fn zero_friction_contacts_are_bitwise_the_plain_loop_on_every_instruction_set() {
        use super::contacts::{
            CONTACT_BLOCK, ContactScratch, contacts_zero_pairs_reference, contacts_zero_reference,
        };
        use super::kernels::Kernels;
        use super::terms::{RingIndex, point_term, segment_term};
        use crate::math::Vec2;
        use crate::params::{Friction, PressureLaw};
        use rand::{RngExt, SeedableRng};
        let (n, rings) = (12usize, 40usize);
        let mut rng = rand_pcg::Pcg64Mcg::seed_from_u64(11);
        let mut pos: Vec<Vec2> = (0..n * rings)
            .map(|_| Vec2::new(rng.random::<f64>() * 3.0, rng.random::<f64>() * 3.0))
            .collect();
        pos[5] = pos[4]; // a zero-length segment
        pos[30] = pos[77]; // two points at zero distance
        pos[100] = Vec2::new(f64::NAN, 1.0);
        let fp = super::ForceParams {
            eps: 1.0,
            l0: 0.25,
            p: 1.0,
            law: PressureLaw::L0,
            friction: Friction::Zero,
            dc: 0.35,
            kc: 10.0,
            kw: 10.0,
            box_size: 3.0,
            box_shear: 1.0,
            n_points: n,
        };
        let bits = |f: &[Vec2]| -> Vec<(u64, u64)> {
            f.iter().map(|v| (v.x.to_bits(), v.y.to_bits())).collect()
        };
        let ri = RingIndex::new(n);
        let mut hits = [0usize; 3];
        for len in [0, 1, 2, 3, 4, 5, 7, 64, 85, 86, 87, 300, 1000] {
            let mut pairs: Vec<(u32, u32)> = Vec::new();
            while pairs.len() < len {
                let a = rng.random_range(0..(n * rings) as u32);
                let b = rng.random_range(0..(n * rings) as u32);
                if a / n as u32 != b / n as u32 {
                    pairs.push((a, b));
                }
            }
            if len > 3 {
                pairs[0] = (4, 60);
                pairs[1] = (30, 77);
                pairs[2] = (100, 200);
            }
            // every term of every pair, in the list's order
            let terms: Vec<[u32; 3]> = pairs
                .iter()
                .flat_map(|&(a, b)| {
                    let (na, nb) = (ri.next(a as usize) as u32, ri.next(b as usize) as u32);
                    [[a, b, nb], [b, a, na], [a, b, b]]
                })
                .collect();
            let mut want = vec![Vec2::ZERO; n * rings];
            contacts_zero_reference(&fp, &terms, &pos, &mut want);
            let mut by_pairs = vec![Vec2::ZERO; n * rings];
            contacts_zero_pairs_reference(&fp, &pairs, &pos, &mut by_pairs);
            assert_eq!(bits(&by_pairs), bits(&want), "{len} pairs as terms");
            for isa in super::Isa::available() {
                let mut got = vec![Vec2::ZERO; n * rings];
                let mut cs = ContactScratch::default();
                super::kernels::with_kernels!(isa, k => k.contacts_zero(&fp, &terms, &pos, &mut got, &mut cs));
                assert_eq!(
                    bits(&got),
                    bits(&want),
                    "{} terms on {}",
                    terms.len(),
                    isa.name()
                );
            }
            for &(a, b) in &pairs {
                let (a, b) = (a as usize, b as usize);
                let k = usize::from(
                    segment_term(pos[a], pos[b], pos[ri.next(b)], fp.dc, fp.kc).is_some(),
                ) + usize::from(
                    segment_term(pos[b], pos[a], pos[ri.next(a)], fp.dc, fp.kc).is_some(),
                ) + usize::from(point_term(pos[a], pos[b], fp.dc, fp.kc).is_some());
                hits[k.min(2)] += 1;
            }
        }
        // the blocks cover lengths around a block's
        const { assert!(3 * 86 > CONTACT_BLOCK && 3 * 85 < CONTACT_BLOCK) };
        // pairs with no term, one term and several terms in range all occur often
        assert!(hits.iter().all(|&h| h > 50), "{hits:?}");
    }

    /// The AVX2 selection of friction `high`'s contacts stores exactly what the portable one
    /// stores, bit for bit, for every block length (whole groups of 4 and every remainder) and
    /// every pattern of pairs in range, out of range, at zero distance and at NaN.
    #[cfg(target_arch = "x86_64")]
    #[test]
    #[cfg_attr(
        not(softgrain_host_avx2),
        ignore = "this CPU has no AVX2: only the portable kernels run here, nothing to compare"
    )]
    fn contact_selection_is_bitwise_the_same_on_every_instruction_set() {
        use super::avx2;
        use super::contacts::{CONTACT_BLOCK, ContactScratch, select_high};
        use super::kernels::Avx2Token;
        use crate::math::Vec2;
        use rand::{RngExt, SeedableRng};
        assert!(
            Avx2Token::detect().is_some(),
            "built on a CPU with AVX2, running on one without: rebuild here"
        );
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
}
