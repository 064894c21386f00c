//! Springs, pressure and walls of one ring (the ring pass), and what it accumulates across
//! rings. The scalar [`spring`] and [`wall_component`] are the arithmetic of one spring and of
//! one force component; the portable pass and the AVX2 kernel's remainder both call them, so
//! every spring is computed by the same IEEE operations in the same order.

use super::{ForceParams, WallForces};
use crate::math::{Real, Vec2, bigger, flat, flat_mut};

/// What the ring pass accumulates across rings.
pub(super) struct RingAcc {
    /// Largest squared spring length.
    pub(super) l2max: Real,
    /// Wall forces.
    pub(super) walls: WallForces,
    /// Largest squared step of the kick, per lane (lanes 0 and 2: x components, 1 and 3: y).
    pub(super) step2: [Real; LANES],
}

impl RingAcc {
    pub(super) fn new() -> Self {
        RingAcc {
            l2max: 0.0,
            walls: WallForces::default(),
            step2: [0.0; LANES],
        }
    }

    /// A bound on the largest displacement of a point in the kick: the largest x step and the
    /// largest y step, combined (never less than any one point's step).
    pub(super) fn step_bound(&self) -> Real {
        (bigger(self.step2[0], self.step2[2]) + bigger(self.step2[1], self.step2[3])).sqrt()
    }
}

/// Lanes of the ring pass. Sums run over `LANES` fixed accumulators (lane = index mod `LANES`)
/// whatever the vector width the compiler picks, so results are bitwise the same on every
/// instruction set (and Rust never fuses multiply-add on its own).
pub(super) const LANES: usize = 4;

/// Flat per-spring arrays of the ring pass, sized to one ring and padded to whole lanes, so that
/// the spring loop (a square root and a division per spring) vectorises.
#[derive(Clone, Debug, Default)]
pub(super) struct RingScratch {
    dx: Vec<Real>,
    dy: Vec<Real>,
    l2: Vec<Real>,
    /// g_s as (x, y) pairs.
    g: Vec<Real>,
    /// h_{i-1} as (x, y) pairs at point i (one spring longer, for the shift).
    hs: Vec<Real>,
}

impl RingScratch {
    pub(super) fn fit(&mut self, n: usize) {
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

/// The constants of one spring's arithmetic.
#[derive(Clone, Copy, Debug)]
pub(super) struct SpringConsts {
    eps: Real,
    l0: Real,
    half_p: Real,
    half_pl0: Real,
}

impl SpringConsts {
    pub(super) fn new(fp: &ForceParams) -> Self {
        SpringConsts {
            eps: fp.eps,
            l0: fp.l0,
            half_p: 0.5 * fp.p,
            half_pl0: 0.5 * fp.p * fp.l0,
        }
    }
}

/// One spring with vector `(x, y)` (from its first point to its second): `(g, h, l^2)` with
/// `g = a + w` acting on the first point and `h = w - a` on the second, `a = sigma d / l` the
/// tension and `w` the pressure push along the outward normal (law `area` when `AREA`).
#[inline(always)]
pub(super) fn spring<const AREA: bool>(
    c: &SpringConsts,
    x: Real,
    y: Real,
) -> ([Real; 2], [Real; 2], Real) {
    let d2 = x * x + y * y;
    let inv = 1.0 / d2.sqrt();
    let t = c.eps * (1.0 - c.l0 * inv);
    let q = if AREA { c.half_p } else { c.half_pl0 * inv };
    let (ax, ay) = (x * t, y * t);
    let (wx, wy) = (y * q, -x * q);
    ([ax + wx, ay + wy], [wx - ax, wy - ay], d2)
}

/// The walls of one stay a distance `h` inside the box `[0, L_x] x [0, L_y]`, with stiffness
/// `kw`: `hi` holds `L_x - h` and `L_y - h` (x components are the even lanes, y the odd ones).
#[derive(Clone, Copy, Debug)]
pub(super) struct WallConsts {
    h: Real,
    hi: [Real; 2],
    kw: Real,
}

impl WallConsts {
    pub(super) fn new(fp: &ForceParams) -> Self {
        let h = 0.5 * fp.dc;
        let (lx, ly) = fp.sides();
        WallConsts {
            h,
            hi: [lx - h, ly - h],
            kw: fp.kw,
        }
    }
}

/// One force component: the spring forces `gh` plus the walls' push on coordinate `c`, whose
/// lower and upper wall forces are added to lane `k` of `lo` and `up` (`k` even: an x
/// component).
#[inline(always)]
pub(super) fn wall_component(
    w: &WallConsts,
    c: Real,
    gh: Real,
    k: usize,
    lo: &mut [Real; LANES],
    up: &mut [Real; LANES],
) -> Real {
    #[inline(always)]
    fn pos0(g: Real) -> Real {
        if g > 0.0 { g } else { 0.0 }
    }
    let (a, b) = (w.kw * pos0(w.h - c), w.kw * pos0(c - w.hi[k & 1]));
    lo[k] += a;
    up[k] += b;
    gh + (a - b)
}

impl RingAcc {
    /// Adds the per-lane wall forces and longest spring of one ring.
    #[inline(always)]
    pub(super) fn add_ring(&mut self, lo: &[Real; LANES], up: &[Real; LANES], l2max: Real) {
        self.walls.left += lo[0] + lo[2];
        self.walls.bottom += lo[1] + lo[3];
        self.walls.right += up[0] + up[2];
        self.walls.top += up[1] + up[3];
        self.l2max = bigger(self.l2max, l2max);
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
pub(super) fn ring_forces<const AREA: bool>(
    fp: &ForceParams,
    ring: &[Vec2],
    fring: &mut [Vec2],
    sc: &mut RingScratch,
    acc: &mut RingAcc,
) {
    let n = ring.len();
    let len = sc.dx.len();
    debug_assert!(len >= n && len.is_multiple_of(LANES) && sc.g.len() == 2 * len);
    let sc_consts = SpringConsts::new(fp);
    let wall = WallConsts::new(fp);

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
            let (gs, hh, d2) = spring::<AREA>(&sc_consts, dx[s], dy[s]);
            g[2 * s] = gs[0];
            g[2 * s + 1] = gs[1];
            hs[2 * s] = hh[0];
            hs[2 * s + 1] = hh[1];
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
    let m = 2 * n;
    let (pf, ff) = (flat(ring), flat_mut(fring));
    let (g, hs) = (&sc.g[..m], &sc.hs[..m]);
    let mut lo = [0.0 as Real; LANES];
    let mut up = [0.0 as Real; LANES];
    let chunks = pf
        .chunks_exact(LANES)
        .zip(g.chunks_exact(LANES))
        .zip(hs.chunks_exact(LANES))
        .zip(ff.chunks_exact_mut(LANES));
    for (((pc, gc), hc), fc) in chunks {
        for k in 0..LANES {
            fc[k] = wall_component(&wall, pc[k], gc[k] + hc[k], k, &mut lo, &mut up);
        }
    }
    // m is even: a remainder is one (x, y) pair, in lanes 0 and 1
    let whole = m / LANES * LANES;
    for j in whole..m {
        ff[j] = wall_component(&wall, pf[j], g[j] + hs[j], j - whole, &mut lo, &mut up);
    }
    acc.add_ring(&lo, &up, bigger(bigger(lm[0], lm[1]), bigger(lm[2], lm[3])));
}
