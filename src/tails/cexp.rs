use super::*;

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
