use super::*;

/// A Gaussian centred at 0, truncated to `x >= a`.
pub struct HalfNorm;

impl TailModel for HalfNorm {
    fn name(&self) -> &'static str {
        "halfnorm"
    }
    fn param_names(&self) -> &'static [&'static str] {
        &["sigma"]
    }
    fn logpdf(&self, a: f64, t: Params, x: f64) -> f64 {
        -0.5 * (x / t[0]).powi(2) - t[0].ln() - LN_SQRT_2PI - ln_q(a / t[0])
    }
    fn ln_survival(&self, a: f64, t: Params, x: f64) -> f64 {
        ln_q(x / t[0]) - ln_q(a / t[0])
    }
    fn logpdfs(&self, a: f64, t: Params, xs: &[f64]) -> Vec<f64> {
        let c = t[0].ln() + LN_SQRT_2PI + ln_q(a / t[0]);
        xs.iter().map(|&x| -0.5 * (x / t[0]).powi(2) - c).collect()
    }
    fn ks_distance(&self, a: f64, t: Params, sorted: &[f64]) -> f64 {
        let qa = ln_q(a / t[0]);
        ks_with(a, sorted, |x| -(ln_q(x / t[0]) - qa).exp_m1())
    }
    fn sample(&self, a: f64, t: Params, n: usize, rng: &mut Pcg64Mcg) -> Vec<f64> {
        let c = a / t[0];
        (0..n)
            .map(|_| {
                let z = if c < 0.5 {
                    // |N(0, 1)| conditioned on >= c: at least 62% accepted
                    loop {
                        let z = rng.sample::<f64, _>(StandardNormal).abs();
                        if z >= c {
                            break z;
                        }
                    }
                } else {
                    normal_tail(c, rng)
                };
                (t[0] * z).max(a)
            })
            .collect()
    }
    fn loglik(&self, a: f64, t: Params, tail: &Tail) -> f64 {
        -0.5 * tail.s2 / (t[0] * t[0]) - tail.n() * (t[0].ln() + LN_SQRT_2PI + ln_q(a / t[0]))
    }
    fn mle(&self, a: f64, tail: &Tail) -> (Params, FitStatus) {
        // fixed point sigma^2 = m2 / (1 + z mills(z)), z = a / sigma, from sigma0 = sqrt(m2)
        let m2 = tail.s2 / tail.n();
        let mut s = m2.sqrt();
        let mut ok = false;
        for _ in 0..10_000 {
            let z = a / s;
            let next = (m2 / (1.0 + z * mills(z))).sqrt();
            if (next - s).abs() < 1e-13 * s {
                s = next;
                ok = true;
                break;
            }
            s = next;
        }
        let status = if ok && s.is_finite() {
            FitStatus::Ok
        } else {
            FitStatus::NoConverge
        };
        ([s, 0.0], status)
    }
    fn comparison(&self) -> Comparison {
        Comparison::Vuong("exp")
    }
}
