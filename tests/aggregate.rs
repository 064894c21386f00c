//! Aggregation on real datasets: aggregating twice gives identical files, aggregating a sharded
//! run gives the same files as the unsharded run, histograms integrate to 1 and CCDFs are
//! monotone, and the tables have the columns users rely on.

use crate::common;
use arrow_array::Array;
use softgrain::aggregate::columns::{f64s, strings};
use softgrain::aggregate::fit::FitSpec;
use softgrain::aggregate::{AggregateOptions, aggregate};
use softgrain::io::read::read_table;
use softgrain::runner::{Progress, RunOptions, run_plan};
use softgrain::sweep::Plan;
use std::path::Path;

/// The sweep of these tests.
fn sweep_text() -> String {
    common::small_sweep(
        r#"name = "agg"
seed = 11
seeds = 3"#,
        "p_l0 = [0.0, 10.0, 20.0, 30.0]\ncompress = 0.02",
        "",
    )
}

fn opts() -> AggregateOptions {
    AggregateOptions {
        fit: FitSpec {
            n_boot: 10,
            n_cluster_boot: 10,
            min_tail: 20,
            ..Default::default()
        },
        p_bins: 2,
        ..Default::default()
    }
}

fn run(out: &Path, shard: Option<(usize, usize)>) {
    let plan = Plan::from_str(&sweep_text(), Path::new("agg.toml")).unwrap();
    let mut o = RunOptions::new(out);
    o.shard = shard;
    o.progress = Progress::Quiet;
    run_plan(&plan, &o).unwrap();
}

fn agg_bytes(dir: &Path) -> Vec<(String, Vec<u8>)> {
    let mut v: Vec<(String, Vec<u8>)> = std::fs::read_dir(dir.join("agg"))
        .unwrap()
        .map(|e| {
            let p = e.unwrap().path();
            (
                p.file_name().unwrap().to_string_lossy().to_string(),
                std::fs::read(&p).unwrap(),
            )
        })
        .collect();
    v.sort();
    v
}

#[test]
fn aggregation_is_reproducible_and_shard_independent() {
    let (a, b) = (
        common::tmp_dir("agg", "full"),
        common::tmp_dir("agg", "sharded"),
    );
    run(&a, None);
    run(&b, Some((0, 2)));
    run(&b, Some((1, 2)));
    let ra = aggregate(&a, &opts()).unwrap();
    assert_eq!(ra.replicas, 6);
    assert!(
        ra.contacts > 100,
        "the test needs contacts: {}",
        ra.contacts
    );
    let first = agg_bytes(&a);
    // agg/ is replaced as a whole: a file of the old one does not survive, no staging is left
    std::fs::write(a.join("agg").join("stale.txt"), b"old").unwrap();
    aggregate(&a, &opts()).unwrap();
    assert_eq!(
        first,
        agg_bytes(&a),
        "aggregating twice must write identical files"
    );
    let leftovers: Vec<_> = std::fs::read_dir(&a)
        .unwrap()
        .filter_map(|e| e.ok())
        .filter(|e| e.file_name().to_string_lossy().starts_with(".sgtmp-"))
        .collect();
    assert!(leftovers.is_empty(), "{leftovers:?}");
    // the same bits on one thread as on several
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(1)
        .build()
        .unwrap();
    pool.install(|| aggregate(&a, &opts())).unwrap();
    assert_eq!(first, agg_bytes(&a), "one thread and many must agree");
    aggregate(&b, &opts()).unwrap();
    let sharded = agg_bytes(&b);
    // every table and the checksums of agg/
    assert_eq!(
        first.len(),
        softgrain::io::agg_schema::AggTable::ALL.len() + 1
    );
    for ((na, ba), (nb, bb)) in first.iter().zip(&sharded) {
        assert_eq!(na, nb);
        assert!(ba == bb, "{na}: sharded and unsharded aggregates differ");
    }
    check_tables(&a);
    // with the flagged moduli included every replica counts
    let mut o = opts();
    o.include_flagged_k = true;
    aggregate(&a, &o).unwrap();
    let p = a.join("agg").join("bulk_modulus.parquet");
    let t = read_table(&p).unwrap();
    assert!(
        f64s(&t, "n_replicas", &p)
            .unwrap()
            .iter()
            .all(|n| *n == 3.0)
    );
    let _ = std::fs::remove_dir_all(a);
    let _ = std::fs::remove_dir_all(b);
}

fn check_tables(dir: &Path) {
    let agg = dir.join("agg");
    // histograms: density integrates to 1 and the CCDF never increases, per group and scale
    let p = agg.join("force_hist.parquet");
    let h = read_table(&p).unwrap();
    let key: Vec<String> = {
        let cols = ["point", "bin_kind", "bin_index", "normalisation", "scale"];
        let parts: Vec<Vec<String>> = cols
            .iter()
            .map(|c| {
                strings(&h, c, &p)
                    .or_else(|_| f64s(&h, c, &p).map(|v| v.iter().map(|x| x.to_string()).collect()))
                    .unwrap()
            })
            .collect();
        (0..h.num_rows())
            .map(|i| {
                parts
                    .iter()
                    .map(|v| v[i].clone())
                    .collect::<Vec<_>>()
                    .join("/")
            })
            .collect()
    };
    let (lo, hi, dens, ccdf) = (
        f64s(&h, "x_lo", &p).unwrap(),
        f64s(&h, "x_hi", &p).unwrap(),
        f64s(&h, "density", &p).unwrap(),
        f64s(&h, "ccdf", &p).unwrap(),
    );
    let mut i = 0;
    let mut groups = 0;
    while i < key.len() {
        let mut j = i;
        let mut integral = 0.0;
        while j < key.len() && key[j] == key[i] {
            integral += dens[j] * (hi[j] - lo[j]);
            if j > i {
                assert!(ccdf[j] <= ccdf[j - 1] + 1e-15, "{}: CCDF increases", key[i]);
            }
            j += 1;
        }
        assert!(
            (integral - 1.0).abs() < 1e-9,
            "{}: histogram integrates to {integral}",
            key[i]
        );
        assert!(
            (ccdf[i] - 1.0).abs() < 1e-12,
            "{}: CCDF starts at {}",
            key[i],
            ccdf[i]
        );
        groups += 1;
        i = j;
    }
    assert!(groups >= 8);
    // tail fits: the four models for every group and cut, with the comparison columns
    let p = agg.join("tail_fits.parquet");
    let t = read_table(&p).unwrap();
    let models = strings(&t, "model", &p).unwrap();
    for m in ["exp", "halfnorm", "truncnorm", "cexp"] {
        assert!(models.iter().any(|x| x == m));
    }
    for c in [
        "f_min",
        "f_min_rule",
        "n_tail",
        "n_replicas",
        "p1",
        "p1_se",
        "p1_lo",
        "p1_hi",
        "loglik",
        "aic",
        "bic",
        "ks_d",
        "gof_p",
        "vs_model",
        "vuong_r",
        "vuong_r_norm",
        "vuong_p",
        "nested_lr_p",
        "verdict",
        "status",
        "normalisation",
        "bin_kind",
    ] {
        assert!(t.column_by_name(c).is_some(), "tail_fits lacks {c}");
    }
    let status = strings(&t, "status", &p).unwrap();
    assert!(status.iter().any(|s| s == "ok"));
    // curves carry the theory beside the data; the bulk modulus its prediction
    let p = agg.join("curves.parquet");
    let c = read_table(&p).unwrap();
    for col in [
        "f_wall_mean",
        "f_wall_se",
        "porosity_mean",
        "z_mean",
        "f_contact_mean_mean",
        "tau_d_exact",
        "tau_d_paper",
        "p_tau_exact",
        "p_tau_paper",
        "f_sq_paper",
        "f_a_paper",
        "n_replicas",
    ] {
        assert!(c.column_by_name(col).is_some(), "curves lacks {col}");
    }
    let n = f64s(&c, "n_replicas", &p).unwrap();
    assert!(n.iter().all(|x| *x == 3.0), "3 seeds per point");
    let p = agg.join("bulk_modulus.parquet");
    let b = read_table(&p).unwrap();
    assert_eq!(b.num_rows(), 2);
    let k = f64s(&b, "k_mean", &p).unwrap();
    let used = f64s(&b, "n_replicas", &p).unwrap();
    let flagged = f64s(&b, "n_flagged", &p).unwrap();
    for i in 0..2 {
        // flagged moduli are left out of the mean, and counted
        assert_eq!(used[i] + flagged[i], 3.0, "{used:?} {flagged:?}");
        assert!(used[i] == 0.0 || (k[i].is_finite() && k[i] > 0.0), "{k:?}");
    }
    assert!(b.column_by_name("k_theory").unwrap().null_count() == 0);
    let p = agg.join("area_dist.parquet");
    let a = read_table(&p).unwrap();
    let sd = f64s(&a, "reduced_area_sd", &p).unwrap();
    assert!(sd.iter().all(|x| x.is_finite() && *x >= 0.0));
}

/// A plan none of whose replicas has data is an error that says so (and writes no agg/); a
/// dataset damaged under a finished agg/ fails without touching it.
#[test]
fn no_data_is_an_error_and_a_failed_aggregate_keeps_the_old_agg() {
    let d = common::tmp_dir("agg", "empty");
    let plan = Plan::from_str(&sweep_text(), Path::new("agg.toml")).unwrap();
    std::fs::create_dir_all(&d).unwrap();
    softgrain::io::dataset::write_plan(&d, &plan, "test").unwrap();
    let e = aggregate(&d, &opts()).unwrap_err().to_string();
    assert!(e.contains("no replica of sweep 'agg' has data"), "{e}");
    assert!(e.contains("6 planned"), "{e}");
    assert!(!d.join("agg").exists());
    // a finished dataset, aggregated; then a byte of its contacts flipped
    run(&d, None);
    aggregate(&d, &opts()).unwrap();
    let before = agg_bytes(&d);
    let dir = d.join("data").join("contacts");
    let f = std::fs::read_dir(&dir)
        .unwrap()
        .map(|e| e.unwrap().path())
        .find(|p| {
            p.file_name()
                .is_some_and(|n| n.to_string_lossy().starts_with("part-"))
        })
        .unwrap();
    let mut bytes = std::fs::read(&f).unwrap();
    let k = bytes.len() / 2;
    bytes[k] ^= 0x5a;
    std::fs::write(&f, &bytes).unwrap();
    assert!(aggregate(&d, &opts()).is_err());
    assert_eq!(
        before,
        agg_bytes(&d),
        "a failed aggregate must leave agg/ as it was"
    );
    let _ = std::fs::remove_dir_all(d);
}

/// `bulk_modulus.g_over_k` is the mean over replicas of each replica's own G/K, over the
/// replicas whose K and G are both averaged, with its count; never a ratio of means over
/// different replicas.
#[test]
fn g_over_k_is_a_per_replica_ratio_over_replicas_with_both_moduli() {
    let sweep = r#"
name = "gk"
seed = 11
seeds = 4
[scene]
n_membranes = 9
n_points = 16
box = 7.5
eps_l0 = 300.0
[protocol]
p_l0 = [0.0, 10.0, 20.0, 30.0]
compress = 0.01
shear = 0.004
[record]
membranes = false
contacts = false
"#;
    let out = common::run_sweep(sweep, "agg", "gk");
    let reps = {
        let files =
            softgrain::io::read::part_files(&out, softgrain::io::DataTable::Replicas).unwrap();
        assert_eq!(files.len(), 1);
        read_table(&files[0]).unwrap()
    };
    let p = out.join("data/replicas");
    let (k, g) = (
        f64s(&reps, "bulk_modulus", &p).unwrap(),
        f64s(&reps, "shear_modulus", &p).unwrap(),
    );
    let (kf, gf) = (
        strings(&reps, "bulk_flag", &p).unwrap(),
        strings(&reps, "shear_flag", &p).unwrap(),
    );
    for include_flagged in [false, true] {
        let mut o = opts();
        o.include_flagged_k = include_flagged;
        aggregate(&out, &o).unwrap();
        let b = out.join("agg/bulk_modulus.parquet");
        let t = read_table(&b).unwrap();
        let (gk, n) = (
            f64s(&t, "g_over_k", &b).unwrap(),
            f64s(&t, "g_over_k_n", &b).unwrap(),
        );
        let ratios: Vec<f64> = (0..k.len())
            .filter(|&i| include_flagged || (kf[i] == "ok" && gf[i] == "ok"))
            .map(|i| g[i] / k[i])
            .collect();
        assert_eq!(
            n[0] as usize,
            ratios.len(),
            "flagged included: {include_flagged}"
        );
        if ratios.is_empty() {
            assert!(gk[0].is_nan(), "null without a replica with both moduli");
        } else {
            let want = ratios.iter().sum::<f64>() / ratios.len() as f64;
            assert!(
                (gk[0] - want).abs() <= 1e-12 * want.abs(),
                "{} vs {want}",
                gk[0]
            );
        }
    }
    assert_eq!(k.len(), 4);
    let _ = std::fs::remove_dir_all(out);
}
