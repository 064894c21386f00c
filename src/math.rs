//! Numbers and vectors.
//!
//! Everything inside the engine is in reduced units: lengths in units of the unstretched membrane
//! radius `r0`'s unit (the scene's `r0` is usually 1), masses in units of the point mass `m`, and
//! forces in the same units as the paper's `E = eps*l0` and `P*l0`. Conversion happens only at the
//! input boundary ([`crate::spec`]). `Real` is `f64` everywhere: the contact potentials are very
//! stiff and relaxation tolerances reach 1e-10 relative, which f32 cannot represent.

use std::ops::{Add, AddAssign, Mul, Neg, Sub, SubAssign};

/// The floating-point type of the engine.
pub type Real = f64;

/// A 2D vector (a point position, a velocity or a force). `repr(C)`: a slice of them is a flat
/// `[x0, y0, x1, y1, ...]` array of reals ([`flat`], [`flat_mut`]), which the hot loops use.
#[derive(Clone, Copy, Debug, Default, PartialEq, bytemuck::Pod, bytemuck::Zeroable)]
#[repr(C)]
pub struct Vec2 {
    /// x component.
    pub x: Real,
    /// y component.
    pub y: Real,
}

impl Vec2 {
    /// The zero vector.
    pub const ZERO: Vec2 = Vec2 { x: 0.0, y: 0.0 };

    /// A vector from its components.
    #[inline(always)]
    pub const fn new(x: Real, y: Real) -> Self {
        Vec2 { x, y }
    }

    /// Dot product.
    #[inline(always)]
    pub fn dot(self, o: Vec2) -> Real {
        self.x * o.x + self.y * o.y
    }

    /// z component of the cross product `self x o`.
    #[inline(always)]
    pub fn cross(self, o: Vec2) -> Real {
        self.x * o.y - self.y * o.x
    }

    /// Squared length.
    #[inline(always)]
    pub fn norm2(self) -> Real {
        self.dot(self)
    }

    /// Length.
    #[inline(always)]
    pub fn norm(self) -> Real {
        self.norm2().sqrt()
    }

    /// The right-hand perpendicular `(y, -x)`: for a counter-clockwise polygon edge this is the
    /// outward normal direction.
    #[inline(always)]
    pub fn perp_right(self) -> Vec2 {
        Vec2::new(self.y, -self.x)
    }

    /// True when both components are finite.
    #[inline(always)]
    pub fn is_finite(self) -> bool {
        self.x.is_finite() && self.y.is_finite()
    }
}

/// Compare-select maximum of the hot loops: one `maxpd`, so reductions over it vectorise. It
/// ignores a NaN `x` (unlike a NaN check); callers catch non-finite values separately.
#[inline(always)]
pub fn bigger(m: Real, x: Real) -> Real {
    if x > m { x } else { m }
}

/// `1 / sqrt(x)` for `x > 0` from IEEE multiplications and subtractions only: the classic
/// exponent-halving first guess (relative error below 3.5%), then four Newton steps
/// `y (3/2 - x/2 y^2)`, each of which squares the error (3.5e-2, 1.8e-3, 5e-6, 4e-11, then
/// rounding), so the result is within a few ulp of the true value.
///
/// Why not `1.0 / x.sqrt()`: the hot loops need `1/l` for every spring and contact, and a
/// square root plus a division occupy the divider for about 5 cycles per value, which was the
/// limit of the spring loop; these 18 operations run on the multiply/add ports, vectorise, and
/// give the same bits on every machine and vector width (no fused multiply-add, no table-based
/// approximate instruction). `x = 0` gives a large finite value, not infinity; callers that can
/// meet it check it. NaN stays NaN.
#[inline(always)]
pub fn rsqrt(x: Real) -> Real {
    const MAGIC: u64 = 0x5FE6_EB50_C7B5_37A9;
    let mut y = Real::from_bits(MAGIC.wrapping_sub(x.to_bits() >> 1));
    let hx = 0.5 * x;
    for _ in 0..4 {
        y = y * (1.5 - hx * y * y);
    }
    y
}

/// A slice of vectors as its flat array of components `[x0, y0, x1, y1, ...]`.
#[inline(always)]
pub fn flat(v: &[Vec2]) -> &[Real] {
    bytemuck::cast_slice(v)
}

/// A mutable slice of vectors as its flat array of components.
#[inline(always)]
pub fn flat_mut(v: &mut [Vec2]) -> &mut [Real] {
    bytemuck::cast_slice_mut(v)
}

impl Add for Vec2 {
    type Output = Vec2;
    #[inline(always)]
    fn add(self, o: Vec2) -> Vec2 {
        Vec2::new(self.x + o.x, self.y + o.y)
    }
}
impl Sub for Vec2 {
    type Output = Vec2;
    #[inline(always)]
    fn sub(self, o: Vec2) -> Vec2 {
        Vec2::new(self.x - o.x, self.y - o.y)
    }
}
impl Neg for Vec2 {
    type Output = Vec2;
    #[inline(always)]
    fn neg(self) -> Vec2 {
        Vec2::new(-self.x, -self.y)
    }
}
impl Mul<Real> for Vec2 {
    type Output = Vec2;
    #[inline(always)]
    fn mul(self, s: Real) -> Vec2 {
        Vec2::new(self.x * s, self.y * s)
    }
}
impl Mul<Vec2> for Real {
    type Output = Vec2;
    #[inline(always)]
    fn mul(self, v: Vec2) -> Vec2 {
        Vec2::new(self * v.x, self * v.y)
    }
}
impl AddAssign for Vec2 {
    #[inline(always)]
    fn add_assign(&mut self, o: Vec2) {
        self.x += o.x;
        self.y += o.y;
    }
}
impl SubAssign for Vec2 {
    #[inline(always)]
    fn sub_assign(&mut self, o: Vec2) {
        self.x -= o.x;
        self.y -= o.y;
    }
}

/// Shoelace area of a closed polygon (positive when counter-clockwise).
pub fn polygon_area(pts: &[Vec2]) -> Real {
    let n = pts.len();
    let mut a = 0.0;
    for i in 0..n {
        let p = pts[i];
        let q = pts[(i + 1) % n];
        a += p.cross(q);
    }
    0.5 * a
}

/// Perimeter of a closed polygon.
pub fn polygon_perimeter(pts: &[Vec2]) -> Real {
    let n = pts.len();
    (0..n).map(|i| (pts[(i + 1) % n] - pts[i]).norm()).sum()
}

/// Area centroid of a closed polygon (falls back to the vertex mean for a degenerate polygon).
pub fn polygon_centroid(pts: &[Vec2]) -> Vec2 {
    let n = pts.len();
    let mut a = 0.0;
    let mut c = Vec2::ZERO;
    for i in 0..n {
        let p = pts[i];
        let q = pts[(i + 1) % n];
        let w = p.cross(q);
        a += w;
        c += (p + q) * w;
    }
    if a.abs() > 1e-300 {
        c * (1.0 / (3.0 * a))
    } else {
        let mut m = Vec2::ZERO;
        for p in pts {
            m += *p;
        }
        m * (1.0 / n as Real)
    }
}

/// Even-odd (crossing number) point-in-polygon test.
pub fn point_in_polygon(p: Vec2, pts: &[Vec2]) -> bool {
    let n = pts.len();
    let mut inside = false;
    let mut j = n - 1;
    for i in 0..n {
        let a = pts[i];
        let b = pts[j];
        if (a.y > p.y) != (b.y > p.y) {
            let x = a.x + (p.y - a.y) * (b.x - a.x) / (b.y - a.y);
            if p.x < x {
                inside = !inside;
            }
        }
        j = i;
    }
    inside
}

/// True when the closed segments `[a, b]` and `[c, d]` properly intersect (cross each other).
pub fn segments_cross(a: Vec2, b: Vec2, c: Vec2, d: Vec2) -> bool {
    let d1 = (b - a).cross(c - a);
    let d2 = (b - a).cross(d - a);
    let d3 = (d - c).cross(a - c);
    let d4 = (d - c).cross(b - c);
    ((d1 > 0.0 && d2 < 0.0) || (d1 < 0.0 && d2 > 0.0))
        && ((d3 > 0.0 && d4 < 0.0) || (d3 < 0.0 && d4 > 0.0))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn unit_square_area_perimeter_centroid() {
        let sq = [
            Vec2::new(0.0, 0.0),
            Vec2::new(1.0, 0.0),
            Vec2::new(1.0, 1.0),
            Vec2::new(0.0, 1.0),
        ];
        assert!((polygon_area(&sq) - 1.0).abs() < 1e-15);
        assert!((polygon_perimeter(&sq) - 4.0).abs() < 1e-15);
        let c = polygon_centroid(&sq);
        assert!((c.x - 0.5).abs() < 1e-15 && (c.y - 0.5).abs() < 1e-15);
        assert!(point_in_polygon(Vec2::new(0.3, 0.7), &sq));
        assert!(!point_in_polygon(Vec2::new(1.3, 0.7), &sq));
    }

    #[test]
    fn crossing_segments() {
        let o = Vec2::new(0.0, 0.0);
        assert!(segments_cross(
            o,
            Vec2::new(1.0, 1.0),
            Vec2::new(0.0, 1.0),
            Vec2::new(1.0, 0.0)
        ));
        assert!(!segments_cross(
            o,
            Vec2::new(1.0, 0.0),
            Vec2::new(0.0, 1.0),
            Vec2::new(1.0, 1.0)
        ));
    }

    #[test]
    fn rsqrt_within_a_few_ulp_of_the_true_value() {
        // a log-uniform sweep over 1e-30 .. 1e30 (squared lengths of any scene) plus edge values
        let mut worst: Real = 0.0;
        let mut x: Real = 1e-30;
        while x < 1e30 {
            for v in [x, x * (1.0 + 1e-12), x * 1.37, x * 2.0, x * 3.999] {
                let exact = 1.0 / v.sqrt();
                let rel = ((rsqrt(v) - exact) / exact).abs();
                worst = worst.max(rel);
            }
            x *= 1.618;
        }
        assert!(
            worst < 4.0 * Real::EPSILON,
            "worst relative error {worst:e}"
        );
        for v in [1.0, 4.0, 0.25, 1e-300, 1e300, Real::MIN_POSITIVE] {
            let exact = 1.0 / v.sqrt();
            assert!(
                ((rsqrt(v) - exact) / exact).abs() < 4.0 * Real::EPSILON,
                "{v:e}"
            );
        }
        assert!(rsqrt(Real::NAN).is_nan());
        assert!(rsqrt(0.0).is_finite() && rsqrt(0.0) > 1e150);
    }
}
