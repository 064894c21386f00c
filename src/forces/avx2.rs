//! The ring pass written with AVX2 intrinsics (x86-64 only, chosen at run time).
//!
//! The portable ring pass ([`super::ring_forces`]) is left to the compiler's vectoriser, which
//! handles its interleaved `(x, y)` layout with many shuffles: measured, its spring-vector and
//! force-assembly loops took as long as the spring loop with its square root and division. Here
//! the same arithmetic works on the interleaved positions directly: a spring vector is one
//! subtraction of the positions shifted by one point, `|d|^2` one horizontal add, and the force
//! of a point `g_i + h_{i-1}` one lane shuffle. Every value is computed by the same IEEE
//! operations in the same order as in the portable pass, and sums use the same lanes, so both
//! give identical bits (`tests/physics.rs` checks it on whole rings and on rings with a
//! remainder).

use super::ForceParams;
use super::contacts::{
    ContactScratch, contacts_high_with, contacts_zero_with, select_high_from, select_zero_from,
};
use super::reduce::{StatAcc, stats_remainder};
use super::ring::{RingAcc, SpringConsts, WallConsts, spring, wall_component};
use super::step::{Kick, kick_one};
use crate::math::{Real, Vec2, bigger, flat, flat_mut};
use crate::params::PressureLaw;
use std::arch::x86_64::*;

/// Constants of one ring pass, broadcast.
struct Consts {
    eps: __m256d,
    l0: __m256d,
    one: __m256d,
    q: __m256d,
    h: __m256d,
    hi: __m256d,
    kw: __m256d,
    zero: __m256d,
    /// Flips the sign of the y components: `w = (y q, -x q)` from the swapped vector.
    neg_y: __m256d,
}

#[target_feature(enable = "avx2")]
fn consts<const AREA: bool>(fp: &ForceParams) -> Consts {
    let q = if AREA { 0.5 * fp.p } else { 0.5 * fp.p * fp.l0 };
    let h = 0.5 * fp.dc;
    Consts {
        eps: _mm256_set1_pd(fp.eps),
        l0: _mm256_set1_pd(fp.l0),
        one: _mm256_set1_pd(1.0),
        q: _mm256_set1_pd(q),
        h: _mm256_set1_pd(h),
        hi: {
            let (lx, ly) = fp.sides();
            _mm256_setr_pd(lx - h, ly - h, lx - h, ly - h)
        },
        kw: _mm256_set1_pd(fp.kw),
        zero: _mm256_setzero_pd(),
        neg_y: _mm256_set_pd(-0.0, 0.0, -0.0, 0.0),
    }
}

/// Springs, pressure and walls of one ring (overwrites `fring`) for the pressure law of `fp`,
/// bitwise equal to the portable [`super::ring::ring_forces`].
#[target_feature(enable = "avx2")]
pub(super) fn ring_forces(fp: &ForceParams, ring: &[Vec2], fring: &mut [Vec2], acc: &mut RingAcc) {
    match fp.law {
        PressureLaw::L0 => ring_forces_law::<false>(fp, ring, fring, acc),
        PressureLaw::Area => ring_forces_law::<true>(fp, ring, fring, acc),
    }
}

#[target_feature(enable = "avx2")]
fn ring_forces_law<const AREA: bool>(
    fp: &ForceParams,
    ring: &[Vec2],
    fring: &mut [Vec2],
    acc: &mut RingAcc,
) {
    let n = ring.len();
    assert!(n >= 3 && fring.len() == n);
    let c = consts::<AREA>(fp);
    let (springs, wall) = (SpringConsts::new(fp), WallConsts::new(fp));
    let xs = flat(ring);
    let fs = flat_mut(fring);
    let nb = n / 4;
    // h of the closing spring n-1, which acts on point 0, in the upper lane
    let d = ring[0] - ring[n - 1];
    let (_, hl, _) = spring::<AREA>(&springs, d.x, d.y);
    let mut hprev = _mm256_set_pd(hl[1], hl[0], 0.0, 0.0);
    let mut lo = c.zero;
    let mut up = c.zero;
    let mut lm = c.zero;
    let xp = xs.as_ptr();
    let fp_out = fs.as_mut_ptr();
    for b in 0..nb {
        let j = 8 * b;
        // SAFETY: j + 8 <= 2n, and j + 10 <= 2n unless this block ends the ring, when the last
        // point's successor is point 0 (loaded separately).
        let (x0, x1, x2, x3) = unsafe {
            let x0 = _mm256_loadu_pd(xp.add(j));
            let x1 = _mm256_loadu_pd(xp.add(j + 4));
            let x2 = _mm256_loadu_pd(xp.add(j + 2));
            let x3 = if j + 8 < 2 * n {
                _mm256_loadu_pd(xp.add(j + 6))
            } else {
                _mm256_loadu2_m128d(xp, xp.add(j + 6))
            };
            (x0, x1, x2, x3)
        };
        // springs 4b, 4b+1 (d01) and 4b+2, 4b+3 (d23), interleaved (x, y)
        let d01 = _mm256_sub_pd(x2, x0);
        let d23 = _mm256_sub_pd(x3, x1);
        // [l2_0, l2_2, l2_1, l2_3] of the block
        let l2 = _mm256_hadd_pd(_mm256_mul_pd(d01, d01), _mm256_mul_pd(d23, d23));
        lm = _mm256_max_pd(l2, lm);
        let inv = _mm256_div_pd(c.one, _mm256_sqrt_pd(l2));
        let t = _mm256_mul_pd(c.eps, _mm256_sub_pd(c.one, _mm256_mul_pd(c.l0, inv)));
        let q = if AREA { c.q } else { _mm256_mul_pd(c.q, inv) };
        // per component: [t_0, t_0, t_1, t_1] and [t_2, t_2, t_3, t_3]
        let (t01, t23) = (_mm256_unpacklo_pd(t, t), _mm256_unpackhi_pd(t, t));
        let (q01, q23) = (_mm256_unpacklo_pd(q, q), _mm256_unpackhi_pd(q, q));
        let a01 = _mm256_mul_pd(d01, t01);
        let a23 = _mm256_mul_pd(d23, t23);
        // w = (y q, -x q): swap within each point, scale, flip the y sign (exact)
        let w01 = _mm256_xor_pd(_mm256_mul_pd(_mm256_permute_pd(d01, 0b0101), q01), c.neg_y);
        let w23 = _mm256_xor_pd(_mm256_mul_pd(_mm256_permute_pd(d23, 0b0101), q23), c.neg_y);
        let (g01, h01) = (_mm256_add_pd(a01, w01), _mm256_sub_pd(w01, a01));
        let (g23, h23) = (_mm256_add_pd(a23, w23), _mm256_sub_pd(w23, a23));
        // h_{i-1} at points 4b, 4b+1 and 4b+2, 4b+3
        let hp01 = _mm256_permute2f128_pd(hprev, h01, 0x21);
        let hp23 = _mm256_permute2f128_pd(h01, h23, 0x21);
        hprev = h23;
        let f0 = walls(&c, x0, _mm256_add_pd(g01, hp01), &mut lo, &mut up);
        let f1 = walls(&c, x1, _mm256_add_pd(g23, hp23), &mut lo, &mut up);
        // SAFETY: j + 8 <= 2n = fs.len()
        unsafe {
            _mm256_storeu_pd(fp_out.add(j), f0);
            _mm256_storeu_pd(fp_out.add(j + 4), f1);
        }
    }
    let mut lo_a = [0.0; 4];
    let mut up_a = [0.0; 4];
    let mut lm_a = [0.0; 4];
    // SAFETY: 4-element arrays
    unsafe {
        _mm256_storeu_pd(lo_a.as_mut_ptr(), lo);
        _mm256_storeu_pd(up_a.as_mut_ptr(), up);
        _mm256_storeu_pd(lm_a.as_mut_ptr(), lm);
    }
    // the remaining points (n mod 4), as the portable pass: whole (x, y, x, y) chunks from the
    // ring start, then a last point in lanes 0 and 1
    let mut hp = {
        let mut a = [0.0; 4];
        // SAFETY: 4-element array
        unsafe { _mm256_storeu_pd(a.as_mut_ptr(), hprev) };
        [a[2], a[3]]
    };
    let mut l2m = bigger(bigger(lm_a[0], lm_a[1]), bigger(lm_a[2], lm_a[3]));
    for i in 4 * nb..n {
        let d = ring[(i + 1) % n] - ring[i];
        let (g, h, d2) = spring::<AREA>(&springs, d.x, d.y);
        l2m = bigger(l2m, d2);
        let k0 = (2 * i) % 4;
        for cc in 0..2 {
            let j = 2 * i + cc;
            fs[j] = wall_component(&wall, xs[j], g[cc] + hp[cc], k0 + cc, &mut lo_a, &mut up_a);
        }
        hp = h;
    }
    acc.add_ring(&lo_a, &up_a, l2m);
}

/// Walls of one chunk `(x, y, x, y)` at positions `x` added to the spring forces `gh`.
#[inline(always)]
fn walls(c: &Consts, x: __m256d, gh: __m256d, lo: &mut __m256d, up: &mut __m256d) -> __m256d {
    // SAFETY (of the intrinsics): only inlined into the AVX2 functions of this module
    unsafe {
        let a = _mm256_mul_pd(c.kw, _mm256_max_pd(_mm256_sub_pd(c.h, x), c.zero));
        let b = _mm256_mul_pd(c.kw, _mm256_max_pd(_mm256_sub_pd(x, c.hi), c.zero));
        *lo = _mm256_add_pd(*lo, a);
        *up = _mm256_add_pd(*up, b);
        _mm256_add_pd(gh, _mm256_sub_pd(a, b))
    }
}

/// The kick of one ring, bitwise equal to the portable kick: `v' = keep v + force f` (or
/// `force f`), `x' = x + back v + dt v'` (or `x + dt v'`); the largest squared step per lane
/// into `acc`.
#[target_feature(enable = "avx2")]
pub(super) fn kick_ring<const KEEP: bool, const BACK: bool>(
    k: &Kick,
    ring: &mut [Vec2],
    vring: &mut [Vec2],
    fring: &[Vec2],
    acc: &mut RingAcc,
) {
    let (xs, vs, fs) = (flat_mut(ring), flat_mut(vring), flat(fring));
    let m = xs.len();
    assert!(vs.len() == m && fs.len() == m);
    let keep = _mm256_set1_pd(k.keep.unwrap_or(0.0));
    let cf = _mm256_set1_pd(k.force);
    let back = _mm256_set1_pd(k.back.unwrap_or(0.0));
    let dt = _mm256_set1_pd(k.dt);
    // SAFETY: a 4-element array
    let mut stv = unsafe { _mm256_loadu_pd(acc.step2.as_ptr()) };
    let whole = m / 4 * 4;
    let (xp, vp, fp) = (xs.as_mut_ptr(), vs.as_mut_ptr(), fs.as_ptr());
    let mut j = 0;
    while j < whole {
        // SAFETY: j + 4 <= m for all three arrays
        unsafe {
            let x = _mm256_loadu_pd(xp.add(j));
            let v = _mm256_loadu_pd(vp.add(j));
            let f = _mm256_loadu_pd(fp.add(j));
            let vn = if KEEP {
                _mm256_add_pd(_mm256_mul_pd(v, keep), _mm256_mul_pd(f, cf))
            } else {
                _mm256_mul_pd(f, cf)
            };
            let xn = if BACK {
                _mm256_add_pd(
                    x,
                    _mm256_add_pd(_mm256_mul_pd(v, back), _mm256_mul_pd(vn, dt)),
                )
            } else {
                _mm256_add_pd(x, _mm256_mul_pd(vn, dt))
            };
            let e = _mm256_sub_pd(xn, x);
            stv = _mm256_max_pd(_mm256_mul_pd(e, e), stv);
            _mm256_storeu_pd(xp.add(j), xn);
            _mm256_storeu_pd(vp.add(j), vn);
        }
        j += 4;
    }
    // SAFETY: a 4-element array
    unsafe { _mm256_storeu_pd(acc.step2.as_mut_ptr(), stv) };
    // m is even: a remainder is one (x, y) pair, in lanes 0 and 1
    for j in whole..m {
        let e = kick_one::<KEEP, BACK>(k, &mut xs[j], &mut vs[j], fs[j]);
        acc.step2[j - whole] = bigger(acc.step2[j - whole], e * e);
    }
}

/// Adds one ring's forces and velocities to FIRE's reductions, bitwise equal to
/// [`super::stats_ring`] (the same products and sums in the same lanes).
#[target_feature(enable = "avx2")]
pub(super) fn stats_ring(acc: &mut StatAcc, force: &[Vec2], vel: &[Vec2]) {
    const L: usize = 8;
    let (f, v) = (flat(force), flat(vel));
    assert_eq!(f.len(), v.len());
    let whole = f.len() / L * L;
    // SAFETY: the accumulators are arrays of 8 and 4 reals
    let (mut fv0, mut fv1, mut ff0, mut ff1, mut vv0, mut vv1, mut fm) = unsafe {
        (
            _mm256_loadu_pd(acc.fv.as_ptr()),
            _mm256_loadu_pd(acc.fv.as_ptr().add(4)),
            _mm256_loadu_pd(acc.ff.as_ptr()),
            _mm256_loadu_pd(acc.ff.as_ptr().add(4)),
            _mm256_loadu_pd(acc.vv.as_ptr()),
            _mm256_loadu_pd(acc.vv.as_ptr().add(4)),
            _mm256_loadu_pd(acc.fm.as_ptr()),
        )
    };
    let (fp, vp) = (f.as_ptr(), v.as_ptr());
    let mut j = 0;
    while j < whole {
        // SAFETY: j + 8 <= whole <= the length of both arrays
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
        // |F|^2 of the four points, in the order 0, 2, 1, 3 (a maximum does not care; max_pd
        // keeps the accumulator when the new value is NaN, as `bigger` does)
        fm = _mm256_max_pd(_mm256_hadd_pd(q0, q1), fm);
        j += L;
    }
    // SAFETY: as above
    unsafe {
        _mm256_storeu_pd(acc.fv.as_mut_ptr(), fv0);
        _mm256_storeu_pd(acc.fv.as_mut_ptr().add(4), fv1);
        _mm256_storeu_pd(acc.ff.as_mut_ptr(), ff0);
        _mm256_storeu_pd(acc.ff.as_mut_ptr().add(4), ff1);
        _mm256_storeu_pd(acc.vv.as_mut_ptr(), vv0);
        _mm256_storeu_pd(acc.vv.as_mut_ptr().add(4), vv1);
        _mm256_storeu_pd(acc.fm.as_mut_ptr(), fm);
    }
    // the remainder: whole points (x, y pairs), in lanes from 0, as in the portable body
    stats_remainder(acc, &f[whole..], &v[whole..]);
}

/// For each set of selected pairs of a group of 4 (bit p of the mask = pair p in range), the
/// selected pairs in order, then zeros.
const SEL: [[i32; 4]; 16] = {
    let mut t = [[0; 4]; 16];
    let mut mask = 0;
    while mask < 16 {
        let (mut s, mut p) = (0, 0);
        while p < 4 {
            if mask & (1 << p) != 0 {
                t[mask][s] = p;
                s += 1;
            }
            p += 1;
        }
        mask += 1;
    }
    t
};

/// Lane of pair p of a group of 4 in the vectors of [`select_high`]: `[p0, p2, p1, p3]`.
const LANE_OF_PAIR: [i32; 4] = [0, 2, 1, 3];

/// For each lane mask of [`select_high`] (bit j = lane j in range), the 32-bit permutation that
/// moves the 64-bit lanes of the selected pairs to the front, in pair order.
const PERM: [[i32; 8]; 16] = {
    let mut t = [[0; 8]; 16];
    let mut lanes = 0;
    while lanes < 16 {
        // the pair mask of this lane mask
        let mut pm = 0;
        let mut p = 0;
        while p < 4 {
            if lanes & (1 << LANE_OF_PAIR[p]) != 0 {
                pm |= 1 << p;
            }
            p += 1;
        }
        let mut s = 0;
        while s < 4 {
            let l = LANE_OF_PAIR[SEL[pm][s] as usize];
            t[lanes][2 * s] = 2 * l;
            t[lanes][2 * s + 1] = 2 * l + 1;
            s += 1;
        }
        lanes += 1;
    }
    t
};

/// The same lane mask as a pair mask (see [`PERM`]).
const PAIR_MASK: [usize; 16] = {
    let mut t = [0; 16];
    let mut lanes = 0;
    while lanes < 16 {
        let mut p = 0;
        while p < 4 {
            if lanes & (1 << LANE_OF_PAIR[p]) != 0 {
                t[lanes] |= 1 << p;
            }
            p += 1;
        }
        lanes += 1;
    }
    t
};

/// The flat positions `[x0, y0, x1, y1, ...]` for the unchecked loads of a selection pass,
/// after checking once that a block of `len` entries fits a scratch of `scratch` and that
/// `top`, the largest point index of the block, is a point of `pos`.
#[inline(always)]
fn checked_positions(len: usize, top: u32, pos: &[Vec2], scratch: usize) -> *const Real {
    assert!(len <= scratch);
    assert!(
        len == 0 || (top as usize) < pos.len(),
        "point index out of range"
    );
    flat(pos).as_ptr()
}

/// The common end of both selection passes: of 4 pairs or terms in the lanes `[p0, p2, p1, p3]`
/// (`v = [dx, dy, r2, t]`), those in range (`0 < r2 < dc2`) stored at `m..` of `cs` in pair
/// order, with their block indices `k + p`, by one table permutation; returns how many.
///
/// # Safety
/// AVX2 is present, and `m + 4` is within the scratch (`m <= k`, `k + 4 <=` the block length).
#[inline(always)]
unsafe fn keep_in_range(
    cs: &mut ContactScratch,
    m: usize,
    k: usize,
    dc2v: __m256d,
    v: [__m256d; 4],
) -> usize {
    // SAFETY: as the function's contract says
    unsafe {
        let r2 = v[2];
        let ok = _mm256_and_pd(
            _mm256_cmp_pd::<_CMP_LT_OQ>(r2, dc2v),
            _mm256_cmp_pd::<_CMP_GT_OQ>(r2, _mm256_setzero_pd()),
        );
        let lanes = _mm256_movemask_pd(ok) as usize;
        let perm = _mm256_loadu_si256(PERM[lanes].as_ptr() as *const __m256i);
        let mv = |v: __m256d| _mm256_castps_pd(_mm256_permutevar8x32_ps(_mm256_castpd_ps(v), perm));
        _mm256_storeu_pd(cs.dx.as_mut_ptr().add(m), mv(v[0]));
        _mm256_storeu_pd(cs.dy.as_mut_ptr().add(m), mv(v[1]));
        _mm256_storeu_pd(cs.r2.as_mut_ptr().add(m), mv(r2));
        _mm256_storeu_pd(cs.t.as_mut_ptr().add(m), mv(v[3]));
        let sel = _mm_loadu_si128(SEL[PAIR_MASK[lanes]].as_ptr() as *const __m128i);
        let idx = _mm_add_epi32(_mm_set1_epi32(k as i32), sel);
        _mm_storeu_si128(cs.idx.as_mut_ptr().add(m) as *mut __m128i, idx);
        lanes.count_ones() as usize
    }
}

/// Friction `zero`'s contacts of `terms` with the selection in AVX2 intrinsics
/// ([`select_zero`]: the same values in the same order as the portable selection, so the same
/// bits); the force factors and the accumulation are the portable code, compiled for AVX2.
#[target_feature(enable = "avx2")]
pub(super) fn contacts_zero(
    fp: &ForceParams,
    terms: &[[u32; 3]],
    pos: &[Vec2],
    force: &mut [Vec2],
    cs: &mut ContactScratch,
) {
    contacts_zero_with(fp, terms, pos, force, cs, |b, x, d, c| {
        select_zero(b, x, d, c)
    })
}

/// The selection pass of friction `zero` (`super::contacts::select_zero`), 4 terms at a time:
/// the three points of each term loaded into x and y vectors in the lane order of
/// [`select_high`], the separations computed by the portable pass's IEEE operations in the
/// same order (the clamp by `max`/`min` with operands ordered so that NaN and -0 pass as in
/// `f64::clamp`), and the terms in range moved to the front by the same permutation. Same
/// values at the same places as the portable pass.
#[target_feature(enable = "avx2")]
pub(super) fn select_zero(
    block: &[[u32; 3]],
    pos: &[Vec2],
    dc2: Real,
    cs: &mut ContactScratch,
) -> usize {
    let len = block.len();
    let top = block.iter().flatten().fold(0u32, |t, &i| t.max(i));
    // every index is checked here, so the loads below stay in bounds
    let xs = checked_positions(len, top, pos, cs.idx.len());
    let whole = len / 4 * 4;
    let dc2v = _mm256_set1_pd(dc2);
    let zero = _mm256_setzero_pd();
    let one = _mm256_set1_pd(1.0);
    let mut m = 0;
    let mut k = 0;
    while k < whole {
        // SAFETY: k + 4 <= len; every index < pos.len() (checked above), so 2 i + 1 indexes
        // the flat positions; m <= k, so the stores at m..m + 4 stay below len <= the scratch
        // length
        unsafe {
            let e = block.as_ptr().add(k);
            let ld = |i: u32| _mm_loadu_pd(xs.add(2 * i as usize));
            // x and y vectors, lanes [t0, t2, t1, t3], of point `c` of each term
            let xy = |c: usize| {
                let two = |q: &[u32; 3], r: &[u32; 3]| {
                    _mm256_insertf128_pd::<1>(_mm256_castpd128_pd256(ld(q[c])), ld(r[c]))
                };
                let v01 = two(&*e, &*e.add(1));
                let v23 = two(&*e.add(2), &*e.add(3));
                (_mm256_unpacklo_pd(v01, v23), _mm256_unpackhi_pd(v01, v23))
            };
            let (ax, ay) = xy(0);
            let (px, py) = xy(1);
            let (qx, qy) = xy(2);
            // point (ax, ay) against segment [p, q]: separation, lever parameter
            let ex = _mm256_sub_pd(qx, px);
            let ey = _mm256_sub_pd(qy, py);
            let e2 = _mm256_add_pd(_mm256_mul_pd(ex, ex), _mm256_mul_pd(ey, ey));
            let wx = _mm256_sub_pd(ax, px);
            let wy = _mm256_sub_pd(ay, py);
            let dot = _mm256_add_pd(_mm256_mul_pd(wx, ex), _mm256_mul_pd(wy, ey));
            let raw = _mm256_div_pd(dot, e2);
            let clamped = _mm256_min_pd(one, _mm256_max_pd(zero, raw));
            let t = _mm256_blendv_pd(zero, clamped, _mm256_cmp_pd::<_CMP_GT_OQ>(e2, zero));
            let dx = _mm256_sub_pd(ax, _mm256_add_pd(px, _mm256_mul_pd(ex, t)));
            let dy = _mm256_sub_pd(ay, _mm256_add_pd(py, _mm256_mul_pd(ey, t)));
            let r2 = _mm256_add_pd(_mm256_mul_pd(dx, dx), _mm256_mul_pd(dy, dy));
            m += keep_in_range(cs, m, k, dc2v, [dx, dy, r2, t]);
        }
        k += 4;
    }
    select_zero_from(block, whole, m, pos, dc2, cs)
}

/// Friction `high`'s contacts of `pairs` with the selection in AVX2 intrinsics
/// ([`select_high`]: the same values in the same order as the portable selection, so the same
/// bits); the force factors and the accumulation are the portable code, compiled for AVX2.
#[target_feature(enable = "avx2")]
pub(super) fn contacts_high(
    fp: &ForceParams,
    pairs: &[(u32, u32)],
    pos: &[Vec2],
    force: &mut [Vec2],
    cs: &mut ContactScratch,
) {
    contacts_high_with(fp, pairs, pos, force, cs, |b, x, d, c| {
        select_high(b, x, d, c)
    })
}

/// The selection pass of friction `high`'s contacts (`super::contacts::select_high`), 4 pairs at a time:
/// the separations of 4 pairs in two vectors, `r^2` by one horizontal add, the in-range test
/// as a lane mask, and the pairs in range moved to the front by a table permutation and stored
/// together. Every value is the portable pass's (`dx^2 + dy^2` in the same order), stored at the
/// same place, so both give the same bits.
#[target_feature(enable = "avx2")]
pub(super) fn select_high(
    block: &[(u32, u32)],
    pos: &[Vec2],
    dc2: Real,
    cs: &mut ContactScratch,
) -> usize {
    let len = block.len();
    // every index is checked here, so the loads below stay in bounds
    let top = block.iter().fold(0u32, |t, &(a, b)| t.max(a).max(b));
    let xs = checked_positions(len, top, pos, cs.idx.len());
    let whole = len / 4 * 4;
    let dc2v = _mm256_set1_pd(dc2);
    let zero = _mm256_setzero_pd();
    let mut m = 0;
    let mut k = 0;
    while k < whole {
        // SAFETY: k + 4 <= len; every a, b < pos.len() (checked above), so 2 a + 1 and 2 b + 1
        // index the flat positions; m <= k, so the stores at m..m + 4 stay below len <= the
        // scratch length
        unsafe {
            let p = block.as_ptr().add(k);
            let ld = |i: u32| _mm_loadu_pd(xs.add(2 * i as usize));
            let pair = |q: (u32, u32), r: (u32, u32)| {
                let a = _mm256_insertf128_pd::<1>(_mm256_castpd128_pd256(ld(q.0)), ld(r.0));
                let b = _mm256_insertf128_pd::<1>(_mm256_castpd128_pd256(ld(q.1)), ld(r.1));
                _mm256_sub_pd(a, b)
            };
            // [dx0, dy0, dx1, dy1] and [dx2, dy2, dx3, dy3]
            let d01 = pair(*p, *p.add(1));
            let d23 = pair(*p.add(2), *p.add(3));
            // lanes [p0, p2, p1, p3]
            let r2 = _mm256_hadd_pd(_mm256_mul_pd(d01, d01), _mm256_mul_pd(d23, d23));
            let dx = _mm256_unpacklo_pd(d01, d23);
            let dy = _mm256_unpackhi_pd(d01, d23);
            // (t is not used by friction high: its scratch is overwritten unread)
            m += keep_in_range(cs, m, k, dc2v, [dx, dy, r2, zero]);
        }
        k += 4;
    }
    select_high_from(block, whole, m, pos, dc2, cs)
}
