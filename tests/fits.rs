//! Tail fits on synthetic samples drawn (seeded) from each model: parameters recovered within
//! their standard errors, exp vs halfnorm told apart at adequate n and "inconclusive" at very
//! small n, cexp's beta near 1 for exponential and near 2 for Gaussian tails, bootstrap p-values
//! sensible, reruns identical.

use rand::SeedableRng;
use rand_pcg::Pcg64Mcg;
use softgrain::aggregate::fit::{FitSpec, Model, fit_model, ks_distance, sample, vuong};

fn rng(s: u64) -> Pcg64Mcg {
    Pcg64Mcg::seed_from_u64(s)
}

#[test]
fn each_model_recovers_its_parameters_within_errors() {
    let a = 0.5;
    let cases: [(Model, [f64; 2]); 4] = [
        (Model::EXP, [1.3, 0.0]),
        (Model::HALFNORM, [1.1, 0.0]),
        (Model::TRUNCNORM, [0.8, 0.6]),
        (Model::CEXP, [1.2, 1.5]),
    ];
    for (m, t) in cases {
        let mut hits = 0;
        let trials = 20;
        for s in 0..trials {
            let xs = sample(m, a, t, 4000, &mut rng(100 + s));
            assert!(xs.iter().all(|x| *x >= a));
            let f = fit_model(m, a, &xs);
            assert_eq!(f.status.name(), "ok", "{m}: {:?}", f);
            let within = (0..m.k()).all(|i| (f.theta[i] - t[i]).abs() <= 2.0 * f.se[i]);
            if within {
                hits += 1;
            }
            for (i, ti) in t.iter().enumerate().take(m.k()) {
                assert!(
                    (f.theta[i] - ti).abs() <= 5.0 * f.se[i],
                    "{m} param {i}: {} vs {ti} (se {})",
                    f.theta[i],
                    f.se[i]
                );
            }
        }
        // 2-sigma coverage of a correct SE is ~95% (joint ~90% for two parameters)
        assert!(
            hits >= 14,
            "{m}: only {hits}/{trials} fits within 2 SE: standard errors too small?"
        );
    }
}

#[test]
fn model_comparison_picks_the_truth_and_admits_small_samples() {
    let a = 0.5;
    for (truth, t, expect_sign) in [
        (Model::EXP, [1.0, 0.0], 1.0),
        (Model::HALFNORM, [1.0, 0.0], -1.0),
    ] {
        let xs = sample(truth, a, t, 3000, &mut rng(7));
        let e = fit_model(Model::EXP, a, &xs);
        let h = fit_model(Model::HALFNORM, a, &xs);
        let (_, z, p) = vuong(&e, &h, &xs);
        assert!(
            z * expect_sign > 0.0 && p < 1e-3,
            "{truth}: z = {z}, p = {p}"
        );
        let c = fit_model(Model::CEXP, a, &xs);
        let beta_true = if truth == Model::EXP { 1.0 } else { 2.0 };
        assert!(
            (c.theta[1] - beta_true).abs() < 3.0 * c.se[1] + 0.05,
            "{truth}: beta = {} +- {}",
            c.theta[1],
            c.se[1]
        );
    }
    // 12 samples cannot tell the two apart
    let mut inconclusive = 0;
    for s in 0..20 {
        let xs = sample(Model::EXP, 0.5, [1.0, 0.0], 12, &mut rng(1000 + s));
        let (_, _, p) = vuong(
            &fit_model(Model::EXP, 0.5, &xs),
            &fit_model(Model::HALFNORM, 0.5, &xs),
            &xs,
        );
        if p >= 0.05 {
            inconclusive += 1;
        }
    }
    assert!(
        inconclusive >= 14,
        "tiny samples reported conclusive too often: {inconclusive}/20 inconclusive"
    );
}

#[test]
fn spec_rows_verdicts_bootstrap_and_reruns() {
    let xs = sample(Model::EXP, 0.0, [1.0, 0.0], 3000, &mut rng(3));
    let cluster: Vec<u32> = (0..xs.len()).map(|i| (i % 10) as u32).collect();
    let spec = FitSpec {
        n_boot: 40,
        n_cluster_boot: 40,
        seed: 5,
        ..Default::default()
    }
    .check()
    .unwrap();
    let rows = spec.fit(&xs, &cluster, 5);
    let again = spec.fit(&xs, &cluster, 5);
    assert_eq!(rows, again, "same seed, same rows");
    assert_eq!(rows.len(), 4 * 5, "4 fixed cuts + ks_min, 4 models each");
    let exp1 = rows
        .iter()
        .find(|r| {
            r.model == "exp"
                && r.f_min_rule == softgrain::io::agg_schema::CutRule::Fixed
                && r.f_min == 1.0
        })
        .unwrap();
    assert_eq!(exp1.verdict.as_ref().map(|v| v.0.as_str()), Some("exp"));
    assert_eq!(exp1.n_replicas, 10);
    // the replica-cluster evidence: the interval of z above 0, and the replicas' own ratios
    assert!(exp1.vuong_norm_lo.unwrap() > 0.0, "{exp1:?}");
    assert_eq!(
        exp1.cluster_verdict.as_ref().map(|v| v.0.as_str()),
        Some("exp")
    );
    assert_eq!(exp1.rep_llr_n, Some(10));
    assert!(exp1.rep_llr_favour.unwrap() >= 8, "{exp1:?}");
    // the nested comparison has no cluster verdict
    let cexp1 = rows
        .iter()
        .find(|r| {
            r.model == "cexp"
                && r.f_min_rule == softgrain::io::agg_schema::CutRule::Fixed
                && r.f_min == 1.0
        })
        .unwrap();
    assert_eq!(
        (cexp1.cluster_verdict.as_ref(), cexp1.rep_llr_n),
        (None, None)
    );
    let (lo, hi) = (exp1.p1_lo.unwrap(), exp1.p1_hi.unwrap());
    assert!(
        lo < 1.0 && hi > 1.0,
        "cluster-bootstrap interval [{lo}, {hi}] must cover lambda = 1"
    );
    assert!(
        exp1.gof_p.unwrap() > 0.01,
        "true model rejected: {:?}",
        exp1.gof_p
    );
    let hn1 = rows
        .iter()
        .find(|r| r.model == "halfnorm" && r.f_min == 1.0)
        .unwrap();
    assert!(
        hn1.gof_p.unwrap() < 0.1,
        "wrong model not rejected: {:?}",
        hn1.gof_p
    );
    assert!(hn1.d_aic.unwrap() > 10.0);
    assert_eq!(exp1.rep_n, 10);
    // too few: a cut above every sample
    let spec = FitSpec {
        cuts: vec![1e9],
        ks_min_cut: false,
        ..Default::default()
    }
    .check()
    .unwrap();
    let rows = spec.fit(&xs, &cluster, 1);
    assert!(
        rows.iter()
            .all(|r| r.status == softgrain::tails::FitStatus::TooFew && r.n_tail == 0)
    );
    // bad specs are rejected with the key
    let e = FitSpec {
        cuts: vec![-1.0],
        ..Default::default()
    }
    .check()
    .unwrap_err();
    assert_eq!(
        e.to_string(),
        "fit 'f_min': cuts must be finite and >= 0, got -1"
    );
}

#[test]
fn ks_distance_is_small_for_the_true_model() {
    let xs = {
        let mut v = sample(Model::HALFNORM, 1.0, [1.0, 0.0], 5000, &mut rng(9));
        v.sort_by(f64::total_cmp);
        v
    };
    let h = fit_model(Model::HALFNORM, 1.0, &xs);
    let e = fit_model(Model::EXP, 1.0, &xs);
    assert!(ks_distance(&h, &xs) < 0.03);
    assert!(ks_distance(&e, &xs) > ks_distance(&h, &xs));
}

/// The sequential parametric-bootstrap p-value is calibrated: on samples of the fitted model
/// itself, P(p <= alpha) stays within binomial noise of alpha (and never far above it), while it
/// costs fewer draws than the fixed count; on samples of another model it rejects.
#[test]
fn sequential_gof_p_values_are_calibrated() {
    let spec = FitSpec::default().check().unwrap();
    let reps = 400;
    let (mut ps, mut used) = (Vec::new(), 0usize);
    for r in 0..reps {
        let mut xs = sample(Model::EXP, 0.5, [2.0, 0.0], 150, &mut rng(1000 + r));
        xs.sort_by(f64::total_cmp);
        let f = fit_model(Model::EXP, 0.5, &xs);
        let (p, n) = spec.gof_p(&f, &xs, r, 0);
        ps.push(p.unwrap());
        used += n;
    }
    let frac = |alpha: f64| ps.iter().filter(|&&p| p <= alpha).count() as f64 / reps as f64;
    // alpha, and a band of about 3 binomial standard deviations for 400 tests
    for (alpha, lo, hi) in [
        (0.05, 0.02, 0.09),
        (0.1, 0.055, 0.15),
        (0.2, 0.14, 0.26),
        (0.5, 0.42, 0.58),
    ] {
        let f = frac(alpha);
        assert!(
            (lo..=hi).contains(&f),
            "P(p <= {alpha}) = {f}, want [{lo}, {hi}]"
        );
    }
    let mean_used = used as f64 / reps as f64;
    assert!(mean_used < 60.0, "mean draws {mean_used} of at most 100");
    // power: half-normal tails are not exponential
    let mut rejected = 0;
    for r in 0..20 {
        let mut xs = sample(Model::HALFNORM, 0.5, [1.0, 0.0], 400, &mut rng(5000 + r));
        xs.sort_by(f64::total_cmp);
        let f = fit_model(Model::EXP, 0.5, &xs);
        if spec.gof_p(&f, &xs, r, 0).0.unwrap() <= 0.05 {
            rejected += 1;
        }
    }
    assert!(
        rejected >= 18,
        "{rejected} of 20 wrong-model samples rejected"
    );
}

/// Every bootstrap draw has its own generator: the rows are the same bits on 1 and on 4 threads.
#[test]
fn fits_do_not_depend_on_the_thread_count() {
    let xs = sample(Model::CEXP, 0.0, [1.0, 1.5], 2000, &mut rng(21));
    let cluster: Vec<u32> = (0..xs.len()).map(|i| (i % 12) as u32).collect();
    let spec = FitSpec {
        n_boot: 30,
        n_cluster_boot: 30,
        ..Default::default()
    }
    .check()
    .unwrap();
    let on = |threads: usize| {
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .unwrap();
        let rows = pool.install(|| spec.fit(&xs, &cluster, 7));
        format!("{rows:?}")
    };
    let one = on(1);
    assert!(one.contains("gof_p: Some"));
    assert_eq!(one, on(4));
    assert_eq!(one, on(3));
}
