//! One integration step: the integrator update ([`Kick`]) and the single sweep over the rings
//! that moves each ring and computes its forces while it is in cache
//! ([`ForceField::advance_and_compute`]), generic over the instruction set's [`Kernels`].

use super::contacts::ContactScratch;
use super::kernels::{Kernels, with_kernels};
use super::reduce::{PassStats, StatAcc};
use super::ring::{LANES, RingAcc, RingScratch};
use super::{ForceField, ForceParams, NeighborList};
use crate::math::{Real, Vec2, bigger, flat, flat_mut};
use crate::params::Friction;
use std::ops::Range;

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
pub(super) fn kick_one<const KEEP: bool, const BACK: bool>(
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
/// The portable kick of one ring.
#[inline(always)]
pub(super) fn kick_ring<const KEEP: bool, const BACK: bool>(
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

impl ForceField {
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
        with_kernels!(self.isa, k => match (kick.keep.is_some(), kick.back.is_some()) {
            (true, false) => self.advance::<_, true, false>(k, pos, vel, force, &kick),
            (true, true) => self.advance::<_, true, true>(k, pos, vel, force, &kick),
            (false, false) => self.advance::<_, false, false>(k, pos, vel, force, &kick),
            (false, true) => self.advance::<_, false, true>(k, pos, vel, force, &kick),
        })
    }

    fn advance<K: Kernels, const KEEP: bool, const BACK: bool>(
        &mut self,
        k: K,
        pos: &mut [Vec2],
        vel: &mut [Vec2],
        force: &mut [Vec2],
        kick: &Kick,
    ) -> PassStats {
        let n = self.params.n_points;
        let mut acc = RingAcc::new();
        self.scratch.fit(n);
        if !self.fused {
            return self.advance_passes::<K, KEEP, BACK>(k, pos, vel, force, kick);
        }
        let zero = self.lmax_matters();
        let n_pos = pos.len();
        self.ring_stats.clear();
        self.ring_stats.resize(n_pos / n, StatAcc::default());
        let (mut span, steps) = self.nl.disp_bound();
        let mut steps = steps;
        let round = self.round_step();
        let mut from = (0, 0);
        let mut resumed = false;
        loop {
            let nl = &self.nl;
            // The list serves ring r's pairs if the points moved so far (rings <= r, the only
            // ones these pairs touch) have not used up the skin.
            let safe = |acc: &RingAcc| {
                let t = steps + acc.step_bound() + round;
                !nl.needs_rebuild_span(n_pos, span + 2.0 * t, acc.l2max.sqrt(), zero)
            };
            let mut sw = Sweep {
                fp: &self.params,
                nl,
                sc: &mut self.scratch,
                cs: &mut self.contact_scratch,
                acc: &mut acc,
                st: &mut self.ring_stats,
            };
            let stopped = sw.run::<K, KEEP, BACK>(k, from, pos, vel, force, kick, safe);
            let Some((done, moved)) = stopped else {
                let t = steps + acc.step_bound() + round;
                // (a state gone non-finite escapes the bound: the relaxation stops on it)
                debug_assert!({
                    let (d1, d2) = self.nl.largest_displacements(pos);
                    d1 + d2 <= (span + 2.0 * t) * (1.0 + 1e-9)
                        || pos.iter().any(|p| !(p.x.is_finite() && p.y.is_finite()))
                });
                self.nl.set_disp_bound(span, t);
                self.lmax = acc.l2max.sqrt();
                self.walls = acc.walls;
                return StatAcc::total(&self.ring_stats).finish();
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
                k.kick_ring::<KEEP, BACK>(kick, ring, vring, fring, &mut RingAcc::new());
            }
            self.redos += 1;
            let mut acc = RingAcc::new();
            self.ring_pass_with(k, pos, force, &mut acc);
            self.finish_with(k, pos, force, acc, None, true);
            return self.stats_with(k, force, vel);
        }
    }

    /// [`ForceField::advance_and_compute`] as separate passes over all points.
    fn advance_passes<K: Kernels, const KEEP: bool, const BACK: bool>(
        &mut self,
        k: K,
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
            k.kick_ring::<KEEP, BACK>(kick, ring, vring, fring, &mut acc);
            k.ring_forces(params, sc, ring, fring, &mut acc);
        }
        let step = acc.step_bound() + self.round_step();
        self.finish_with(k, pos, force, acc, Some(step), false);
        self.stats_with(k, force, vel)
    }
}

/// The state one sweep works on besides the points.
struct Sweep<'a> {
    fp: &'a ForceParams,
    nl: &'a NeighborList,
    sc: &'a mut RingScratch,
    cs: &'a mut ContactScratch,
    acc: &'a mut RingAcc,
    /// Each ring's reductions, set when the ring is final.
    st: &'a mut [StatAcc],
}

impl Sweep<'_> {
    /// The single sweep of [`ForceField::advance_and_compute`], ring by ring while the ring is
    /// in cache: kick it, its springs, pressure and walls, the contacts of the pairs whose
    /// higher point is on it (their other points are on rings already moved), and the
    /// reductions of the rings whose forces are now final; in batches of [`SWEEP_BATCH`]
    /// rings. `from = (p, m)`: rings below p are done, rings p..m are moved and have their ring
    /// forces. Returns `Some((p, m))` when it stopped in that state because `safe` says the list
    /// may no longer hold every pair; the caller checks the list and resumes, or finishes the
    /// step the long way.
    #[inline(always)]
    #[allow(
        clippy::too_many_arguments,
        reason = "the state of one step, borrowed apart"
    )]
    fn run<K: Kernels, const KEEP: bool, const BACK: bool>(
        &mut self,
        k: K,
        from: (usize, usize),
        pos: &mut [Vec2],
        vel: &mut [Vec2],
        force: &mut [Vec2],
        kick: &Kick,
        safe: impl Fn(&RingAcc) -> bool,
    ) -> Option<(usize, usize)> {
        let (n, nl) = (self.fp.n_points, self.nl);
        let nr = pos.len() / n;
        let keyed = match self.fp.friction {
            Friction::High => nl.ring_pairs.len(),
            Friction::Zero => nl.ring_terms.len(),
            Friction::Mixed => nl.ring_terms.len().min(nl.ring_hpairs.len()),
        };
        if keyed != nr + 1 || nl.fin_start.len() != nr + 1 {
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
                k.kick_ring::<KEEP, BACK>(
                    kick,
                    &mut pos[lo..hi],
                    &mut vel[lo..hi],
                    &force[lo..hi],
                    self.acc,
                );
                k.ring_forces(self.fp, self.sc, &pos[lo..hi], &mut force[lo..hi], self.acc);
                next += 1;
            }
            if !safe(self.acc) {
                return Some((pending, next));
            }
            let hi = end * n;
            contacts(
                k,
                self.fp,
                nl,
                Some(pending..end),
                &pos[..hi],
                &mut force[..hi],
                self.cs,
            );
            for &q in &nl.fin_rings[nl.fin_start[pending] as usize..nl.fin_start[end] as usize] {
                let q = q as usize;
                let st = &mut self.st[q];
                *st = StatAcc::default();
                k.stats_ring(st, &force[q * n..(q + 1) * n], &vel[q * n..(q + 1) * n]);
            }
            pending = end;
        }
        None
    }
}

/// The contacts for the scene's friction of the pairs (friction `high`) or terms (friction
/// `zero`) of `nl` keyed to the rings `rings` (all of them when `None`); adds to `force`.
/// Friction `mixed`: the terms of its law-`zero` pairs, then its law-`high` pairs.
#[inline(always)]
pub(super) fn contacts<K: Kernels>(
    k: K,
    fp: &ForceParams,
    nl: &NeighborList,
    rings: Option<Range<usize>>,
    pos: &[Vec2],
    force: &mut [Vec2],
    cs: &mut ContactScratch,
) {
    let part = |offsets: &[u32]| {
        rings
            .clone()
            .map(|r| offsets[r.start] as usize..offsets[r.end] as usize)
    };
    match fp.friction {
        Friction::High => {
            let pairs = match part(&nl.ring_pairs) {
                Some(r) => &nl.pairs[r],
                None => &nl.pairs[..],
            };
            k.contacts_high(fp, pairs, pos, force, cs)
        }
        Friction::Zero => {
            let terms = match part(&nl.ring_terms) {
                Some(r) => &nl.terms[r],
                None => &nl.terms[..],
            };
            k.contacts_zero(fp, terms, pos, force, cs)
        }
        Friction::Mixed => {
            let (terms, pairs) = match (part(&nl.ring_terms), part(&nl.ring_hpairs)) {
                (Some(t), Some(p)) => (&nl.terms[t], &nl.hpairs[p]),
                _ => (&nl.terms[..], &nl.hpairs[..]),
            };
            k.contacts_zero(fp, terms, pos, force, cs);
            k.contacts_high(fp, pairs, pos, force, cs)
        }
    }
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
