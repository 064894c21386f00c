//! Special functions in log space for the truncated tail models: the normal tail `Q(z)`, the
//! Mills ratio, the upper incomplete gamma `Gamma(s, y)`, and their inverses for sampling.
//!
//! `erfc` is libm's (about 1e-16 relative; statrs's is 1e-10 off), `ln_gamma` and the inverse
//! normal CDF are statrs's. statrs has no log-space upper
//! incomplete gamma (and its regularised one panics at `y = 0`), so [`ln_upper_gamma`] is
//! computed here: series for the lower function when `y < s + 1`, Lentz's continued fraction in
//! log space otherwise (Numerical Recipes, 3rd ed., section 6.2).

use statrs::function::gamma::ln_gamma;

/// The complementary error function (libm: correctly rounded to about 1 ulp).
pub fn erfc(x: f64) -> f64 {
    libm::erfc(x)
}
use std::f64::consts::{PI, SQRT_2};

/// `ln phi(z)`, the log standard normal density.
pub fn ln_phi(z: f64) -> f64 {
    -0.5 * z * z - 0.5 * (2.0 * PI).ln()
}

/// `ln Q(z)`, `Q(z) = 1 - Phi(z)`, accurate far into the upper tail.
pub fn ln_q(z: f64) -> f64 {
    if z < 25.0 {
        (0.5 * erfc(z / SQRT_2)).ln()
    } else {
        // asymptotic series of the Mills ratio
        let z2 = z * z;
        ln_phi(z) - z.ln() + (1.0 - 1.0 / z2 + 3.0 / (z2 * z2) - 15.0 / (z2 * z2 * z2)).ln()
    }
}

/// Mills ratio `phi(z) / Q(z)`.
pub fn mills(z: f64) -> f64 {
    (ln_phi(z) - ln_q(z)).exp()
}

/// `z` with `Q(z) = exp(lq)` (inverse of [`ln_q`]), by Newton's method on `ln Q` from a
/// starting point given by the inverse CDF where that is accurate.
pub fn inv_ln_q(lq: f64) -> f64 {
    use statrs::distribution::{ContinuousCDF, Normal};
    let q = lq.exp();
    let mut z = if q > 1e-300 && q < 1.0 {
        let n = Normal::new(0.0, 1.0).expect("unit normal");
        n.inverse_cdf(1.0 - q).clamp(-40.0, 40.0)
    } else {
        (-2.0 * lq).sqrt()
    };
    if !z.is_finite() {
        z = (-2.0 * lq).max(0.0).sqrt();
    }
    for _ in 0..60 {
        let f = ln_q(z) - lq;
        // d ln Q / dz = -mills(z)
        let d = -mills(z);
        let step = f / d;
        z -= step;
        if step.abs() < 1e-14 * (1.0 + z.abs()) {
            break;
        }
    }
    z
}

/// `ln Gamma(s, y)`, the log upper incomplete gamma function, for `s > 0`, `y >= 0`.
pub fn ln_upper_gamma(s: f64, y: f64) -> f64 {
    debug_assert!(s > 0.0);
    if y <= 0.0 {
        return ln_gamma(s);
    }
    if y < s + 1.0 {
        // lower regularised P by its series, then Q = 1 - P
        let mut sum = 1.0 / s;
        let mut term = sum;
        let mut a = s;
        for _ in 0..10_000 {
            a += 1.0;
            term *= y / a;
            sum += term;
            if term.abs() <= sum.abs() * (0.5 * f64::EPSILON) {
                break;
            }
        }
        let ln_p = sum.ln() - y + s * y.ln() - ln_gamma(s);
        ln_gamma(s) + (-ln_p.exp()).ln_1p()
    } else {
        // continued fraction for Gamma(s, y) e^y y^-s (modified Lentz)
        let tiny = 1e-300;
        let mut b = y + 1.0 - s;
        let mut c = 1.0 / tiny;
        let mut d = 1.0 / b;
        let mut h = d;
        for i in 1..10_000 {
            let an = -(i as f64) * (i as f64 - s);
            b += 2.0;
            d = an * d + b;
            if d.abs() < tiny {
                d = tiny;
            }
            c = b + an / c;
            if c.abs() < tiny {
                c = tiny;
            }
            d = 1.0 / d;
            let del = d * c;
            h *= del;
            // (1e-16 is below the spacing of doubles near 1: it would never stop early)
            if (del - 1.0).abs() <= 2.0 * f64::EPSILON {
                break;
            }
        }
        -y + s * y.ln() + h.ln()
    }
}

/// `y` with `ln Gamma(s, y) = target` (`target <= ln Gamma(s)`), by safeguarded Newton steps in
/// `ln y`.
pub fn inv_ln_upper_gamma(s: f64, target: f64) -> f64 {
    let top = ln_gamma(s);
    if target >= top {
        return 0.0;
    }
    // bracket in t = ln y
    let (mut lo, mut hi) = (-50.0f64, 1.0f64);
    while ln_upper_gamma(s, hi.exp()) > target {
        hi += 1.0;
        if hi > 800f64.ln() + 10.0 {
            break;
        }
    }
    while ln_upper_gamma(s, lo.exp()) < target && lo > -700.0 {
        lo -= 10.0;
    }
    let mut t = 0.5 * (lo + hi);
    for _ in 0..200 {
        let y = t.exp();
        let g = ln_upper_gamma(s, y);
        let f = g - target;
        if f > 0.0 {
            lo = t;
        } else {
            hi = t;
        }
        // d ln Gamma(s, y) / d ln y = -y^s e^-y / Gamma(s, y)
        let deriv = -(s * t - y - g).exp();
        let mut next = t - f / deriv;
        if !(next > lo && next < hi && next.is_finite()) {
            next = 0.5 * (lo + hi);
        }
        if (next - t).abs() < 1e-13 * (1.0 + t.abs()) {
            t = next;
            break;
        }
        t = next;
    }
    t.exp()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn erfc_has_its_known_values_to_1e_14() {
        // erfc to 20 digits (Abramowitz and Stegun, table 7.1; DLMF 7.2), quoted as published
        #[allow(clippy::excessive_precision)]
        let known = [
            (-1.0, 1.842_700_792_949_714_869_3),
            (0.0, 1.0),
            (0.5, 0.479_500_122_186_953_462_3),
            (1.0, 0.157_299_207_050_285_130_7),
            (2.0, 4.677_734_981_047_265_838e-3),
            (3.0, 2.209_049_699_858_544_137e-5),
            (5.0, 1.537_459_794_428_034_850e-12),
            (10.0, 2.088_487_583_762_544_757e-45),
        ];
        for (x, want) in known {
            let got = erfc(x);
            assert!(
                ((got - want) / want).abs() < 1e-14,
                "erfc({x}) = {got:e}, want {want:e}"
            );
        }
    }

    #[test]
    fn ln_q_matches_erfc_and_asymptotics() {
        for z in [-3.0, 0.0, 1.0, 5.0, 20.0] {
            let direct = (0.5 * erfc(z / SQRT_2)).ln();
            assert!(
                (ln_q(z) - direct).abs() < 1e-12 * direct.abs().max(1.0),
                "{z}"
            );
        }
        // the asymptotic branch (z >= 25) agrees with erfc where erfc is still representable
        for z in [25.0, 26.0, 30.0] {
            let direct = (0.5 * erfc(z / SQRT_2)).ln();
            assert!(
                (ln_q(z) - direct).abs() < 1e-9 * direct.abs(),
                "{z}: {} vs {direct}",
                ln_q(z)
            );
        }
        assert!(ln_q(60.0).is_finite() && ln_q(60.0) < -1800.0);
        for z in [-2.0, 0.3, 4.0, 12.0, 40.0] {
            assert!(
                (inv_ln_q(ln_q(z)) - z).abs() < 1e-9 * (1.0 + z.abs()),
                "{z}"
            );
        }
    }

    #[test]
    fn upper_gamma_matches_known_values() {
        // Gamma(1, y) = e^-y; Gamma(0.5, y) = sqrt(pi) erfc(sqrt(y)); Gamma(2, y) = (1 + y) e^-y
        for y in [0.0, 0.1, 1.0, 3.0, 30.0, 700.0] {
            assert!(
                (ln_upper_gamma(1.0, y) + y).abs() < 1e-12 * (1.0 + y),
                "s=1 y={y}"
            );
            assert!(
                (ln_upper_gamma(2.0, y) - ((1.0 + y).ln() - y)).abs() < 1e-12 * (1.0 + y),
                "s=2 y={y}"
            );
            if y < 600.0 {
                let e = (PI.sqrt() * erfc(y.sqrt())).ln();
                assert!(
                    (ln_upper_gamma(0.5, y) - e).abs() < 1e-10 * (1.0 + e.abs()),
                    "s=0.5 y={y}"
                );
            }
        }
        for (s, y) in [(0.25, 0.7), (3.3, 2.0), (1.7, 40.0), (0.5, 1e-6)] {
            let g = ln_upper_gamma(s, y);
            assert!(
                (inv_ln_upper_gamma(s, g) - y).abs() < 1e-8 * (1.0 + y),
                "s={s} y={y}"
            );
        }
    }
}
