use super::*;

/// A Gaussian with free mean and width, truncated to `x >= a`; mu is bounded to
/// `[a - 50 sd, max x]` and `bound_hit` when it reaches a bound.
pub struct TruncNorm;

impl TailModel for TruncNorm {
    fn name(&self) -> &'static str {
        "truncnorm"
    }
    fn param_names(&self) -> &'static [&'static str] {
        &["mu", "sigma"]
    }
    fn logpdf(&self, a: f64, t: Params, x: f64) -> f64 {
        -0.5 * ((x - t[0]) / t[1]).powi(2) - t[1].ln() - LN_SQRT_2PI - ln_q((a - t[0]) / t[1])
    }
    fn ln_survival(&self, a: f64, t: Params, x: f64) -> f64 {
        ln_q((x - t[0]) / t[1]) - ln_q((a - t[0]) / t[1])
    }
    fn logpdfs(&self, a: f64, t: Params, xs: &[f64]) -> Vec<f64> {
        let c = t[1].ln() + LN_SQRT_2PI + ln_q((a - t[0]) / t[1]);
        xs.iter()
            .map(|&x| -0.5 * ((x - t[0]) / t[1]).powi(2) - c)
            .collect()
    }
    fn ks_distance(&self, a: f64, t: Params, sorted: &[f64]) -> f64 {
        let qa = ln_q((a - t[0]) / t[1]);
        ks_with(a, sorted, |x| -(ln_q((x - t[0]) / t[1]) - qa).exp_m1())
    }
    fn sample(&self, a: f64, t: Params, n: usize, rng: &mut Pcg64Mcg) -> Vec<f64> {
        let c = (a - t[0]) / t[1];
        (0..n)
            .map(|_| {
                let z = if c < 0.5 {
                    // N(0, 1) conditioned on >= c: at least 31% accepted
                    loop {
                        let z = rng.sample::<f64, _>(StandardNormal);
                        if z >= c {
                            break z;
                        }
                    }
                } else {
                    normal_tail(c, rng)
                };
                (t[0] + t[1] * z).max(a)
            })
            .collect()
    }
    fn loglik(&self, a: f64, t: Params, tail: &Tail) -> f64 {
        let (m, s, n) = (t[0], t[1], tail.n());
        -0.5 * (tail.s2 - 2.0 * m * tail.s1 + n * m * m) / (s * s)
            - n * (s.ln() + LN_SQRT_2PI + ln_q((a - m) / s))
    }
    fn mle(&self, a: f64, tail: &Tail) -> (Params, FitStatus) {
        let sd = tail.sd.max(1e-12);
        let (mu_lo, mu_hi) = (a - 50.0 * sd, tail.max);
        let f = |p: [f64; 2]| {
            let mu = p[0].clamp(mu_lo, mu_hi);
            let pen = (p[0] - mu).abs() * 1e6;
            -self.loglik(a, [mu, p[1].exp()], tail) + pen
        };
        let (p, _, conv) = nelder_mead(&f, [tail.mean, sd.ln()], [0.5 * sd, 0.3], 4000);
        let mu = p[0].clamp(mu_lo, mu_hi);
        let mut status = if conv {
            FitStatus::Ok
        } else {
            FitStatus::NoConverge
        };
        if (mu - mu_lo).abs() < 1e-6 * sd || (mu - mu_hi).abs() < 1e-6 * sd {
            status = FitStatus::BoundHit;
        }
        ([mu, p[1].exp()], status)
    }
    fn comparison(&self) -> Comparison {
        Comparison::Vuong("exp")
    }
}
