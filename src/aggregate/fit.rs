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
//! The models themselves (densities, sampling, maximum likelihood, the two-model tests) are
//! [`crate::tails`], re-exported here.

pub use crate::tails::*;

use crate::io::agg_schema::{CutRule, TailFitsRow};
use crate::io::schema::Cat;
use crate::sweep::seed::sha256_hex;
use rand::{RngExt, SeedableRng};
use rand_pcg::Pcg64Mcg;
use rayon::prelude::*;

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

impl FitSpec {
    /// The settings as they are recorded in the provenance of every file fitted with them.
    pub fn provenance(&self) -> serde_json::Value {
        serde_json::json!({
            "cuts": self.cuts,
            "ks_min_cut": self.ks_min_cut,
            "min_tail": self.min_tail,
            "n_boot": self.n_boot,
            "boot_exceed": self.boot_exceed,
            "n_cluster_boot": self.n_cluster_boot,
            "seed": self.seed,
        })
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
        let mut cuts: Vec<(f64, CutRule)> = s.cuts.iter().map(|&c| (c, CutRule::Fixed)).collect();
        if s.ks_min_cut
            && let Some(c) = self.ks_min_cut(xs)
        {
            cuts.push((c, CutRule::KsMin));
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

    /// The rows of every model at cut `a`: the fits, their information criteria, bootstrap
    /// intervals and goodness of fit, and each model's comparison with its partner.
    fn fit_at(
        &self,
        a: f64,
        rule: CutRule,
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
        let blank = |m: Model, status: FitStatus| blank_row(a, rule, n, clusters.len(), m, status);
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
            let c = compare(f, &fits, &by_cluster, &tx, interval(&boot.vuong[i]));
            let (rep_p1_mean, rep_p1_sd, rep_n) = replica_spread(m, a, &by_cluster);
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
                vuong_r: c.vuong_r,
                vuong_r_norm: c.vuong_r_norm,
                vuong_p: c.vuong_p,
                vuong_norm_lo: c.interval.0,
                vuong_norm_hi: c.interval.1,
                nested_lr_p: c.nested_lr_p,
                verdict: (!c.verdict.is_empty()).then(|| Cat::from(c.verdict)),
                cluster_verdict: c.cluster_verdict.map(Cat::from),
                rep_llr_favour: c.llr_favour,
                rep_llr_n: c.llr_n,
                rep_p1_mean,
                rep_p1_sd,
                rep_n: rep_n as i64,
                ..blank(m, f.status)
            });
        }
        rows
    }
}

/// A row of model `m` at cut `a` with no fitted values (fewer tail samples than the minimum,
/// or the base of a fitted row).
fn blank_row(
    a: f64,
    rule: CutRule,
    n: usize,
    n_clusters: usize,
    m: Model,
    status: FitStatus,
) -> TailFitsRow {
    let names = m.0.param_names();
    let vs = match m.0.comparison() {
        Comparison::Vuong(p) | Comparison::Nested(p) => p,
    };
    TailFitsRow {
        f_min: a,
        f_min_rule: rule,
        model: Cat::from(m.name()),
        n_tail: n as i64,
        n_replicas: n_clusters as i64,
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
        status,
    }
}

/// A model's comparison with its partner (FITS.md): Vuong's test pooled and by replica
/// clusters with each replica's own sign, or the nested likelihood-ratio test.
struct Compared {
    vuong_r: Option<f64>,
    vuong_r_norm: Option<f64>,
    vuong_p: Option<f64>,
    /// The cluster-bootstrap interval of the normalised statistic.
    interval: (Option<f64>, Option<f64>),
    nested_lr_p: Option<f64>,
    /// The pooled verdict ("" where there is none).
    verdict: &'static str,
    cluster_verdict: Option<&'static str>,
    llr_favour: Option<i64>,
    llr_n: Option<i64>,
}

fn compare(
    f: &Fitted,
    fits: &[Fitted],
    by_cluster: &[Vec<f64>],
    tx: &[f64],
    (vlo, vhi): (Option<f64>, Option<f64>),
) -> Compared {
    let m = f.model;
    let mut c = Compared {
        vuong_r: None,
        vuong_r_norm: None,
        vuong_p: None,
        interval: (vlo, vhi),
        nested_lr_p: None,
        verdict: "",
        cluster_verdict: None,
        llr_favour: None,
        llr_n: None,
    };
    match m.0.comparison() {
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
            c.llr_n = Some(signs.len() as i64);
            c.llr_favour = Some(signs.iter().filter(|&&s| s).count() as i64);
            c.cluster_verdict = match (vlo, vhi) {
                (Some(lo), Some(_)) if lo > 0.0 => Some(m.name()),
                (Some(_), Some(hi)) if hi < 0.0 => Some(partner),
                (Some(_), Some(_)) => Some(INCONCLUSIVE),
                _ => None,
            };
            let (r, z, p) = vuong(f, g, tx);
            (c.vuong_r, c.vuong_r_norm, c.vuong_p) = (finite(r), finite(z), finite(p));
            c.verdict = match (c.vuong_r_norm, c.vuong_p) {
                (Some(_), Some(p)) if p >= 0.05 => INCONCLUSIVE,
                (Some(z), Some(_)) if z > 0.0 => m.name(),
                (Some(_), Some(_)) => partner,
                _ => "",
            };
        }
        Comparison::Nested(small) => {
            let p = nested_lr_p(f, &fits[model_index(small)]);
            c.nested_lr_p = Some(p);
            c.verdict = if p < 0.05 { m.name() } else { small };
        }
    }
    c
}

/// The mean and standard deviation over replicas (those with at least 10 tail samples) of
/// their own fits of the first parameter, and how many there are.
fn replica_spread(m: Model, a: f64, by_cluster: &[Vec<f64>]) -> (Option<f64>, Option<f64>, usize) {
    let reps: Vec<f64> = by_cluster
        .iter()
        .filter(|v| v.len() >= 10)
        .map(|v| fit_model(m, a, v).theta[0])
        .filter(|x| x.is_finite())
        .collect();
    if reps.len() >= 2 {
        let mean = reps.iter().sum::<f64>() / reps.len() as f64;
        let var = reps.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / (reps.len() - 1) as f64;
        (Some(mean), Some(var.sqrt()), reps.len())
    } else {
        (reps.first().copied(), None, reps.len())
    }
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
