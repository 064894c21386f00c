//! The contact terms of MODEL.md section 3 between single points and segments, ring index
//! arithmetic, and the net inflation force of law `l0` (section 2). Pure functions: the
//! passes in [`super::contacts`] and the observables use them.

use super::ForceParams;
use crate::math::{Real, Vec2, rsqrt};
use crate::params::PressureLaw;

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
    pub fn modulo(self, i: usize) -> usize {
        debug_assert!(i as u64 <= u32::MAX as u64);
        let low = self.m.wrapping_mul(i as u64);
        ((low as u128 * self.n as u128) >> 64) as usize
    }

    /// Index of the next point on the same ring as point `i`.
    #[inline(always)]
    pub fn next(self, i: usize) -> usize {
        if self.modulo(i + 1) == 0 {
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

/// The separation of point `a` from segment `[p, q]` (from the nearest point of the segment)
/// and the lever parameter `t` of that point (0 at `p`, 1 at `q`). The one definition that
/// [`segment_term`] and the blocked contact passes share, so that they give the same bits.
#[inline(always)]
pub fn segment_separation(a: Vec2, p: Vec2, q: Vec2) -> (Vec2, Real) {
    let e = q - p;
    let e2 = e.norm2();
    let t = if e2 > 0.0 {
        ((a - p).dot(e) / e2).clamp(0.0, 1.0)
    } else {
        0.0
    };
    (a - (p + e * t), t)
}

/// A point-segment term of friction `zero`: point `a` against segment `[p, q]`. Returns the force
/// on `a`, the lever parameter `t` (the reaction is `-(1-t) F` on `p`, `-t F` on `q`) and the
/// energy, or `None` out of range.
#[inline(always)]
pub fn segment_term(a: Vec2, p: Vec2, q: Vec2, dc: Real, kc: Real) -> Option<(Vec2, Real, Real)> {
    let (d, t) = segment_separation(a, p, q);
    let r2 = d.norm2();
    if r2 < dc * dc && r2 > 0.0 {
        let inv = rsqrt(r2);
        let s = dc - r2 * inv;
        Some((d * (kc * (dc * inv - 1.0)), t, 0.5 * kc * s * s))
    } else {
        None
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

    #[test]
    fn ring_index_equals_division() {
        for n in [1usize, 2, 3, 7, 8, 13, 24, 32, 64, 100, 256, 1000, 4096] {
            let ri = RingIndex::new(n);
            let probe = (0..5000usize).chain((0..64).map(|k| u32::MAX as usize - k));
            for i in probe {
                assert_eq!(ri.modulo(i), i % n, "{i} mod {n}");
                if i < u32::MAX as usize {
                    let next = if (i + 1) % n == 0 { i + 1 - n } else { i + 1 };
                    assert_eq!(ri.next(i), next, "next of {i} on rings of {n}");
                }
            }
        }
    }
}
