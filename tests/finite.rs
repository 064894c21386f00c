//! Finite relaxation (`protocol.mode = "finite"`): a fixed budget of relaxer steps per
//! pressure, recorded with stop `budget`. With a budget no relaxation reaches it is the
//! quasi-static protocol bit for bit; with a small one every relaxation ends at it; the keys
//! are checked together; `aggregate` keeps such records, leaves out (and counts) records that
//! ran out of `relax.max_steps` unless told otherwise, and reports residuals and onsets that
//! agree with the steps and replicas tables.

use crate::common;

use softgrain::aggregate::columns::{f64s, strings};
use softgrain::aggregate::fit::FitSpec;
use softgrain::aggregate::{AggregateOptions, aggregate};
use softgrain::io::DataTable;
use softgrain::io::dataset::Dataset;
use softgrain::io::read::read_table;
use softgrain::io::schema::{Contacts, Replicas, Steps, Table};
use softgrain::io::store::Verify;
use softgrain::params::Mode;
use softgrain::protocol::{ProtocolParams, Stage, StepRecord, run_replica};
use softgrain::relax::{Method, RelaxParams, StopReason};
use softgrain::sweep::Plan;
use softgrain::{Friction, SceneParams};
use std::path::Path;

fn scene(friction: Friction) -> SceneParams {
    SceneParams {
        n_membranes: 9,
        n_points: 16,
        box_size: 7.5,
        eps_l0: 300.0,
        friction,
        seed: 5,
        ..Default::default()
    }
}

fn protocol(mode: Mode, budget: Option<u64>) -> ProtocolParams {
    ProtocolParams {
        schedule: vec![0.0, 5.0, 10.0, 15.0, 20.0].into(),
        mode,
        budget,
        compress: Some(0.02),
        ..Default::default()
    }
}

fn records(
    s: &SceneParams,
    p: &ProtocolParams,
    rp: &RelaxParams,
) -> (Vec<StepRecord>, softgrain::protocol::ReplicaSummary) {
    let mut recs = Vec::new();
    let sum = run_replica(s, p, rp, |r, _| recs.push(r.clone())).unwrap();
    (recs, sum)
}

#[test]
fn an_ample_budget_is_the_quasistatic_protocol_bit_for_bit() {
    for friction in [Friction::High, Friction::Zero] {
        for method in [Method::Fire, Method::Damped] {
            let rp = RelaxParams {
                method,
                ..Default::default()
            };
            let s = scene(friction);
            let (q, qs) = records(&s, &protocol(Mode::Quasistatic, None), &rp);
            let (f, fs) = records(&s, &protocol(Mode::Finite, Some(rp.max_steps)), &rp);
            assert_eq!(qs.stop, StopReason::Converged, "{friction:?} {method:?}");
            assert_eq!(fs.stop, StopReason::Budget);
            assert_eq!(q, f, "{friction:?} {method:?}: records differ");
            assert_eq!(qs.bulk_modulus, fs.bulk_modulus);
        }
    }
}

#[test]
fn a_small_budget_ends_every_relaxation_and_is_not_a_failure() {
    let rp = RelaxParams {
        method: Method::Damped,
        ..Default::default()
    };
    for friction in [Friction::High, Friction::Zero] {
        let s = scene(friction);
        let p = protocol(Mode::Finite, Some(200));
        let (recs, sum) = records(&s, &p, &rp);
        assert_eq!(sum.stop, StopReason::Budget);
        assert_eq!(sum.n_unconverged, 0);
        let inflate: Vec<&StepRecord> = recs.iter().filter(|r| r.stage == Stage::Inflate).collect();
        assert_eq!(inflate.len(), p.schedule.len());
        let mut ended = 0;
        for r in &inflate {
            assert!(r.relax_steps <= 200, "{} steps", r.relax_steps);
            match r.stop {
                StopReason::Budget => {
                    ended += 1;
                    assert_eq!(r.relax_steps, 200);
                    // not in balance: above the tolerance the quasi-static protocol asks for
                    assert!(r.obs.residual >= rp.tol * r.p_l0.max(1e-3 * s.eps_l0));
                }
                StopReason::Converged => {}
                ref other => panic!("inflation record stopped as {other}"),
            }
        }
        assert!(ended >= 3, "{ended} relaxations ended at the budget");
        // the compression is measured on a packing relaxed at the last pressure
        let compress: Vec<&StepRecord> =
            recs.iter().filter(|r| r.stage == Stage::Compress).collect();
        assert_eq!(compress.len(), 4);
        assert!(compress.iter().all(|r| r.stop == StopReason::Converged));
        // and it is deterministic
        let (again, _) = records(&s, &p, &rp);
        assert_eq!(recs, again);
    }
}

#[test]
fn the_budget_goes_with_mode_finite_only() {
    let text = |protocol: &str| {
        format!("[scene]\nn_membranes = 4\nbox = 6\n[protocol]\np_l0 = [0, 1]\n{protocol}\n")
    };
    let e = softgrain::Scenario::from_str(&text("mode = \"finite\""), Path::new("s.toml"))
        .unwrap_err()
        .to_string();
    assert!(e.contains("protocol.budget") && e.contains("finite"), "{e}");
    let e = softgrain::Scenario::from_str(&text("budget = 100"), Path::new("s.toml"))
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("protocol.budget") && e.contains("quasistatic"),
        "{e}"
    );
    let e =
        softgrain::Scenario::from_str(&text("mode = \"finite\"\nbudget = 0"), Path::new("s.toml"))
            .unwrap_err()
            .to_string();
    assert!(e.contains("protocol.budget") && e.contains("[1, "), "{e}");
    let ok = softgrain::Scenario::from_str(
        &text("mode = \"finite\"\nbudget = 100"),
        Path::new("s.toml"),
    )
    .unwrap();
    assert_eq!(ok.protocol.budget, Some(100));
    // in a sweep: a zip group pairs modes and budgets, "none" for the modes without one
    let sweep = |zip: &str| {
        format!(
            "name = \"b\"\n[scene]\nn_membranes = 4\nbox = 6\n[protocol]\np_l0 = [0, 1]\n[[zip]]\n{zip}\n"
        )
    };
    let plan = Plan::from_str(
        &sweep("mode = [\"quasistatic\", \"finite\"]\nbudget = [\"none\", 300]"),
        Path::new("b.toml"),
    )
    .unwrap();
    let b: Vec<Option<u64>> = plan.replicas.iter().map(|j| j.protocol.budget).collect();
    assert_eq!(b, vec![None, Some(300)]);
    // "none" is the absent value of every optional key
    let plan = Plan::from_str(
        &sweep("mode = [\"quasistatic\", \"quasistatic\"]\ncompress = [\"none\", 0.01]"),
        Path::new("b.toml"),
    )
    .unwrap();
    let c: Vec<Option<f64>> = plan.replicas.iter().map(|j| j.protocol.compress).collect();
    assert_eq!(c, vec![None, Some(0.01)]);
    // a budget without mode finite is named with its position in the file
    let e = Plan::from_str(
        &sweep("mode = [\"quasistatic\", \"ramped\"]\nbudget = [300, \"none\"]"),
        Path::new("b.toml"),
    )
    .unwrap_err()
    .to_string();
    assert!(
        e.contains("b.toml:") && e.contains("protocol.budget"),
        "{e}"
    );
    let e = Plan::from_str(
        &sweep("mode = [\"finite\"]\nbudget = [\"many\"]"),
        Path::new("b.toml"),
    )
    .unwrap_err()
    .to_string();
    assert!(
        e.contains("protocol.budget") && e.contains("integer"),
        "{e}"
    );
    // onset fractions: increasing, in (0, 1)
    for (bad, says) in [
        ("[0.5, 0.1]", "increasing"),
        ("[0.0]", "(0, 1)"),
        ("[]", "1 to 16"),
    ] {
        let e = Plan::from_str(
            &format!(
                "{}[record]\nonset = {bad}\n",
                sweep("mode = [\"quasistatic\"]")
            ),
            Path::new("b.toml"),
        )
        .unwrap_err()
        .to_string();
        assert!(e.contains("record.onset") && e.contains(says), "{bad}: {e}");
    }
}

/// Three grid points per friction: quasi-static with an accidental `relax.max_steps` too small
/// to converge, finite relaxation with the same number of steps as its budget, and quasi-static
/// relaxed.
/// The sweep of these tests.
fn sweep_text() -> String {
    common::small_sweep(
        r#"name = "finite"
seed = 3
seeds = 2"#,
        "p_l0 = [0.0, 5.0, 10.0, 15.0, 20.0, 25.0]",
        r#"[relax]
method = "damped"
[[zip]]
mode = ["quasistatic", "finite", "quasistatic"]
budget = ["none", 150, "none"]
max_steps = [150, 1000000, 1000000]
[record]
onset = [0.05, 0.5]"#,
    )
}

fn opts(include_unconverged: bool) -> AggregateOptions {
    AggregateOptions {
        fit: FitSpec {
            n_boot: 10,
            n_cluster_boot: 10,
            min_tail: 10,
            ..Default::default()
        },
        p_bins: 2,
        include_unconverged,
        ..Default::default()
    }
}

#[test]
fn aggregate_keeps_budget_records_counts_max_steps_and_reports_residuals_and_onsets() {
    let dir = common::run_sweep(&sweep_text(), "finite", "agg");
    let plan = Plan::from_str(&sweep_text(), Path::new("finite.toml")).unwrap();
    // what the steps and replicas tables say, per replica
    let ds = Dataset::open(&dir, Verify::Quick).unwrap();
    let mut max_steps_records = 0u64;
    // (point, P*l0 bits) -> residuals of its usable records, with and without max_steps ones
    let mut res: std::collections::BTreeMap<(usize, u64), (Vec<f64>, Vec<f64>)> =
        Default::default();
    // (point, P*l0 bits) -> weak-force fractions of the usable records
    let mut weak: std::collections::BTreeMap<(usize, u64), Vec<f64>> = Default::default();
    // (point, fraction bits) -> onset Z of each replica
    let mut onset_z: std::collections::BTreeMap<(usize, u64), Vec<f64>> = Default::default();
    for job in &plan.replicas {
        let st: Steps = ds.read(job, DataTable::Steps).unwrap().unwrap();
        let mut curve = Vec::new();
        for i in 0..st.len() {
            if st.stage[i] != softgrain::Stage::Inflate {
                continue;
            }
            curve.push((st.p_l0[i], st.f_wall[i], st.z[i]));
            let e = res.entry((job.point, st.p_l0[i].to_bits())).or_default();
            match st.stop[i].as_str() {
                "max_steps" => {
                    assert_eq!(job.protocol.mode, Mode::Quasistatic);
                    max_steps_records += 1;
                    e.1.push(st.residual[i]);
                }
                "budget" => {
                    assert_eq!(job.protocol.mode, Mode::Finite);
                    assert_eq!(st.relax_steps[i], 150);
                    e.0.push(st.residual[i]);
                    e.1.push(st.residual[i]);
                }
                "converged" => {
                    e.0.push(st.residual[i]);
                    e.1.push(st.residual[i]);
                }
                other => panic!("stop {other}"),
            }
        }
        // the weak-force fraction of each usable record: contacts below the record's mean force
        // (zero-force contacts, below the tolerance, left out)
        let ct: Contacts = ds.read(job, DataTable::Contacts).unwrap().unwrap();
        for i in 0..st.len() {
            if st.stage[i] != softgrain::Stage::Inflate || st.stop[i] == "max_steps" {
                continue;
            }
            let zero = job.relax.tol * st.p_l0[i].max(1e-3 * job.scene.eps_l0);
            let f: Vec<f64> = (0..ct.len())
                .filter(|&k| ct.step[k] == st.step[i] && ct.f[k] > zero)
                .map(|k| ct.f[k])
                .collect();
            if !f.is_empty() {
                let mean = f.iter().sum::<f64>() / f.len() as f64;
                let w = f.iter().filter(|x| **x < mean).count() as f64 / f.len() as f64;
                weak.entry((job.point, st.p_l0[i].to_bits()))
                    .or_default()
                    .push(w);
            }
        }
        let r: Replicas = ds.read(job, DataTable::Replicas).unwrap().unwrap();
        assert_eq!(r.onset_fraction[0], vec![Some(0.05), Some(0.5)]);
        let f_end = curve.last().unwrap().1;
        for (k, frac) in [0.05, 0.5].into_iter().enumerate() {
            let (p, z) = (r.onset_p_l0[0][k].unwrap(), r.onset_z[0][k].unwrap());
            // the onset lies between the two records that bracket the first crossing
            let c = curve.iter().position(|x| x.1 >= frac * f_end).unwrap();
            let b = c.saturating_sub(1);
            assert!(
                curve[b].0 <= p && p <= curve[c].0,
                "P*l0 {p} outside record {b}..{c}"
            );
            let (z0, z1) = (curve[b].2.min(curve[c].2), curve[b].2.max(curve[c].2));
            assert!(z0 <= z && z <= z1, "Z {z} outside [{z0}, {z1}]");
            onset_z
                .entry((job.point, f64::to_bits(frac)))
                .or_default()
                .push(z);
        }
    }
    assert!(
        max_steps_records >= 4,
        "{max_steps_records} records ran out of max_steps"
    );
    for include in [false, true] {
        let rep = aggregate(&dir, &opts(include)).unwrap();
        assert_eq!(rep.unconverged_records, max_steps_records);
        let p = dir.join("agg").join("curves.parquet");
        let c = read_table(&p).unwrap();
        let (pt, pl0) = (
            f64s(&c, "point", &p).unwrap(),
            f64s(&c, "p_l0", &p).unwrap(),
        );
        let (n, nu) = (
            f64s(&c, "n_replicas", &p).unwrap(),
            f64s(&c, "n_unconverged", &p).unwrap(),
        );
        let (rm, rx) = (
            f64s(&c, "residual_mean", &p).unwrap(),
            f64s(&c, "residual_max", &p).unwrap(),
        );
        let wm = f64s(&c, "weak_fraction_mean", &p).unwrap();
        let mut rows = 0;
        for i in 0..c.num_rows() {
            if !include {
                match weak.get(&(pt[i] as usize, pl0[i].to_bits())) {
                    Some(w) => {
                        let m = w.iter().sum::<f64>() / w.len() as f64;
                        assert!((wm[i] - m).abs() < 1e-12, "weak fraction {} vs {m}", wm[i]);
                        assert!((0.0..1.0).contains(&m), "{m}");
                    }
                    None => assert!(wm[i].is_nan(), "no contacts, weak fraction {}", wm[i]),
                }
            }
            let (used, all) = &res[&(pt[i] as usize, pl0[i].to_bits())];
            let v = if include { all } else { used };
            rows += 1;
            assert_eq!(n[i] as usize, v.len());
            assert_eq!(nu[i] as usize, all.len() - used.len());
            let mean = v.iter().sum::<f64>() / v.len() as f64;
            let max = v.iter().cloned().fold(0.0, f64::max);
            assert!(
                (rm[i] - mean).abs() <= 1e-12 * mean.abs().max(1e-300),
                "{} vs {mean}",
                rm[i]
            );
            assert_eq!(rx[i], max);
        }
        // every (point, P*l0) with a usable record has a row, and no other
        let expect = res
            .values()
            .filter(|(u, a)| !(if include { a } else { u }).is_empty())
            .count();
        assert_eq!(rows, expect, "include_unconverged = {include}");
        // the finite points have every pressure (their records are data)
        let modes = strings(&c, "mode", &p).unwrap();
        assert_eq!(modes.iter().filter(|m| *m == "finite").count(), 2 * 6);
        // force groups carry residuals: the largest is at least the mean, the relative one is
        // the absolute over max(P*l0, 1e-3 E)
        let p = dir.join("agg").join("tail_fits.parquet");
        let f = read_table(&p).unwrap();
        let (gm, gx, gr) = (
            f64s(&f, "residual_mean", &p).unwrap(),
            f64s(&f, "residual_max", &p).unwrap(),
            f64s(&f, "residual_rel_max", &p).unwrap(),
        );
        assert!(f.num_rows() > 0);
        for i in 0..f.num_rows() {
            assert!(gm[i] > 0.0 && gx[i] >= gm[i] && gr[i] > 0.0, "row {i}");
            assert!(gr[i] >= gx[i] / 25.0 - 1e-12 && gr[i] <= gx[i] / 0.3 + 1e-12);
        }
        // onsets: the mean over replicas of the replicas table
        let p = dir.join("agg").join("onset.parquet");
        let t = read_table(&p).unwrap();
        let (opt, ofr, oz, on) = (
            f64s(&t, "point", &p).unwrap(),
            f64s(&t, "fraction", &p).unwrap(),
            f64s(&t, "z_mean", &p).unwrap(),
            f64s(&t, "n_replicas", &p).unwrap(),
        );
        assert_eq!(t.num_rows(), 6 * 2);
        for i in 0..t.num_rows() {
            let v = &onset_z[&(opt[i] as usize, ofr[i].to_bits())];
            assert_eq!(on[i] as usize, v.len());
            let m = v.iter().sum::<f64>() / v.len() as f64;
            assert!((oz[i] - m).abs() < 1e-12, "{} vs {m}", oz[i]);
        }
    }
    // other fractions from the same files, without a rerun
    let mut o = opts(false);
    o.onset = Some(vec![0.2]);
    aggregate(&dir, &o).unwrap();
    let p = dir.join("agg").join("onset.parquet");
    let t = read_table(&p).unwrap();
    assert_eq!(t.num_rows(), 6);
    assert!(f64s(&t, "fraction", &p).unwrap().iter().all(|f| *f == 0.2));
    o.onset = Some(vec![0.2, 0.1]);
    let e = aggregate(&dir, &o).unwrap_err().to_string();
    assert!(e.contains("onset") && e.contains("increasing"), "{e}");
    // a dataset whose _schema.json predates a table gets the aggregate tables described
    let sp = dir.join("_schema.json");
    let mut doc: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&sp).unwrap()).unwrap();
    let entry = doc["tables"]["agg/onset"].clone();
    assert!(entry["columns"].as_array().unwrap().len() > 5);
    doc["tables"].as_object_mut().unwrap().remove("agg/onset");
    std::fs::write(&sp, serde_json::to_string(&doc).unwrap()).unwrap();
    aggregate(&dir, &opts(false)).unwrap();
    let doc: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&sp).unwrap()).unwrap();
    assert_eq!(doc["tables"]["agg/onset"], entry);
    // the onset figure: against the budget, with the quasi-static limit
    let files = softgrain::plot::charts::plot_dataset(
        &dir,
        &softgrain::plot::charts::PlotOptions::default(),
    )
    .unwrap();
    let svg = files
        .iter()
        .find(|f| f.file_name().is_some_and(|n| n == "onset.svg"))
        .expect("an onset figure");
    // the figure's texts, the lines of a wrapped legend entry joined by spaces
    let svg_text = std::fs::read_to_string(svg).unwrap();
    let doc = roxmltree::Document::parse(&svg_text).unwrap();
    let text = doc
        .descendants()
        .filter(|n| n.has_tag_name("text"))
        .filter_map(|n| n.text())
        .map(str::trim)
        .collect::<Vec<_>>()
        .join(" ");
    for label in [
        "budget (steps per pressure)",
        "quasi-static limit",
        "5% of the final F_w",
    ] {
        assert!(text.contains(label), "{label} missing in {text}");
    }
    let _ = std::fs::remove_dir_all(dir);
}
