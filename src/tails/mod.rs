//! Truncated tail models of a force distribution on `x >= a` (FITS.md): densities, survival
//! functions, sampling and maximum-likelihood fits, one file per model, and the tests that
//! compare two fits of one sample (Vuong, nested likelihood ratio, KS distance).
//!
//! Pure statistics: this layer knows nothing of datasets, tables, sweeps or the command line
//! (the fitting machinery over groups and bootstraps is `aggregate::fit`, the table that holds
//! the results `io::agg_schema`; both build on this module).
//!
//! ## Models
//! Each model is one implementation of [`TailModel`] (density, survival, sampling, likelihood,
//! maximum-likelihood fit, and which model it is compared with), listed in [`MODELS`]:
//! `exp`, `halfnorm`, `truncnorm` and `cexp`. Adding a model is one more file with one more
//! implementation and one more entry; every table, bootstrap and verdict goes over [`MODELS`].
//!
//! ## References
//! * A. Clauset, C. R. Shalizi, M. E. J. Newman, *Power-law distributions in empirical data*,
//!   SIAM Review 51, 661 (2009), doi:10.1137/070710111 (tail cuts by KS, bootstrap p-values).
//! * Q. H. Vuong, *Likelihood ratio tests for model selection and non-nested hypotheses*,
//!   Econometrica 57, 307 (1989), doi:10.2307/1912557.
//! * B. P. van Eerd et al., PRE 75, 060302 (2007): P(f) ~ exp(-c f^alpha) in 2D packings.

mod cexp;
mod exp;
mod halfnorm;
pub mod special;
mod truncnorm;

pub use cexp::CExp;
pub use exp::Exp;
pub use halfnorm::HalfNorm;
pub use truncnorm::TruncNorm;

use rand::RngExt;
use rand_distr::StandardNormal;
use rand_pcg::Pcg64Mcg;
use special::{erfc, inv_ln_upper_gamma, ln_q, ln_upper_gamma, mills};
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

/// The verdict of a comparison the data do not decide.
pub const INCONCLUSIVE: &str = "inconclusive";

/// The values of the `verdict` column: a model or `inconclusive` (null: no comparison).
pub fn verdict_names() -> Vec<&'static str> {
    let mut v = model_names();
    v.push(INCONCLUSIVE);
    v
}

crate::choice! {
    /// Why a fit cannot be trusted (or `Ok`).
    FitStatus {
        /// A proper maximum.
        Ok = "ok",
        /// Fewer tail samples than the minimum.
        TooFew = "too_few",
        /// The maximum lies on a parameter bound (truncnorm's mu, cexp's beta).
        BoundHit = "bound_hit",
        /// The optimiser did not converge.
        NoConverge = "no_converge",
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

/// Truncated samples come from the untruncated distribution by rejection when the tail keeps at
/// least this much of its mass (ln 0.05: at most 20 trials per sample), else by inverse
/// transform.
const REJECTION_LN_MASS: f64 = -2.995_732_273_553_991;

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
pub(crate) fn fit_light(model: Model, a: f64, tail: &Tail) -> Fitted {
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

pub(crate) fn fit_tail(model: Model, a: f64, tail: &Tail) -> Fitted {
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
