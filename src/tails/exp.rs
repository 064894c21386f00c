use super::*;

/// `lambda exp(-lambda (x - a))`: the exponential tail.
pub struct Exp;

impl TailModel for Exp {
    fn name(&self) -> &'static str {
        "exp"
    }
    fn param_names(&self) -> &'static [&'static str] {
        &["lambda"]
    }
    fn logpdf(&self, a: f64, t: Params, x: f64) -> f64 {
        t[0].ln() - t[0] * (x - a)
    }
    fn ln_survival(&self, a: f64, t: Params, x: f64) -> f64 {
        -t[0] * (x - a)
    }
    fn sample(&self, a: f64, t: Params, n: usize, rng: &mut Pcg64Mcg) -> Vec<f64> {
        (0..n).map(|_| a - unit_open(rng).ln() / t[0]).collect()
    }
    fn loglik(&self, a: f64, t: Params, tail: &Tail) -> f64 {
        let n = tail.n();
        n * t[0].ln() - t[0] * (tail.s1 - n * a)
    }
    fn mle(&self, a: f64, tail: &Tail) -> (Params, FitStatus) {
        ([1.0 / (tail.mean - a).max(1e-300), 0.0], FitStatus::Ok)
    }
    fn standard_errors(&self, _a: f64, t: Params, tail: &Tail) -> Params {
        [t[0] / tail.n().sqrt(), f64::NAN]
    }
    fn comparison(&self) -> Comparison {
        Comparison::Vuong("halfnorm")
    }
}
