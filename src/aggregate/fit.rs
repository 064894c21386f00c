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

use super::special::{inv_ln_q, inv_ln_upper_gamma, ln_q, ln_upper_gamma, mills};
use crate::io::agg_schema::TailFitsRow;
use crate::io::schema::Cat;
use crate::sweep::seed::sha256_hex;
use rand::{RngExt, SeedableRng};
use rand_pcg::Pcg64Mcg;
use statrs::function::erf::erfc;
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
    let mut v = vec![""];
    for m in MODELS {
        for p in m.0.param_names() {
            if !v.contains(p) {
                v.push(p);
            }
        }
    }
    v
}

/// The values of the `verdict` column: a model, `inconclusive`, or "" (no comparison).
pub fn verdict_names() -> Vec<&'static str> {
    let mut v = model_names();
    v.extend(["inconclusive", ""]);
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
    fn sample(&self, a: f64, t: Params, n: usize, rng: &mut Pcg64Mcg) -> Vec<f64> {
        let lq = ln_q(a / t[0]);
        (0..n)
            .map(|_| (t[0] * inv_ln_q(unit_open(rng).ln() + lq)).max(a))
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
    fn sample(&self, a: f64, t: Params, n: usize, rng: &mut Pcg64Mcg) -> Vec<f64> {
        let lq = ln_q((a - t[0]) / t[1]);
        (0..n)
            .map(|_| (t[0] + t[1] * inv_ln_q(unit_open(rng).ln() + lq)).max(a))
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
    fn sample(&self, a: f64, t: Params, n: usize, rng: &mut Pcg64Mcg) -> Vec<f64> {
        let s = 1.0 / t[1];
        let g = ln_upper_gamma(s, (a / t[0]).powf(t[1]));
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
        // start from the better of beta = 1 (exp) and beta = 2 (halfnorm)
        let e = Exp.mle(a, tail).0;
        let h = HalfNorm.mle(a, tail).0;
        let starts = [
            [(1.0 / e[0]).max(1e-12).ln(), 0.0],
            [(2f64.sqrt() * h[0]).max(1e-12).ln(), 2f64.ln()],
        ];
        let x0 = if f(starts[0]) <= f(starts[1]) {
            starts[0]
        } else {
            starts[1]
        };
        let (p, _, conv) = nelder_mead(&f, x0, [0.2, 0.2], 4000);
        let lb = p[1].clamp(bl, bh);
        let mut status = if conv {
            FitStatus::Ok
        } else {
            FitStatus::NoConverge
        };
        if (lb - bl).abs() < 1e-6 || (lb - bh).abs() < 1e-6 {
            status = FitStatus::BoundHit;
        }
        ([p[0].exp(), lb.exp()], status)
    }
    fn comparison(&self) -> Comparison {
        Comparison::Nested("exp")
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

fn fit_tail(model: Model, a: f64, tail: &Tail) -> Fitted {
    let m = model.0;
    let (theta, status) = m.mle(a, tail);
    let theta = if model.k() == 2 && status == FitStatus::Ok {
        newton_polish(model, a, theta, tail)
    } else {
        theta
    };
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
    let n = sorted.len() as f64;
    let mut d: f64 = 0.0;
    for (i, &x) in sorted.iter().enumerate() {
        let c = cdf(f.model, f.a, f.theta, x);
        d = d.max((i as f64 + 1.0) / n - c).max(c - i as f64 / n);
    }
    d
}

/// Vuong's test of model 1 against model 2 on one sample: `(R, R / (sigma sqrt n), p)`, two-sided
/// `p = erfc(|R| / sqrt(2 n sigma^2))`.
pub fn vuong(f1: &Fitted, f2: &Fitted, xs: &[f64]) -> (f64, f64, f64) {
    let n = xs.len() as f64;
    let d: Vec<f64> = xs
        .iter()
        .map(|&x| f1.model.0.logpdf(f1.a, f1.theta, x) - f2.model.0.logpdf(f2.a, f2.theta, x))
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
    /// Parametric-bootstrap draws for the KS p-value (default: `100`).
    pub n_boot: usize,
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

    /// The generator of a stream (a group of samples): seeded from the spec's seed and the
    /// stream, so that groups draw independently and reruns draw the same.
    pub fn rng(&self, stream: u64) -> Pcg64Mcg {
        let h = sha256_hex(format!("softgrain-fit-v1/{}/{stream}", self.0.seed).as_bytes());
        Pcg64Mcg::seed_from_u64(u64::from_str_radix(&h[..16], 16).expect("hex"))
    }

    /// Fits every model at every cut. `xs` are samples (already normalised), `cluster` the
    /// replica of each sample (for the cluster bootstrap and per-replica fits), `stream` names
    /// the group for the generator ([`ValidFitSpec::rng`]).
    pub fn fit(&self, xs: &[f64], cluster: &[u32], stream: u64) -> Vec<TailFitsRow> {
        assert_eq!(xs.len(), cluster.len(), "one cluster id per sample");
        let mut rng = self.rng(stream);
        let s = &self.0;
        let mut cuts: Vec<(f64, &'static str)> = s.cuts.iter().map(|&c| (c, "fixed")).collect();
        if s.ks_min_cut
            && let Some(c) = self.ks_min_cut(xs)
        {
            cuts.push((c, "ks_min"));
        }
        let mut rows = Vec::new();
        for (a, rule) in cuts {
            rows.extend(self.fit_at(a, rule, xs, cluster, &mut rng));
        }
        rows
    }

    /// The cut among the sample's 0-80% quantiles (every 5%) with at least `min_tail` samples
    /// that minimises the KS distance of cexp (the model that contains both exp and halfnorm,
    /// so the choice favours neither).
    pub fn ks_min_cut(&self, xs: &[f64]) -> Option<f64> {
        let mut sorted: Vec<f64> = xs.to_vec();
        sorted.sort_by(f64::total_cmp);
        let n = sorted.len();
        let mut best: Option<(f64, f64)> = None;
        for k in 0..=16 {
            let i = (k as f64 * 0.05 * n as f64) as usize;
            if n - i < self.0.min_tail {
                break;
            }
            let a = sorted[i];
            let tail = &sorted[i..];
            let f = fit_model(Model::CEXP, a, tail);
            let d = ks_distance(&f, tail);
            if best.is_none_or(|b| d < b.1) {
                best = Some((a, d));
            }
        }
        best.map(|b| b.0)
    }

    /// Resamples whole clusters `n_cluster_boot` times and refits every model.
    fn cluster_bootstrap(&self, a: f64, by_cluster: &[Vec<f64>], rng: &mut Pcg64Mcg) -> Bootstrap {
        let mut b = Bootstrap {
            params: MODELS.iter().map(|_| [Vec::new(), Vec::new()]).collect(),
            vuong: MODELS.iter().map(|_| Vec::new()).collect(),
        };
        let k = by_cluster.len();
        if k < 2 {
            return b;
        }
        let n: usize = by_cluster.iter().map(Vec::len).sum();
        for _ in 0..self.0.n_cluster_boot {
            let mut pooled = Vec::with_capacity(n);
            for _ in 0..k {
                let c = (rng.random::<f64>() * k as f64) as usize;
                pooled.extend_from_slice(&by_cluster[c.min(k - 1)]);
            }
            if pooled.len() < 5 {
                continue;
            }
            let tail = Tail::new(&pooled);
            let fits: Vec<Fitted> = MODELS.iter().map(|&m| fit_tail(m, a, &tail)).collect();
            for (i, f) in fits.iter().enumerate() {
                b.params[i][0].push(f.theta[0]);
                b.params[i][1].push(f.theta[1]);
                if let Comparison::Vuong(partner) = f.model.0.comparison() {
                    b.vuong[i].push(vuong(f, &fits[model_index(partner)], &pooled).1);
                }
            }
        }
        b
    }

    fn fit_at(
        &self,
        a: f64,
        rule: &'static str,
        xs: &[f64],
        cluster: &[u32],
        rng: &mut Pcg64Mcg,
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
                p2_name: Cat::from(names.get(1).copied().unwrap_or("")),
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
                verdict: Cat::default(),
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
        let boot = self.cluster_bootstrap(a, &by_cluster, rng);
        let mut rows = Vec::new();
        for (i, f) in fits.iter().enumerate() {
            let m = f.model;
            let d = ks_distance(f, &tx);
            // parametric bootstrap of the KS distance with refits
            let mut exceed = 0usize;
            for _ in 0..s.n_boot {
                let mut xb = sample(m, a, f.theta, n, rng);
                xb.sort_by(f64::total_cmp);
                let fb = fit_model(m, a, &xb);
                if ks_distance(&fb, &xb) >= d {
                    exceed += 1;
                }
            }
            let gof_p = (s.n_boot > 0).then(|| (1 + exceed) as f64 / (s.n_boot + 1) as f64);
            let (mut vr, mut vn, mut vp, mut nlr) = (None, None, None, None);
            let verdict = match m.0.comparison() {
                Comparison::Vuong(partner) => {
                    let (r, z, p) = vuong(f, &fits[model_index(partner)], &tx);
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
            let (vlo, vhi) = interval(&boot.vuong[i]);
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
                n_boot: s.n_boot as i64,
                vuong_r: vr,
                vuong_r_norm: vn,
                vuong_p: vp,
                vuong_norm_lo: vlo,
                vuong_norm_hi: vhi,
                nested_lr_p: nlr,
                verdict: Cat::from(verdict),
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
