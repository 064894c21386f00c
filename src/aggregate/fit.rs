//! Tail fits of a force distribution (FITS.md): truncated models on `x >= a`, fitted by maximum
//! likelihood on the raw samples, with standard errors from the observed Fisher information,
//! Vuong and nested likelihood-ratio tests, AIC/BIC, the KS distance with a
//! parametric-bootstrap p-value, a cluster bootstrap over replicas for intervals, and
//! per-replica fits.
//!
//! Parse, validate, fit: [`FitSpec`] -> [`FitSpec::check`] -> [`ValidFitSpec::fit`]. Every random
//! draw comes from a generator seeded by the spec's seed and the caller's stream, so a rerun
//! gives identical numbers.
//!
//! ## Models
//! Each model is one implementation of [`TailModel`] (density, survival, sampling, likelihood,
//! maximum-likelihood fit, and which model it is compared with), listed in [`MODELS`]:
//! `exp`, `halfnorm`, `truncnorm` and `cexp`. Adding a model is one more implementation and one
//! more entry; every table, bootstrap and verdict goes over [`MODELS`].
//!
//! ## References
//! * A. Clauset, C. R. Shalizi, M. E. J. Newman, *Power-law distributions in empirical data*,
//!   SIAM Review 51, 661 (2009), doi:10.1137/070710111 (tail cuts by KS, bootstrap p-values).
//! * Q. H. Vuong, *Likelihood ratio tests for model selection and non-nested hypotheses*,
//!   Econometrica 57, 307 (1989), doi:10.2307/1912557.
//! * B. P. van Eerd et al., PRE 75, 060302 (2007): P(f) ~ exp(-c f^alpha) in 2D packings.

use super::special::{erfc, inv_ln_upper_gamma, ln_q, ln_upper_gamma, mills};
use crate::io::agg_schema::TailFitsRow;
use crate::io::schema::Cat;
use crate::sweep::seed::sha256_hex;
use rand::{RngExt, SeedableRng};
use rand_distr::StandardNormal;
use rand_pcg::Pcg64Mcg;
use rayon::prelude::*;
use std::cell::OnceCell;
use std::fmt;

/// Parameters of a model; models with one parameter leave the second at 0.
pub type Params = [f64; 2];

/// How a model's row is compared with another model on the same tail sample.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Comparison {
    /// Vuong's non-nested test against the named model.
    Vuong(&'static str),
    /// The nested likelihood-ratio test against the named model (which this one contains).
    Nested(&'static str),
}

/// One truncated tail model on `x >= a`.
pub trait TailModel: Sync {
    /// Output name (the `model` column).
    fn name(&self) -> &'static str;
    /// Names of its parameters, one per free parameter (at most 2).
    fn param_names(&self) -> &'static [&'static str];
    /// Log density at `x >= a`.
    fn logpdf(&self, a: f64, t: Params, x: f64) -> f64;
    /// `ln P(X > x | X >= a)` for `x >= a`.
    fn ln_survival(&self, a: f64, t: Params, x: f64) -> f64;
    /// Log densities at every `x` of `xs` (all `>= a`).
    fn logpdfs(&self, a: f64, t: Params, xs: &[f64]) -> Vec<f64> {
        xs.iter().map(|&x| self.logpdf(a, t, x)).collect()
    }
    /// The KS distance of a sample in ascending order, all `>= a`, against the model.
    fn ks_distance(&self, a: f64, t: Params, sorted: &[f64]) -> f64 {
        ks_with(a, sorted, |x| -self.ln_survival(a, t, x).exp_m1())
    }
    /// `n` draws (inverse transform), each `>= a`.
    fn sample(&self, a: f64, t: Params, n: usize, rng: &mut Pcg64Mcg) -> Vec<f64>;
    /// Log-likelihood of a whole tail sample (from its sufficient statistics where it can).
    fn loglik(&self, a: f64, t: Params, tail: &Tail) -> f64 {
        tail.xs.iter().map(|&x| self.logpdf(a, t, x)).sum()
    }
    /// The maximum-likelihood parameters and whether they are a proper interior maximum.
    fn mle(&self, a: f64, tail: &Tail) -> (Params, FitStatus);
    /// Standard errors from the observed Fisher information (numerical Hessian by default).
    fn standard_errors(&self, a: f64, t: Params, tail: &Tail) -> Params {
        numerical_standard_errors(self, a, t, tail)
    }
    /// Which model this one's row is compared with.
    fn comparison(&self) -> Comparison;
}

/// A tail model, as the tables and tests hold it.
#[derive(Clone, Copy)]
pub struct Model(pub &'static dyn TailModel);

impl Model {
    /// `lambda exp(-lambda (x - a))`.
    pub const EXP: Model = Model(&Exp);
    /// Gaussian centred at 0, truncated to `x >= a`.
    pub const HALFNORM: Model = Model(&HalfNorm);
    /// Gaussian with free mean and width, truncated to `x >= a`.
    pub const TRUNCNORM: Model = Model(&TruncNorm);
    /// Compressed/stretched exponential `exp(-(x/f0)^beta)`, truncated to `x >= a`.
    pub const CEXP: Model = Model(&CExp);

    /// Output name.
    pub fn name(self) -> &'static str {
        self.0.name()
    }
    /// Number of free parameters.
    pub fn k(self) -> usize {
        self.0.param_names().len()
    }
    /// The model with this name.
    pub fn from_name(name: &str) -> Option<Model> {
        MODELS.iter().copied().find(|m| m.name() == name)
    }
}

impl PartialEq for Model {
    fn eq(&self, o: &Model) -> bool {
        self.name() == o.name()
    }
}

impl fmt::Debug for Model {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

impl fmt::Display for Model {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

/// Every model, in output order.
pub static MODELS: &[Model] = &[Model::EXP, Model::HALFNORM, Model::TRUNCNORM, Model::CEXP];

/// The names of [`MODELS`] (the values of the `model` and `vs_model` columns).
pub fn model_names() -> Vec<&'static str> {
    MODELS.iter().map(|m| m.name()).collect()
}

/// Every parameter name of every model, and "" (the second parameter of one-parameter models).
pub fn param_names() -> Vec<&'static str> {
    let mut v = Vec::new();
    for m in MODELS {
        for p in m.0.param_names() {
            if !v.contains(p) {
                v.push(p);
            }
        }
    }
    v
}

/// A goodness-of-fit p-value as text: `< 0.01` where it sits at its Monte Carlo floor
/// `1 / (n_boot + 1)` (no draw was as extreme as the data: the p-value is below the floor, not
/// at it), else its value to 3 decimals; `-` without one.
pub fn gof_p_text(p: Option<f64>, n_boot: i64) -> String {
    let Some(p) = p.filter(|p| p.is_finite()) else {
        return "-".into();
    };
    let floor = 1.0 / (n_boot.max(0) as f64 + 1.0);
    if n_boot > 0 && p <= floor * (1.0 + 1e-9) {
        // the floor rounded up to one significant digit: 1/101 -> 0.01
        let k = floor.log10().floor();
        let unit = 10f64.powf(k);
        let up = (floor / unit - 1e-9).ceil() * unit;
        let digits = (-k).max(0.0) as usize;
        let digits = if (up / 10f64.powf(k + 1.0) - 1.0).abs() < 1e-9 {
            digits.saturating_sub(1)
        } else {
            digits
        };
        format!("< {up:.digits$}")
    } else {
        format!("{p:.3}")
    }
}

/// The values of the `verdict` column: a model or `inconclusive` (null: no comparison).
pub fn verdict_names() -> Vec<&'static str> {
    let mut v = model_names();
    v.push("inconclusive");
    v
}

/// Why a fit cannot be trusted (or `Ok`).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum FitStatus {
    /// A proper maximum.
    Ok,
    /// Fewer tail samples than the minimum.
    TooFew,
    /// The maximum lies on a parameter bound (truncnorm's mu, cexp's beta).
    BoundHit,
    /// The optimiser did not converge.
    NoConverge,
}

impl FitStatus {
    /// Every status's name.
    pub const NAMES: &'static [&'static str] = &["ok", "too_few", "bound_hit", "no_converge"];

    /// Output name.
    pub fn name(self) -> &'static str {
        match self {
            FitStatus::Ok => "ok",
            FitStatus::TooFew => "too_few",
            FitStatus::BoundHit => "bound_hit",
            FitStatus::NoConverge => "no_converge",
        }
    }
}

/// cexp's bounds on beta (FITS.md).
pub const BETA_RANGE: (f64, f64) = (0.3, 4.0);

/// A fitted model on `x >= a`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Fitted {
    /// Model.
    pub model: Model,
    /// Cut.
    pub a: f64,
    /// Parameters (see [`TailModel::param_names`]).
    pub theta: Params,
    /// Standard errors from the observed Fisher information.
    pub se: Params,
    /// Log-likelihood of the sample.
    pub loglik: f64,
    /// Sample size.
    pub n: usize,
    /// Reason code.
    pub status: FitStatus,
}

const LN_SQRT_2PI: f64 = 0.918_938_533_204_672_8;

/// A tail sample with the statistics the likelihoods use.
pub struct Tail<'a> {
    /// The samples (all `>= a`).
    pub xs: &'a [f64],
    /// Sum of x.
    pub s1: f64,
    /// Sum of x^2.
    pub s2: f64,
    /// Mean.
    pub mean: f64,
    /// Standard deviation (population).
    pub sd: f64,
    /// Largest sample.
    pub max: f64,
    lnx: OnceCell<Vec<f64>>,
}

impl<'a> Tail<'a> {
    /// The statistics of `xs`.
    pub fn new(xs: &'a [f64]) -> Self {
        let n = xs.len() as f64;
        let s1: f64 = xs.iter().sum();
        let s2: f64 = xs.iter().map(|x| x * x).sum();
        let mean = s1 / n;
        let var = (s2 / n - mean * mean).max(0.0);
        Tail {
            xs,
            s1,
            s2,
            mean,
            sd: var.sqrt(),
            max: xs.iter().cloned().fold(f64::NEG_INFINITY, f64::max),
            lnx: OnceCell::new(),
        }
    }

    /// `ln x` of every sample, computed once.
    pub fn lnx(&self) -> &[f64] {
        self.lnx
            .get_or_init(|| self.xs.iter().map(|x| x.ln()).collect())
    }

    fn n(&self) -> f64 {
        self.xs.len() as f64
    }
}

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

/// The compressed/stretched exponential `exp(-(x/f0)^beta)`, truncated to `x >= a`, with beta
/// in [`BETA_RANGE`]; beta = 1 is `exp`, beta = 2 is `halfnorm`.
pub struct CExp;

impl CExp {
    fn ln_z(a: f64, t: Params) -> f64 {
        let (f0, b) = (t[0], t[1]);
        f0.ln() - b.ln() + ln_upper_gamma(1.0 / b, (a / f0).powf(b))
    }
}

impl TailModel for CExp {
    fn name(&self) -> &'static str {
        "cexp"
    }
    fn param_names(&self) -> &'static [&'static str] {
        &["f0", "beta"]
    }
    fn logpdf(&self, a: f64, t: Params, x: f64) -> f64 {
        -(x / t[0]).powf(t[1]) - CExp::ln_z(a, t)
    }
    fn ln_survival(&self, a: f64, t: Params, x: f64) -> f64 {
        let s = 1.0 / t[1];
        ln_upper_gamma(s, (x / t[0]).powf(t[1])) - ln_upper_gamma(s, (a / t[0]).powf(t[1]))
    }
    fn logpdfs(&self, a: f64, t: Params, xs: &[f64]) -> Vec<f64> {
        let c = CExp::ln_z(a, t);
        xs.iter().map(|&x| -(x / t[0]).powf(t[1]) - c).collect()
    }
    fn ks_distance(&self, a: f64, t: Params, sorted: &[f64]) -> f64 {
        // the normalisation Gamma(1/beta, (a/f0)^beta) once, not once per sample
        let s = 1.0 / t[1];
        let ga = ln_upper_gamma(s, (a / t[0]).powf(t[1]));
        ks_with(a, sorted, |x| {
            -(ln_upper_gamma(s, (x / t[0]).powf(t[1])) - ga).exp_m1()
        })
    }
    fn sample(&self, a: f64, t: Params, n: usize, rng: &mut Pcg64Mcg) -> Vec<f64> {
        let s = 1.0 / t[1];
        let ya = (a / t[0]).powf(t[1]);
        let g = ln_upper_gamma(s, ya);
        if g - statrs::function::gamma::ln_gamma(s) > REJECTION_LN_MASS
            && let Ok(gamma) = rand_distr::Gamma::new(s, 1.0)
        {
            // X = f0 G^(1/beta), G ~ Gamma(1/beta) conditioned on G >= (a/f0)^beta
            return (0..n)
                .map(|_| {
                    loop {
                        let y: f64 = rng.sample(gamma);
                        if y >= ya {
                            break (t[0] * y.powf(s)).max(a);
                        }
                    }
                })
                .collect();
        }
        // a thin tail of Gamma(s) beyond its mode: y_a + Exp(lambda), accepted with
        // (y / y_a)^(s-1) exp(-(1 - lambda)(y - y_a)) <= 1 (lambda = 1 - (s-1)/y_a for s > 1)
        if ya > (s - 1.0).max(0.0) && ya > 0.0 {
            let lambda = if s > 1.0 { 1.0 - (s - 1.0) / ya } else { 1.0 };
            return (0..n)
                .map(|_| {
                    loop {
                        let y = ya - unit_open(rng).ln() / lambda;
                        let ln_r = (s - 1.0) * (y / ya).ln() - (1.0 - lambda) * (y - ya);
                        if unit_open(rng).ln() <= ln_r {
                            break (t[0] * y.powf(s)).max(a);
                        }
                    }
                })
                .collect();
        }
        (0..n)
            .map(|_| (t[0] * inv_ln_upper_gamma(s, unit_open(rng).ln() + g).powf(s)).max(a))
            .collect()
    }
    fn loglik(&self, a: f64, t: Params, tail: &Tail) -> f64 {
        // (x/f0)^beta = exp(beta (ln x - ln f0)), with ln x computed once per sample
        let lf0 = t[0].ln();
        let sum: f64 = tail.lnx().iter().map(|lx| (t[1] * (lx - lf0)).exp()).sum();
        -sum - tail.n() * CExp::ln_z(a, t)
    }
    fn mle(&self, a: f64, tail: &Tail) -> (Params, FitStatus) {
        // start from the better of beta = 1 (the exp fit) and beta = 2 (a Gaussian of the
        // sample's second moment)
        let e = Exp.mle(a, tail).0;
        let m2 = tail.s2 / tail.n();
        let starts = [
            [(1.0 / e[0]).max(1e-12), 1.0],
            [(2.0 * m2).sqrt().max(1e-12), 2.0],
        ];
        let ll = |t: Params| self.loglik(a, t, tail);
        let x0 = if ll(starts[0]) >= ll(starts[1]) {
            starts[0]
        } else {
            starts[1]
        };
        if let Some(r) = cexp_newton(a, tail, x0) {
            return r;
        }
        // the simplex where Newton's method does not settle
        let (bl, bh) = (BETA_RANGE.0.ln(), BETA_RANGE.1.ln());
        let f = |p: [f64; 2]| {
            let lb = p[1].clamp(bl, bh);
            let pen = (p[1] - lb).abs() * 1e6;
            let v = -self.loglik(a, [p[0].exp(), lb.exp()], tail);
            if v.is_finite() {
                v + pen
            } else {
                f64::MAX / 4.0
            }
        };
        let (p, _, conv) = nelder_mead(&f, [x0[0].ln(), x0[1].ln()], [0.2, 0.2], 4000);
        let lb = p[1].clamp(bl, bh);
        let mut status = if conv {
            FitStatus::Ok
        } else {
            FitStatus::NoConverge
        };
        if (lb - bl).abs() < 1e-6 || (lb - bh).abs() < 1e-6 {
            status = FitStatus::BoundHit;
        }
        let t = [p[0].exp(), lb.exp()];
        if status == FitStatus::Ok {
            (newton_polish(Model::CEXP, a, t, tail), status)
        } else {
            (t, status)
        }
    }
    fn comparison(&self) -> Comparison {
        Comparison::Nested("exp")
    }
}

/// Maximum likelihood of `cexp` by Newton's method in `(ln f0, beta)` with a line search: the
/// data's part of the gradient and Hessian in closed form from three sums over the samples
/// (`sum u`, `sum u L`, `sum u L^2`, `u = (x/f0)^beta`, `L = ln(x/f0)`; one exponential per
/// sample and iteration), the normalisation's part (`n ln Z`, no sum) by finite differences.
/// beta is held in [`BETA_RANGE`] (a bound reached is `bound_hit`). `None` when it does not
/// converge in 100 iterations (the caller falls back to the simplex).
fn cexp_newton(a: f64, tail: &Tail, t0: Params) -> Option<(Params, FitStatus)> {
    let lnx = tail.lnx();
    let n = tail.n();
    let (bl, bh) = BETA_RANGE;
    let z = |phi: f64, b: f64| n * CExp::ln_z(a, [phi.exp(), b]);
    let sums = |phi: f64, b: f64| {
        let (mut s0, mut s1, mut s2) = (0.0, 0.0, 0.0);
        for lx in lnx {
            let l = lx - phi;
            let u = (b * l).exp();
            s0 += u;
            s1 += u * l;
            s2 += u * l * l;
        }
        (s0, s1, s2)
    };
    let (mut phi, mut b) = (t0[0].ln(), t0[1].clamp(bl, bh));
    // the sums at the current point, kept from the line search that reached it
    let mut at = sums(phi, b);
    let mut f = at.0 + z(phi, b);
    if !f.is_finite() {
        return None;
    }
    for _ in 0..100 {
        let (s0, s1, s2) = at;
        // the normalisation: 5-point first and 3-point second differences
        let (hp, hb) = (1e-3, 1e-3 * b);
        let d1 = |g: &dyn Fn(f64) -> f64, h: f64| {
            (8.0 * (g(h) - g(-h)) - (g(2.0 * h) - g(-2.0 * h))) / (12.0 * h)
        };
        let zp = |d: f64| z(phi + d, b);
        let zb = |d: f64| z(phi, b + d);
        let z0 = z(phi, b);
        let gz = [d1(&zp, hp), d1(&zb, hb)];
        let (kp, kb) = (1e-4, 1e-4 * b);
        let hzpp = (z(phi + kp, b) - 2.0 * z0 + z(phi - kp, b)) / (kp * kp);
        let hzbb = (z(phi, b + kb) - 2.0 * z0 + z(phi, b - kb)) / (kb * kb);
        let hzpb = (z(phi + kp, b + kb) - z(phi + kp, b - kb) - z(phi - kp, b + kb)
            + z(phi - kp, b - kb))
            / (4.0 * kp * kb);
        let g = [-b * s0 + gz[0], s1 + gz[1]];
        let mut hm = [[b * b * s0 + hzpp, -s0 - b * s1 + hzpb], [0.0, s2 + hzbb]];
        hm[1][0] = hm[0][1];
        // beta at a bound with the gradient pushing out: move ln f0 alone
        let at_lo = b <= bl && g[1] > 0.0;
        let at_hi = b >= bh && g[1] < 0.0;
        // far from the optimum the Hessian need not be positive definite: shift its diagonal
        // until it is (Levenberg-Marquardt), so that the step goes downhill
        let (h00, h01, h11) = (hm[0][0], hm[0][1], hm[1][1]);
        let scale = h00.abs().max(h11.abs()).max(h01.abs());
        if !(scale > 0.0 && scale.is_finite()) {
            return None;
        }
        let shifted;
        let step = if at_lo || at_hi {
            shifted = !(h00 > 1e-9 * scale);
            [-g[0] / if shifted { 1e-3 * scale } else { h00 }, 0.0]
        } else {
            let lmin = 0.5 * (h00 + h11 - ((h00 - h11).powi(2) + 4.0 * h01 * h01).sqrt());
            shifted = !(lmin > 1e-9 * scale);
            let d = if shifted { 1e-3 * scale - lmin } else { 0.0 };
            let (h00, h11) = (h00 + d, h11 + d);
            let det = h00 * h11 - h01 * h01;
            if !(det > 0.0 && h00 > 0.0) {
                return None;
            }
            [
                -(h11 * g[0] - h01 * g[1]) / det,
                -(h00 * g[1] - h01 * g[0]) / det,
            ]
        };
        let mut t = 1.0;
        let (mut next, mut fnext) = (None, f);
        while t > 1e-12 {
            let (p2, b2) = (phi + t * step[0], (b + t * step[1]).clamp(bl, bh));
            let sm = sums(p2, b2);
            let v = sm.0 + z(p2, b2);
            if v <= f {
                next = Some((p2, b2));
                fnext = v;
                at = sm;
                break;
            }
            t *= 0.5;
        }
        let Some((p2, b2)) = next else {
            // no decrease along the step: at the optimum to rounding
            break;
        };
        let moved = (p2 - phi).abs().max((b2 - b).abs() / b);
        (phi, b) = (p2, b2);
        let df = f - fnext;
        f = fnext;
        if !shifted && (moved < 1e-11 || df <= 1e-15 * f.abs()) {
            let status = if b <= bl || b >= bh {
                FitStatus::BoundHit
            } else {
                FitStatus::Ok
            };
            return Some(([phi.exp(), b], status));
        }
    }
    // ran out of iterations or stalled: accept only a point where the gradient vanishes
    let (s0, s1, _) = at;
    let h = 1e-3;
    let gphi = -b * s0 + (z(phi + h, b) - z(phi - h, b)) / (2.0 * h);
    let gb = s1 + (z(phi, b + h * b) - z(phi, b - h * b)) / (2.0 * h * b);
    let scale = n.max(1.0);
    let interior = b > bl && b < bh;
    if gphi.abs() < 1e-6 * scale && (!interior || gb.abs() < 1e-6 * scale) {
        let status = if interior {
            FitStatus::Ok
        } else {
            FitStatus::BoundHit
        };
        return Some(([phi.exp(), b], status));
    }
    None
}

/// Truncated samples come from the untruncated distribution by rejection when the tail keeps at
/// least this much of its mass (ln 0.05: at most 20 trials per sample), else by inverse
/// transform.
const REJECTION_LN_MASS: f64 = -2.995_732_273_553_991;

/// What a bootstrap draw is for (part of its generator's key).
#[derive(Clone, Copy)]
enum DrawKind {
    /// A cluster-bootstrap resample.
    Cluster,
    /// A parametric draw of the goodness-of-fit test of the model with this index.
    Gof(u64),
}

/// SplitMix64's finaliser: a bijective mix of 64 bits.
fn mix64(mut z: u64) -> u64 {
    z = z.wrapping_add(0x9e37_79b9_7f4a_7c15);
    z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
    z ^ (z >> 31)
}

/// The generator of one bootstrap draw: from the group's key, what the draw is for, the cut
/// and the draw's index, so that draws can run in any order on any thread.
fn draw_rng(key: u64, kind: DrawKind, cut: u64, draw: u64) -> Pcg64Mcg {
    let what = match kind {
        DrawKind::Cluster => 0,
        DrawKind::Gof(m) => 1 + m,
    };
    let mut h = key;
    for v in [what, cut, draw] {
        h = mix64(h ^ mix64(v));
    }
    Pcg64Mcg::seed_from_u64(h)
}

/// A standard normal draw conditioned on `z >= c`, for `c >= 0.5`: Robert's exponential
/// rejection (Statistics and Computing 5, 121 (1995)), at least 80% accepted.
fn normal_tail(c: f64, rng: &mut Pcg64Mcg) -> f64 {
    let lambda = 0.5 * (c + (c * c + 4.0).sqrt());
    loop {
        let z = c - unit_open(rng).ln() / lambda;
        if unit_open(rng).ln() <= -0.5 * (z - lambda) * (z - lambda) {
            break z;
        }
    }
}

/// A uniform draw in (0, 1].
fn unit_open(rng: &mut Pcg64Mcg) -> f64 {
    1.0 - rng.random::<f64>()
}

/// Log density of `model` with parameters `t` at `x >= a`.
pub fn logpdf(model: Model, a: f64, t: Params, x: f64) -> f64 {
    model.0.logpdf(a, t, x)
}

/// Tail CDF `P(X <= x | X >= a)`.
pub fn cdf(model: Model, a: f64, t: Params, x: f64) -> f64 {
    if x <= a {
        return 0.0;
    }
    -model.0.ln_survival(a, t, x).exp_m1()
}

/// Draws `n` samples from the truncated model (inverse transform).
pub fn sample(model: Model, a: f64, t: Params, n: usize, rng: &mut Pcg64Mcg) -> Vec<f64> {
    model.0.sample(a, t, n, rng)
}

/// Minimises `f` over 2 variables from `x0` (Nelder-Mead, with restarts); returns the point, the
/// value and whether the simplex converged.
fn nelder_mead(
    f: &dyn Fn([f64; 2]) -> f64,
    x0: [f64; 2],
    step: [f64; 2],
    max_iter: usize,
) -> ([f64; 2], f64, bool) {
    let mut best = (x0, f(x0));
    let mut converged = false;
    for restart in 0..2 {
        let s = if restart == 0 {
            step
        } else {
            [step[0] * 0.1, step[1] * 0.1]
        };
        let mut p = [
            best.0,
            [best.0[0] + s[0], best.0[1]],
            [best.0[0], best.0[1] + s[1]],
        ];
        let mut v = [f(p[0]), f(p[1]), f(p[2])];
        converged = false;
        for _ in 0..max_iter {
            let mut idx = [0usize, 1, 2];
            idx.sort_by(|&i, &j| v[i].total_cmp(&v[j]));
            let (b, m, w) = (idx[0], idx[1], idx[2]);
            let spread = (v[w] - v[b]).abs();
            let size = ((p[w][0] - p[b][0]).abs() + (p[w][1] - p[b][1]).abs())
                .max((p[m][0] - p[b][0]).abs() + (p[m][1] - p[b][1]).abs());
            if spread <= 1e-10 * (1.0 + v[b].abs()) && size < 1e-7 {
                converged = true;
                break;
            }
            let c = [(p[b][0] + p[m][0]) / 2.0, (p[b][1] + p[m][1]) / 2.0];
            let at = |k: f64| [c[0] + k * (p[w][0] - c[0]), c[1] + k * (p[w][1] - c[1])];
            let r = at(-1.0);
            let fr = f(r);
            if fr < v[b] {
                let e = at(-2.0);
                let fe = f(e);
                if fe < fr {
                    p[w] = e;
                    v[w] = fe;
                } else {
                    p[w] = r;
                    v[w] = fr;
                }
            } else if fr < v[m] {
                p[w] = r;
                v[w] = fr;
            } else {
                let (k, fk) = if fr < v[w] {
                    let q = at(-0.5);
                    (q, f(q))
                } else {
                    let q = at(0.5);
                    (q, f(q))
                };
                if fk < v[w].min(fr) {
                    p[w] = k;
                    v[w] = fk;
                } else {
                    for i in [m, w] {
                        p[i] = [(p[i][0] + p[b][0]) / 2.0, (p[i][1] + p[b][1]) / 2.0];
                        v[i] = f(p[i]);
                    }
                }
            }
        }
        let (ib, _) = v
            .iter()
            .enumerate()
            .min_by(|x, y| x.1.total_cmp(y.1))
            .expect("3 points");
        if v[ib] <= best.1 {
            best = (p[ib], v[ib]);
        }
    }
    (best.0, best.1, converged)
}

/// Maximum-likelihood fit of `model` to `xs` (all `>= a`), without checks of sample size.
pub fn fit_model(model: Model, a: f64, xs: &[f64]) -> Fitted {
    let tail = Tail::new(xs);
    fit_tail(model, a, &tail)
}

/// The maximum-likelihood parameters of `model` on `tail` and their status: the model's own
/// fit, polished by Newton steps for the two-parameter models that fit by the simplex (cexp's
/// Newton fit is converged already).
fn fit_theta(model: Model, a: f64, tail: &Tail) -> (Params, FitStatus) {
    let (theta, status) = model.0.mle(a, tail);
    if model.k() == 2 && status == FitStatus::Ok && model != Model::CEXP {
        (newton_polish(model, a, theta, tail), status)
    } else {
        (theta, status)
    }
}

/// A fit for the bootstraps: parameters and status only (standard errors and log-likelihood
/// are NaN, not computed).
fn fit_light(model: Model, a: f64, tail: &Tail) -> Fitted {
    let (theta, status) = fit_theta(model, a, tail);
    Fitted {
        model,
        a,
        theta,
        se: [f64::NAN; 2],
        loglik: f64::NAN,
        n: tail.xs.len(),
        status,
    }
}

fn fit_tail(model: Model, a: f64, tail: &Tail) -> Fitted {
    let m = model.0;
    let (theta, status) = fit_theta(model, a, tail);
    Fitted {
        model,
        a,
        theta,
        se: m.standard_errors(a, theta, tail),
        loglik: m.loglik(a, theta, tail),
        n: tail.xs.len(),
        status,
    }
}

/// Newton steps on the log-likelihood (finite-difference gradient and Hessian) from the simplex
/// optimum, accepted only while the likelihood increases: brings interior maxima of the
/// two-parameter models to ~1e-9 relative, where the simplex stops near 1e-7.
fn newton_polish(model: Model, a: f64, mut t: Params, tail: &Tail) -> Params {
    let ll = |p: Params| model.0.loglik(a, p, tail);
    let mut f = ll(t);
    for _ in 0..20 {
        let h = [1e-5 * t[0].abs().max(1e-3), 1e-5 * t[1].abs().max(1e-3)];
        let at = |d0: f64, d1: f64| ll([t[0] + d0 * h[0], t[1] + d1 * h[1]]);
        let g = [
            (at(1.0, 0.0) - at(-1.0, 0.0)) / (2.0 * h[0]),
            (at(0.0, 1.0) - at(0.0, -1.0)) / (2.0 * h[1]),
        ];
        let h00 = (at(1.0, 0.0) - 2.0 * f + at(-1.0, 0.0)) / (h[0] * h[0]);
        let h11 = (at(0.0, 1.0) - 2.0 * f + at(0.0, -1.0)) / (h[1] * h[1]);
        let h01 =
            (at(1.0, 1.0) - at(1.0, -1.0) - at(-1.0, 1.0) + at(-1.0, -1.0)) / (4.0 * h[0] * h[1]);
        let det = h00 * h11 - h01 * h01;
        if !(det > 0.0 && h00 < 0.0) {
            break; // not a maximum's neighbourhood: keep the simplex answer
        }
        let step = [
            -(h11 * g[0] - h01 * g[1]) / det,
            -(h00 * g[1] - h01 * g[0]) / det,
        ];
        let next = [t[0] + step[0], t[1] + step[1]];
        if model == Model::CEXP && !(next[1] > BETA_RANGE.0 && next[1] < BETA_RANGE.1)
            || next[1] <= 0.0
            || next[0] <= 0.0 && model == Model::CEXP
        {
            break;
        }
        let fn_ = ll(next);
        if !(fn_ >= f) {
            break;
        }
        let small = step[0].abs() <= 1e-12 * t[0].abs().max(1e-9)
            && step[1].abs() <= 1e-12 * t[1].abs().max(1e-9);
        t = next;
        f = fn_;
        if small {
            break;
        }
    }
    t
}

/// Standard errors from the observed Fisher information: the numerical Hessian of the
/// log-likelihood in the natural parameters (the default of [`TailModel::standard_errors`]).
fn numerical_standard_errors<M: TailModel + ?Sized>(
    m: &M,
    a: f64,
    t: Params,
    tail: &Tail,
) -> Params {
    let ll = |p: Params| m.loglik(a, p, tail);
    if m.param_names().len() == 1 {
        let h = 1e-4 * t[0];
        let d2 = (ll([t[0] + h, 0.0]) - 2.0 * ll(t) + ll([t[0] - h, 0.0])) / (h * h);
        return [
            if d2 < 0.0 {
                (-1.0 / d2).sqrt()
            } else {
                f64::NAN
            },
            f64::NAN,
        ];
    }
    let h = [1e-4 * t[0].abs().max(1e-3), 1e-4 * t[1].abs().max(1e-3)];
    let e = |i: usize, s: f64| {
        if i == 0 {
            [h[0] * s, 0.0]
        } else {
            [0.0, h[1] * s]
        }
    };
    let add = |p: Params, d: Params| [p[0] + d[0], p[1] + d[1]];
    let f0 = ll(t);
    let mut hess = [[0.0; 2]; 2];
    for i in 0..2 {
        hess[i][i] = (ll(add(t, e(i, 1.0))) - 2.0 * f0 + ll(add(t, e(i, -1.0)))) / (h[i] * h[i]);
    }
    let pp = ll(add(add(t, e(0, 1.0)), e(1, 1.0)));
    let pm = ll(add(add(t, e(0, 1.0)), e(1, -1.0)));
    let mp = ll(add(add(t, e(0, -1.0)), e(1, 1.0)));
    let mm = ll(add(add(t, e(0, -1.0)), e(1, -1.0)));
    hess[0][1] = (pp - pm - mp + mm) / (4.0 * h[0] * h[1]);
    // covariance = inverse of the observed information (-Hessian)
    let (i00, i01, i11) = (-hess[0][0], -hess[0][1], -hess[1][1]);
    let det = i00 * i11 - i01 * i01;
    if det > 0.0 && i00 > 0.0 {
        [(i11 / det).sqrt(), (i00 / det).sqrt()]
    } else {
        [f64::NAN, f64::NAN]
    }
}

/// KS distance of a sorted sample against the fitted tail CDF.
pub fn ks_distance(f: &Fitted, sorted: &[f64]) -> f64 {
    f.model.0.ks_distance(f.a, f.theta, sorted)
}

/// The KS distance of a sorted sample against the CDF `cdf` of a tail cut at `a` (0 at and
/// below the cut).
fn ks_with(a: f64, sorted: &[f64], cdf: impl Fn(f64) -> f64) -> f64 {
    let n = sorted.len() as f64;
    let mut d = 0.0f64;
    for (i, &x) in sorted.iter().enumerate() {
        let c = if x <= a { 0.0 } else { cdf(x) };
        d = d.max((i as f64 + 1.0) / n - c).max(c - i as f64 / n);
    }
    d
}

/// Vuong's test of model 1 against model 2 on one sample: `(R, R / (sigma sqrt n), p)`, two-sided
/// `p = erfc(|R| / sqrt(2 n sigma^2))`.
pub fn vuong(f1: &Fitted, f2: &Fitted, xs: &[f64]) -> (f64, f64, f64) {
    let n = xs.len() as f64;
    let l2 = f2.model.0.logpdfs(f2.a, f2.theta, xs);
    let d: Vec<f64> = f1
        .model
        .0
        .logpdfs(f1.a, f1.theta, xs)
        .iter()
        .zip(&l2)
        .map(|(p, q)| p - q)
        .collect();
    let r: f64 = d.iter().sum();
    let mean = r / n;
    let var = d.iter().map(|x| (x - mean) * (x - mean)).sum::<f64>() / n;
    if var <= 0.0 {
        return (r, 0.0, 1.0);
    }
    let norm = r / (var.sqrt() * n.sqrt());
    (r, norm, erfc(r.abs() / (2.0 * n * var).sqrt()))
}

/// p-value of the nested likelihood-ratio test `2 (l_big - l_small) ~ chi^2_1`.
pub fn nested_lr_p(big: &Fitted, small: &Fitted) -> f64 {
    erfc((big.loglik - small.loglik).max(0.0).sqrt())
}

/// What to fit (raw, as given by the user).
#[derive(Clone, Debug, PartialEq)]
pub struct FitSpec {
    /// Fixed cuts f_min (in units of the force scale) (default: `0.5, 1, 1.5, 2`).
    pub cuts: Vec<f64>,
    /// Also choose the cut that minimises cexp's KS distance (default: `true`).
    pub ks_min_cut: bool,
    /// Minimum tail sample (default: `50`).
    pub min_tail: usize,
    /// Most parametric-bootstrap draws for the KS p-value (default: `100`).
    pub n_boot: usize,
    /// Sequential stopping of the parametric bootstrap (Besag and Clifford): stop at the draw
    /// whose refit KS distance is the `boot_exceed`-th to reach the observed one (default:
    /// `10`; `0`: always `n_boot` draws).
    pub boot_exceed: usize,
    /// Cluster-bootstrap resamples of replicas for intervals (default: `100`).
    pub n_cluster_boot: usize,
    /// Seed of every draw (default: `0`).
    pub seed: u64,
}

impl Default for FitSpec {
    fn default() -> Self {
        FitSpec {
            cuts: vec![0.5, 1.0, 1.5, 2.0],
            ks_min_cut: true,
            min_tail: 50,
            n_boot: 100,
            boot_exceed: 10,
            n_cluster_boot: 100,
            seed: 0,
        }
    }
}

/// A bad fit specification.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum FitError {
    /// A parameter out of range.
    #[error("fit '{key}': {message}")]
    Invalid {
        /// Which setting.
        key: &'static str,
        /// What is allowed.
        message: String,
    },
}

impl FitSpec {
    /// Validates the specification.
    pub fn check(self) -> Result<ValidFitSpec, FitError> {
        if self.cuts.is_empty() && !self.ks_min_cut {
            return Err(FitError::Invalid {
                key: "f_min",
                message: "give at least one cut or enable the KS-minimising cut".into(),
            });
        }
        if let Some(c) = self.cuts.iter().find(|c| !(c.is_finite() && **c >= 0.0)) {
            return Err(FitError::Invalid {
                key: "f_min",
                message: format!("cuts must be finite and >= 0, got {c}"),
            });
        }
        if !(5..=100_000_000).contains(&self.min_tail) {
            return Err(FitError::Invalid {
                key: "min_tail",
                message: format!("must be in [5, 1e8], got {}", self.min_tail),
            });
        }
        if self.n_boot > 100_000 || self.n_cluster_boot > 100_000 {
            return Err(FitError::Invalid {
                key: "n_boot",
                message: "bootstrap counts must be at most 100000".into(),
            });
        }
        if self.boot_exceed > 100_000 {
            return Err(FitError::Invalid {
                key: "boot_exceed",
                message: format!("must be in [0, 100000], got {}", self.boot_exceed),
            });
        }
        Ok(ValidFitSpec(self))
    }
}

/// A checked [`FitSpec`].
#[derive(Clone, Debug, PartialEq)]
pub struct ValidFitSpec(FitSpec);

fn finite(x: f64) -> Option<f64> {
    x.is_finite().then_some(x)
}

fn percentile(v: &[f64], q: f64) -> Option<f64> {
    let mut w: Vec<f64> = v.iter().cloned().filter(|x| x.is_finite()).collect();
    if w.len() < 2 {
        return None;
    }
    w.sort_by(f64::total_cmp);
    let pos = q * (w.len() - 1) as f64;
    let (i, fr) = (pos.floor() as usize, pos - pos.floor());
    Some(w[i] + fr * (w[(i + 1).min(w.len() - 1)] - w[i]))
}

/// The 95% interval of a bootstrap sample.
fn interval(v: &[f64]) -> (Option<f64>, Option<f64>) {
    (percentile(v, 0.025), percentile(v, 0.975))
}

/// The position in [`MODELS`] of the model named `name`.
fn model_index(name: &str) -> usize {
    MODELS
        .iter()
        .position(|m| m.name() == name)
        .expect("a comparison names a model of MODELS")
}

/// One model refitted to one cluster-bootstrap resample: its parameters and, for Vuong pairs,
/// the normalised Vuong statistic against its partner.
type Refit = (Params, Option<f64>);

/// Cluster-bootstrap replicates of one cut: per model, the parameters of each resample, and
/// the normalised Vuong statistic against its partner.
struct Bootstrap {
    params: Vec<[Vec<f64>; 2]>,
    vuong: Vec<Vec<f64>>,
}

impl ValidFitSpec {
    /// The specification.
    pub fn spec(&self) -> &FitSpec {
        &self.0
    }

    /// The key of a stream (a group of samples): a hash of the spec's seed and the stream, so
    /// that groups draw independently and reruns draw the same. Every draw of the group takes
    /// its own generator from this key ([`draw_rng`]).
    fn stream_key(&self, stream: u64) -> u64 {
        let h = sha256_hex(format!("softgrain-fit-v1/{}/{stream}", self.0.seed).as_bytes());
        u64::from_str_radix(&h[..16], 16).expect("hex")
    }

    /// Fits every model at every cut. `xs` are samples (already normalised), `cluster` the
    /// replica of each sample (for the cluster bootstrap and per-replica fits), `stream` names
    /// the group for the generators. Cuts, models and bootstrap draws run in parallel; every
    /// draw has its own generator, so the rows do not depend on the number of threads.
    pub fn fit(&self, xs: &[f64], cluster: &[u32], stream: u64) -> Vec<TailFitsRow> {
        assert_eq!(xs.len(), cluster.len(), "one cluster id per sample");
        let key = self.stream_key(stream);
        let s = &self.0;
        let mut cuts: Vec<(f64, &'static str)> = s.cuts.iter().map(|&c| (c, "fixed")).collect();
        if s.ks_min_cut
            && let Some(c) = self.ks_min_cut(xs)
        {
            cuts.push((c, "ks_min"));
        }
        let per_cut: Vec<Vec<TailFitsRow>> = cuts
            .par_iter()
            .enumerate()
            .map(|(ci, &(a, rule))| self.fit_at(a, rule, xs, cluster, key, ci as u64))
            .collect();
        per_cut.into_iter().flatten().collect()
    }

    /// The cut among the sample's 0-80% quantiles (every 5%) with at least `min_tail` samples
    /// that minimises the KS distance of cexp (the model that contains both exp and halfnorm,
    /// so the choice favours neither).
    pub fn ks_min_cut(&self, xs: &[f64]) -> Option<f64> {
        let mut sorted: Vec<f64> = xs.to_vec();
        sorted.sort_by(f64::total_cmp);
        let n = sorted.len();
        let starts: Vec<usize> = (0..=16)
            .map(|k| (k as f64 * 0.05 * n as f64) as usize)
            .take_while(|&i| n - i >= self.0.min_tail)
            .collect();
        let ds: Vec<(f64, f64)> = starts
            .par_iter()
            .map(|&i| {
                let (a, tail) = (sorted[i], &sorted[i..]);
                (a, ks_distance(&fit_model(Model::CEXP, a, tail), tail))
            })
            .collect();
        let mut best: Option<(f64, f64)> = None;
        for (a, d) in ds {
            if best.is_none_or(|b| d < b.1) {
                best = Some((a, d));
            }
        }
        best.map(|b| b.0)
    }

    /// Resamples whole clusters `n_cluster_boot` times and refits every model (resample `i`
    /// with its own generator, in parallel).
    fn cluster_bootstrap(&self, a: f64, by_cluster: &[Vec<f64>], key: u64, cut: u64) -> Bootstrap {
        let mut b = Bootstrap {
            params: MODELS.iter().map(|_| [Vec::new(), Vec::new()]).collect(),
            vuong: MODELS.iter().map(|_| Vec::new()).collect(),
        };
        let k = by_cluster.len();
        if k < 2 {
            return b;
        }
        let n: usize = by_cluster.iter().map(Vec::len).sum();
        let resamples: Vec<Option<Vec<Refit>>> = (0..self.0.n_cluster_boot)
            .into_par_iter()
            .map(|i| {
                let mut rng = draw_rng(key, DrawKind::Cluster, cut, i as u64);
                let mut pooled = Vec::with_capacity(n);
                for _ in 0..k {
                    let c = (rng.random::<f64>() * k as f64) as usize;
                    pooled.extend_from_slice(&by_cluster[c.min(k - 1)]);
                }
                if pooled.len() < 5 {
                    return None;
                }
                let tail = Tail::new(&pooled);
                let fits: Vec<Fitted> = MODELS.iter().map(|&m| fit_light(m, a, &tail)).collect();
                Some(
                    fits.iter()
                        .map(|f| {
                            let v = match f.model.0.comparison() {
                                Comparison::Vuong(partner) => {
                                    Some(vuong(f, &fits[model_index(partner)], &pooled).1)
                                }
                                Comparison::Nested(_) => None,
                            };
                            (f.theta, v)
                        })
                        .collect(),
                )
            })
            .collect();
        for r in resamples.into_iter().flatten() {
            for (i, (theta, v)) in r.into_iter().enumerate() {
                b.params[i][0].push(theta[0]);
                b.params[i][1].push(theta[1]);
                if let Some(v) = v {
                    b.vuong[i].push(v);
                }
            }
        }
        b
    }

    /// The parametric-bootstrap p-value of the KS distance `d` of `f` (fitted to a sample of
    /// `n`): draws of `n` from the fitted model, each refitted, count as exceeding when their
    /// own KS distance is `>= d`. Sequential (Besag and Clifford, Biometrika 78, 301 (1991)):
    /// draws are taken in order and the test stops at the `boot_exceed`-th exceedance, at draw
    /// `L`, with `p = boot_exceed / L`; a test that reaches `n_boot` draws gives
    /// `p = (e + 1) / (n_boot + 1)`. Both are exact p-values (`P(p <= alpha) <= alpha` under the
    /// model), and a model that fits costs about `boot_exceed / p` draws instead of `n_boot`.
    /// Draws run in parallel in batches, each with its own generator; the stop is found in draw
    /// order, so the result does not depend on the batch size or thread count. Returns the
    /// p-value (`None` with `n_boot = 0`) and the draws it used. `sorted` is the fitted
    /// sample in ascending order; `stream` and `cut` key the generators as in
    /// [`ValidFitSpec::fit`].
    pub fn gof_p(&self, f: &Fitted, sorted: &[f64], stream: u64, cut: u64) -> (Option<f64>, usize) {
        self.gof_p_keyed(f, ks_distance(f, sorted), self.stream_key(stream), cut)
    }

    fn gof_p_keyed(&self, f: &Fitted, d: f64, key: u64, cut: u64) -> (Option<f64>, usize) {
        const BATCH: usize = 16;
        let (nb, h) = (self.0.n_boot, self.0.boot_exceed);
        if nb == 0 {
            return (None, 0);
        }
        let (m, a, n) = (f.model, f.a, f.n);
        let which = DrawKind::Gof(model_index(m.name()) as u64);
        let mut exceed = 0usize;
        let mut done = 0usize;
        while done < nb {
            let batch: Vec<bool> = (done..nb.min(done + BATCH))
                .into_par_iter()
                .map(|j| {
                    let mut rng = draw_rng(key, which, cut, j as u64);
                    let mut xb = sample(m, a, f.theta, n, &mut rng);
                    xb.sort_by(f64::total_cmp);
                    let fb = fit_light(m, a, &Tail::new(&xb));
                    ks_distance(&fb, &xb) >= d
                })
                .collect();
            for e in batch {
                done += 1;
                if e {
                    exceed += 1;
                    if h > 0 && exceed == h {
                        return (Some(h as f64 / done as f64), done);
                    }
                }
            }
        }
        (Some((exceed + 1) as f64 / (nb + 1) as f64), nb)
    }

    fn fit_at(
        &self,
        a: f64,
        rule: &'static str,
        xs: &[f64],
        cluster: &[u32],
        key: u64,
        cut: u64,
    ) -> Vec<TailFitsRow> {
        let s = &self.0;
        let mut tail: Vec<(f64, u32)> = xs
            .iter()
            .zip(cluster)
            .filter(|(x, _)| **x >= a)
            .map(|(x, c)| (*x, *c))
            .collect();
        tail.sort_by(|p, q| p.0.total_cmp(&q.0).then(p.1.cmp(&q.1)));
        let tx: Vec<f64> = tail.iter().map(|t| t.0).collect();
        let mut clusters: Vec<u32> = tail.iter().map(|t| t.1).collect();
        clusters.sort_unstable();
        clusters.dedup();
        let n = tx.len();
        let blank = |m: Model, status: FitStatus| {
            let names = m.0.param_names();
            let vs = match m.0.comparison() {
                Comparison::Vuong(p) | Comparison::Nested(p) => p,
            };
            TailFitsRow {
                f_min: a,
                f_min_rule: Cat::from(rule),
                model: Cat::from(m.name()),
                n_tail: n as i64,
                n_replicas: clusters.len() as i64,
                p1_name: Cat::from(names[0]),
                p1: None,
                p1_se: None,
                p1_lo: None,
                p1_hi: None,
                p2_name: names.get(1).copied().map(Cat::from),
                p2: None,
                p2_se: None,
                p2_lo: None,
                p2_hi: None,
                loglik: None,
                aic: None,
                bic: None,
                d_aic: None,
                d_bic: None,
                ks_d: None,
                gof_p: None,
                n_boot: 0,
                vs_model: Cat::from(vs),
                vuong_r: None,
                vuong_r_norm: None,
                vuong_p: None,
                vuong_norm_lo: None,
                vuong_norm_hi: None,
                nested_lr_p: None,
                verdict: None,
                cluster_verdict: None,
                rep_llr_favour: None,
                rep_llr_n: None,
                rep_p1_mean: None,
                rep_p1_sd: None,
                rep_n: 0,
                status: Cat::from(status.name()),
            }
        };
        if n < s.min_tail {
            return MODELS
                .iter()
                .map(|&m| blank(m, FitStatus::TooFew))
                .collect();
        }
        let whole = Tail::new(&tx);
        let fits: Vec<Fitted> = MODELS.iter().map(|&m| fit_tail(m, a, &whole)).collect();
        let nf = n as f64;
        let aic: Vec<f64> = fits
            .iter()
            .map(|f| 2.0 * f.model.k() as f64 - 2.0 * f.loglik)
            .collect();
        let bic: Vec<f64> = fits
            .iter()
            .map(|f| f.model.k() as f64 * nf.ln() - 2.0 * f.loglik)
            .collect();
        let amin = aic.iter().cloned().fold(f64::INFINITY, f64::min);
        let bmin = bic.iter().cloned().fold(f64::INFINITY, f64::min);
        let by_cluster: Vec<Vec<f64>> = clusters
            .iter()
            .map(|c| tail.iter().filter(|t| t.1 == *c).map(|t| t.0).collect())
            .collect();
        let boot = self.cluster_bootstrap(a, &by_cluster, key, cut);
        let gofs: Vec<(f64, (Option<f64>, usize))> = fits
            .par_iter()
            .map(|f| {
                let d = ks_distance(f, &tx);
                (d, self.gof_p_keyed(f, d, key, cut))
            })
            .collect();
        let mut rows = Vec::new();
        for (i, f) in fits.iter().enumerate() {
            let m = f.model;
            let (d, (gof_p, n_boot)) = gofs[i];
            let (vlo, vhi) = interval(&boot.vuong[i]);
            let (mut vr, mut vn, mut vp, mut nlr) = (None, None, None, None);
            let (mut cluster_verdict, mut llr_favour, mut llr_n) = (None, None, None);
            let verdict = match m.0.comparison() {
                Comparison::Vuong(partner) => {
                    let g = &fits[model_index(partner)];
                    // each replica's own log-likelihood ratio under the pooled fits
                    let signs: Vec<bool> = by_cluster
                        .iter()
                        .filter(|v| v.len() >= 10)
                        .map(|v| vuong(f, g, v).0)
                        .filter(|r| r.is_finite())
                        .map(|r| r > 0.0)
                        .collect();
                    llr_n = Some(signs.len() as i64);
                    llr_favour = Some(signs.iter().filter(|&&s| s).count() as i64);
                    cluster_verdict = match (vlo, vhi) {
                        (Some(lo), Some(_)) if lo > 0.0 => Some(m.name()),
                        (Some(_), Some(hi)) if hi < 0.0 => Some(partner),
                        (Some(_), Some(_)) => Some("inconclusive"),
                        _ => None,
                    };
                    let (r, z, p) = vuong(f, g, &tx);
                    (vr, vn, vp) = (finite(r), finite(z), finite(p));
                    match (vn, vp) {
                        (Some(_), Some(p)) if p >= 0.05 => "inconclusive",
                        (Some(z), Some(_)) if z > 0.0 => m.name(),
                        (Some(_), Some(_)) => partner,
                        _ => "",
                    }
                }
                Comparison::Nested(small) => {
                    let p = nested_lr_p(f, &fits[model_index(small)]);
                    nlr = Some(p);
                    if p < 0.05 { m.name() } else { small }
                }
            };
            // per-replica fits of the first parameter (replicas with at least 10 tail samples)
            let reps: Vec<f64> = by_cluster
                .iter()
                .filter(|v| v.len() >= 10)
                .map(|v| fit_model(m, a, v).theta[0])
                .filter(|x| x.is_finite())
                .collect();
            let (rm, rsd) = if reps.len() >= 2 {
                let mean = reps.iter().sum::<f64>() / reps.len() as f64;
                let var =
                    reps.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / (reps.len() - 1) as f64;
                (Some(mean), Some(var.sqrt()))
            } else {
                (reps.first().copied(), None)
            };
            let two = m.k() == 2;
            let (p1_lo, p1_hi) = interval(&boot.params[i][0]);
            let (p2_lo, p2_hi) = if two {
                interval(&boot.params[i][1])
            } else {
                (None, None)
            };
            rows.push(TailFitsRow {
                p1: finite(f.theta[0]),
                p1_se: finite(f.se[0]),
                p1_lo,
                p1_hi,
                p2: if two { finite(f.theta[1]) } else { None },
                p2_se: if two { finite(f.se[1]) } else { None },
                p2_lo,
                p2_hi,
                loglik: finite(f.loglik),
                aic: finite(aic[i]),
                bic: finite(bic[i]),
                d_aic: finite(aic[i] - amin),
                d_bic: finite(bic[i] - bmin),
                ks_d: finite(d),
                gof_p,
                n_boot: n_boot as i64,
                vuong_r: vr,
                vuong_r_norm: vn,
                vuong_p: vp,
                vuong_norm_lo: vlo,
                vuong_norm_hi: vhi,
                nested_lr_p: nlr,
                verdict: (!verdict.is_empty()).then(|| Cat::from(verdict)),
                cluster_verdict: cluster_verdict.map(Cat::from),
                rep_llr_favour: llr_favour,
                rep_llr_n: llr_n,
                rep_p1_mean: rm,
                rep_p1_sd: rsd,
                rep_n: reps.len() as i64,
                ..blank(m, f.status)
            });
        }
        rows
    }
}

/// Maximum-likelihood Gaussian of a sample with its KS distance: `(mean, sd, ks_d)`.
pub fn gaussian_fit(xs: &[f64]) -> (f64, f64, f64) {
    let n = xs.len() as f64;
    let mean = xs.iter().sum::<f64>() / n;
    let sd = (xs.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / n).sqrt();
    let mut s = xs.to_vec();
    s.sort_by(f64::total_cmp);
    let mut d: f64 = 0.0;
    for (i, &x) in s.iter().enumerate() {
        let c = if sd > 0.0 {
            1.0 - (ln_q((x - mean) / sd)).exp()
        } else if x >= mean {
            1.0
        } else {
            0.0
        };
        d = d.max((i as f64 + 1.0) / n - c).max(c - i as f64 / n);
    }
    (mean, sd, d)
}

#[cfg(test)]
mod tests {
    use super::gof_p_text;

    #[test]
    fn p_values_at_their_floor_print_as_bounds() {
        assert_eq!(gof_p_text(Some(1.0 / 101.0), 100), "< 0.01");
        assert_eq!(gof_p_text(Some(1.0 / 11.0), 10), "< 0.1");
        assert_eq!(gof_p_text(Some(1.0 / 1001.0), 1000), "< 0.001");
        assert_eq!(gof_p_text(Some(1.0 / 51.0), 50), "< 0.02");
        // above the floor: the value (a sequential test that stopped early is never at it)
        assert_eq!(gof_p_text(Some(2.0 / 101.0), 100), "0.020");
        assert_eq!(gof_p_text(Some(0.25), 40), "0.250");
        assert_eq!(gof_p_text(None, 0), "-");
        assert_eq!(gof_p_text(Some(f64::NAN), 100), "-");
    }
}
