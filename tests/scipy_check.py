#!/usr/bin/env python3
"""softgrain's tail fits against scipy.stats on fixed samples.

Usage: python3 tests/scipy_check.py path/to/softgrain

Draws fixed (seeded) samples, writes them to Parquet, runs `softgrain fit` on each column at the
cut a = 0.5 (no bootstrap), and checks against scipy:
* exp tail (scipy.stats.expon with loc = a: the truncated exponential above a cut), halfnorm
  tail (scipy.stats.halfnorm conditioned on x >= a) and truncnorm (scipy.stats.truncnorm): MLE
  parameters and log-likelihoods agree to 1e-6 relative (scipy maximised independently);
* cexp: softgrain's log-likelihood equals the density exp(-(x/f0)^b) / Z with
  Z = (f0/b) Gamma(1/b) Q(1/b, (a/f0)^b) evaluated with scipy.special, to 1e-9;
* Vuong exp vs halfnorm: R, R/(sigma sqrt n) and p equal the formula evaluated in numpy.
"""
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
from scipy import optimize, special, stats

A = 0.5


def fail(msg):
    print(f"scipy_check: FAIL: {msg}", file=sys.stderr)
    sys.exit(1)


def close(x, y, rel, what):
    if not (abs(x - y) <= rel * max(abs(x), abs(y), 1e-300)):
        fail(f"{what}: softgrain {x!r} vs reference {y!r} (rel {abs(x - y) / max(abs(x), abs(y)):.2e} > {rel})")


def run_fit(bin_, path, col, out):
    cmd = [bin_, "fit", str(path), "--column", col, "--f-min", str(A), "--no-ks-cut", "--n-boot", "0",
           "--n-cluster-boot", "0", "--min-tail", "20", "--out", str(out)]
    r = subprocess.run(cmd, capture_output=True, text=True)
    if r.returncode != 0:
        fail(f"{' '.join(cmd)}: {r.stderr}")
    t = pq.read_table(out).to_pandas()
    return {m: t[t["model"] == m].iloc[0] for m in ["exp", "halfnorm", "truncnorm", "cexp"]}


def main(bin_):
    rng = np.random.default_rng(20261212)
    n = 3000
    x_exp = A + rng.exponential(1 / 1.3, n)
    hn = np.abs(rng.normal(0, 1.1, 4 * n))
    x_hn = hn[hn >= A][:n]
    tn = rng.normal(0.8, 0.6, 8 * n)
    x_tn = tn[tn >= A][:n]
    d = Path(tempfile.mkdtemp())
    src = d / "samples.parquet"
    pq.write_table(pa.table({"x_exp": x_exp, "x_hn": x_hn, "x_tn": x_tn}), src)

    for col, x in [("x_exp", x_exp), ("x_hn", x_hn), ("x_tn", x_tn)]:
        rows = run_fit(bin_, src, col, d / f"fit_{col}.parquet")
        t = x[x >= A]
        # exp: closed form and scipy's loglik
        lam = 1.0 / np.mean(t - A)
        close(rows["exp"]["p1"], lam, 1e-12, f"{col} exp lambda")
        close(rows["exp"]["loglik"], stats.expon.logpdf(t, loc=A, scale=1 / lam).sum(), 1e-10, f"{col} exp loglik")
        # halfnorm tail: scipy halfnorm conditioned on x >= a, maximised with scipy
        hn_ll = lambda s: (stats.halfnorm.logpdf(t, scale=s) - stats.halfnorm.logsf(A, scale=s)).sum()
        res = optimize.minimize_scalar(lambda ls: -hn_ll(np.exp(ls)), bracket=(-2, 2), tol=1e-14)
        s_ref = np.exp(res.x)
        close(rows["halfnorm"]["p1"], s_ref, 1e-6, f"{col} halfnorm sigma")
        close(rows["halfnorm"]["loglik"], hn_ll(s_ref), 1e-6, f"{col} halfnorm loglik")
        close(rows["halfnorm"]["loglik"], hn_ll(rows["halfnorm"]["p1"]), 1e-10, f"{col} halfnorm density")
        # truncnorm: scipy truncnorm with a = (A - mu) / sigma, maximised with scipy
        tn_ll = lambda p: stats.truncnorm.logpdf(t, (A - p[0]) / np.exp(p[1]), np.inf, loc=p[0], scale=np.exp(p[1])).sum()
        x0 = [rows["truncnorm"]["p1"] * 0.9 + 0.05, np.log(rows["truncnorm"]["p2"]) + 0.05]
        res = optimize.minimize(lambda p: -tn_ll(p), x0, method="Nelder-Mead",
                                options={"xatol": 1e-12, "fatol": 1e-13, "maxiter": 20000, "maxfev": 40000})
        if rows["truncnorm"]["status"] == "ok":
            close(rows["truncnorm"]["p1"], res.x[0], 1e-6, f"{col} truncnorm mu")
            close(rows["truncnorm"]["p2"], np.exp(res.x[1]), 1e-6, f"{col} truncnorm sigma")
            close(rows["truncnorm"]["loglik"], -res.fun, 1e-6, f"{col} truncnorm loglik")
        close(rows["truncnorm"]["loglik"], tn_ll([rows["truncnorm"]["p1"], np.log(rows["truncnorm"]["p2"])]), 1e-10, f"{col} truncnorm density")
        # cexp: the density with scipy.special
        f0, b = rows["cexp"]["p1"], rows["cexp"]["p2"]
        s = 1 / b
        lnz = np.log(f0 / b) + special.gammaln(s) + np.log(special.gammaincc(s, (A / f0) ** b))
        close(rows["cexp"]["loglik"], (-(t / f0) ** b - lnz).sum(), 1e-9, f"{col} cexp loglik")
        # Vuong exp vs halfnorm with numpy
        de = stats.expon.logpdf(t, loc=A, scale=1 / rows["exp"]["p1"])
        dh = stats.halfnorm.logpdf(t, scale=rows["halfnorm"]["p1"]) - stats.halfnorm.logsf(A, scale=rows["halfnorm"]["p1"])
        dd = de - dh
        R = dd.sum()
        sig = np.sqrt(np.mean((dd - dd.mean()) ** 2))
        close(rows["exp"]["vuong_r"], R, 1e-8, f"{col} vuong R")
        close(rows["exp"]["vuong_r_norm"], R / (sig * np.sqrt(len(t))), 1e-8, f"{col} vuong R/(sigma sqrt n)")
        close(rows["exp"]["vuong_p"], special.erfc(abs(R) / np.sqrt(2 * len(t) * sig ** 2)), 1e-6, f"{col} vuong p")
        print(f"scipy_check: {col}: exp lambda {lam:.6f}, halfnorm sigma {s_ref:.6f}, truncnorm ({rows['truncnorm']['p1']:.5f}, {rows['truncnorm']['p2']:.5f}), cexp beta {b:.4f}, vuong z {R / (sig * np.sqrt(len(t))):+.3f}: agree")
    print("scipy_check: OK")


if __name__ == "__main__":
    main(sys.argv[1] if len(sys.argv) > 1 else "target/release/softgrain")
