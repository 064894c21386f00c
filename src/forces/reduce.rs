//! FIRE's reductions over the forces and velocities of a step ([`PassStats`]), in fixed lanes
//! so that the sums are the same bits on every instruction set, per ring and then over the
//! rings in ring order, so that they are the same bits whatever order the sweep finalised the
//! rings in (an order that depends on the Verlet list).

use crate::math::{Real, Vec2, bigger, flat};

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
pub(super) const STAT_LANES: usize = 8;

/// Accumulators of [`PassStats`] in fixed lanes (lane = flat component index mod 8 from each
/// ring's start), so that the sums are the same whatever vector width runs them.
#[derive(Clone, Copy, Debug, Default)]
pub(super) struct StatAcc {
    pub(super) fv: [Real; STAT_LANES],
    pub(super) ff: [Real; STAT_LANES],
    pub(super) vv: [Real; STAT_LANES],
    pub(super) fm: [Real; STAT_LANES / 2],
}

impl StatAcc {
    /// Adds another accumulator lane by lane (the rings' accumulators are summed in ring order,
    /// whatever order the rings were finalised in).
    #[inline(always)]
    pub(super) fn add(&mut self, o: &StatAcc) {
        for k in 0..STAT_LANES {
            self.fv[k] += o.fv[k];
            self.ff[k] += o.ff[k];
            self.vv[k] += o.vv[k];
        }
        for k in 0..STAT_LANES / 2 {
            self.fm[k] = bigger(self.fm[k], o.fm[k]);
        }
    }

    /// The sum of the rings' accumulators in ring order.
    pub(super) fn total(rings: &[StatAcc]) -> StatAcc {
        let mut t = StatAcc::default();
        for r in rings {
            t.add(r);
        }
        t
    }

    pub(super) fn finish(&self) -> PassStats {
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
pub(super) fn stats_ring(acc: &mut StatAcc, force: &[Vec2], vel: &[Vec2]) {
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
    stats_remainder(acc, fr, vr);
}

/// The components after the last whole group of [`STAT_LANES`]: whole points (x, y pairs), in
/// lanes from 0 (shared by every instruction set).
#[inline(always)]
pub(super) fn stats_remainder(acc: &mut StatAcc, fr: &[Real], vr: &[Real]) {
    let StatAcc { fv, ff, vv, fm } = acc;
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
