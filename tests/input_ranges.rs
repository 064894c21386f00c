//! No accepted input panics: scenarios drawn over every key's documented range (from the key
//! registry itself, so a new key is covered when it is added) either fail validation with a
//! message naming a key, or place, compute forces and run a short replica to a stop reason with
//! finite records. Values are log-uniform over each range, with its ends drawn often.

use softgrain::model::placement::place;
use softgrain::params::registry::{self, Kind, Value};
use softgrain::protocol::run_replica;
use softgrain::{ForceField, ForceParams, Real, Scenario};

/// A value of `kind` from the uniform numbers `u` (three per key).
fn draw(kind: Kind, u: [f64; 3]) -> Value {
    let log_between = |lo: f64, hi: f64, t: f64| (lo.ln() + t * (hi.ln() - lo.ln())).exp();
    let real = |lo: f64, hi: f64, open: bool| {
        // the ends of the range a tenth of the time each, else log-uniform inside it
        let bottom = if open {
            lo.max(1e-300) * 1.000001 + 1e-300
        } else {
            lo
        };
        if u[0] < 0.1 {
            bottom
        } else if u[0] < 0.2 {
            hi
        } else {
            log_between(bottom.max(hi * 1e-12).max(1e-300), hi, u[1])
        }
    };
    let int = |lo: i64, hi: i64| {
        if u[0] < 0.1 {
            lo
        } else if u[0] < 0.2 {
            hi
        } else {
            let x = log_between(lo.max(1) as f64, hi as f64, u[1]).round() as i64;
            x.clamp(lo, hi)
        }
    };
    match kind {
        Kind::Int { lo, hi } => Value::Int(int(lo, hi)),
        Kind::OptInt { lo, hi } => Value::OptInt((u[2] < 0.7).then(|| int(lo, hi))),
        Kind::Real { lo, hi, open } => Value::Real(real(lo, hi, open)),
        Kind::OptReal { lo, hi, open } => Value::OptReal((u[2] < 0.5).then(|| real(lo, hi, open))),
        Kind::Choice(names) => {
            Value::Choice(names[((u[1] * names.len() as f64) as usize).min(names.len() - 1)])
        }
        Kind::Bool => Value::Bool(u[1] < 0.5),
        Kind::Schedule => {
            let top = if u[0] < 0.1 {
                1e9
            } else {
                log_between(1e-6, 1e9, u[1])
            };
            let n = 1 + (u[2] * 3.0) as usize;
            let v: Vec<Real> = (0..n).map(|k| top * k as Real / n.max(2) as Real).collect();
            Value::Schedule(v.into())
        }
        Kind::Fractions => Value::Schedule(vec![0.5 * u[1].max(1e-3), 0.5 + 0.4 * u[2]].into()),
    }
}

/// A scenario with every key drawn; the scene kept small enough to run (the large ends of
/// n_membranes and n_points are validation-only).
fn scenario(u: &[f64]) -> Scenario {
    let mut s = Scenario::default();
    for (i, k) in registry::all().enumerate() {
        let v = draw(k.kind(), [u[3 * i], u[3 * i + 1], u[3 * i + 2]]);
        k.set(&mut s, v);
    }
    // the keys of friction mixed go with it in nine draws of ten (the tenth tests the
    // rejection of a stray or missing one)
    if u[0] < 0.9 {
        use softgrain::params::MixedRule;
        let sc = &mut s.scene;
        if sc.friction == softgrain::Friction::Mixed {
            sc.high_fraction.get_or_insert(u[1]);
        } else {
            sc.high_fraction = None;
            sc.mixed_rule = MixedRule::Both;
        }
        // and the budget with mode finite
        let p = &mut s.protocol;
        if p.mode == softgrain::params::Mode::Finite {
            p.budget.get_or_insert(1 + (u[2] * 1e4) as u64);
        } else {
            p.budget = None;
        }
    }
    s
}

fn finite_records(recs: &[serde_json::Value]) {
    for j in recs {
        for (k, v) in j.as_object().unwrap() {
            if let Some(x) = v.as_f64() {
                assert!(x.is_finite(), "record key {k} = {x}");
            }
        }
    }
}

/// What became of one drawn scenario.
#[derive(Debug, Default)]
struct Tally {
    rejected: std::collections::BTreeMap<&'static str, usize>,
    unplaceable: usize,
    placed_only: usize,
    ran: usize,
    stopped_with_error: usize,
}

fn one_case(u: &[f64], small: f64, t: &mut Tally) {
    let mut s = scenario(&u[..u.len() - 1]);
    // most cases: a scene small enough to relax here, in a box from crowded to dilute (the
    // rest test validation and placement at the drawn sizes)
    if small < 0.8 {
        s.scene.n_membranes = 1 + s.scene.n_membranes % 8;
        s.scene.n_points = 3 + s.scene.n_points % 30;
        let crowd = 10f64.powf(0.2 + 2.0 * u[u.len() - 1]);
        s.scene.box_size = (s.scene.r0 * (s.scene.n_membranes as Real).sqrt() * crowd).min(1e9);
    }
    if let Err(e) = s.validate() {
        assert!(e.key.contains('.') && !e.message.is_empty(), "{e}");
        *t.rejected.entry(e.key).or_default() += 1;
        return;
    }
    if s.scene.n_total() > 50_000 {
        t.placed_only += 1;
        return;
    }
    let Ok(pack) = place(&s.scene) else {
        t.unplaceable += 1;
        return;
    };
    for p in &pack.pos {
        assert!(p.x.is_finite() && p.y.is_finite());
        assert!(p.x >= 0.0 && p.x <= s.scene.box_size && p.y >= 0.0 && p.y <= s.scene.box_size);
    }
    let mut ff = ForceField::new(
        ForceParams::new(&s.scene, s.protocol.schedule[0]),
        s.relax.skin,
    );
    let mut f = vec![softgrain::Vec2::default(); pack.pos.len()];
    ff.compute(&pack.pos, &mut f);
    // a bounded run: few steps per relaxation, short ramps only
    s.relax.max_steps = s.relax.max_steps.min(2000);
    s.protocol.budget = s.protocol.budget.map(|b| b.min(2000));
    let dt = softgrain::relax::md_step(s.relax.dt_frac, s.scene.mass, s.scene.k_max());
    let sch = &s.protocol.schedule;
    if s.scene.n_total() > 600
        || (s.protocol.mode == softgrain::params::Mode::Ramped
            && (sch[sch.len() - 1] - sch[0]) / (s.protocol.rate * dt) > 2e4)
    {
        t.placed_only += 1;
        return;
    }
    let mut recs = Vec::new();
    let r = run_replica(&s.scene, &s.protocol, &s.relax, |rec, _| {
        recs.push(softgrain::io::tables::record_json(rec));
    });
    match r {
        Ok(summary) => {
            assert_eq!(summary.n_records as usize, recs.len());
            finite_records(&recs);
            t.ran += 1;
        }
        Err(e) => {
            assert!(!e.to_string().is_empty());
            t.stopped_with_error += 1;
        }
    }
}

#[test]
fn every_accepted_scenario_runs_or_stops_with_a_reason() {
    use rand::{RngExt, SeedableRng};
    let mut rng = rand_pcg::Pcg64::seed_from_u64(14);
    let n_u = 3 * registry::all().count() + 1;
    let mut t = Tally::default();
    for case in 0..1000 {
        let u: Vec<f64> = (0..n_u).map(|_| rng.random::<f64>()).collect();
        let small = rng.random::<f64>();
        let r = std::panic::catch_unwind(|| {
            let mut t = Tally::default();
            one_case(&u, small, &mut t);
            t
        });
        match r {
            Ok(c) => {
                for (k, n) in c.rejected {
                    *t.rejected.entry(k).or_default() += n;
                }
                t.unplaceable += c.unplaceable;
                t.placed_only += c.placed_only;
                t.ran += c.ran;
                t.stopped_with_error += c.stopped_with_error;
            }
            Err(_) => panic!("case {case} panicked: {:?}", scenario(&u[..n_u - 1])),
        }
    }
    eprintln!("{t:?}");
    // the draw reaches the engine often enough to mean something
    assert!(t.ran >= 300, "{t:?}");
}

/// Inputs that once crashed or exhausted memory, each now a clear error or a quick run.
#[test]
fn extreme_inputs_are_errors_or_cheap() {
    use softgrain::sweep::Plan;
    use std::path::Path;
    let scene = |extra: &str| {
        let text = format!("[scene]\n{extra}\n[protocol]\np_l0 = [0, 1]\n");
        Scenario::from_str(&text, Path::new("s.toml"))
    };
    // one membrane in a huge box: placement memory does not grow with the box
    let s = scene("n_membranes = 1\nbox = 1e5").unwrap();
    let pack = place(&s.scene).unwrap();
    assert_eq!(pack.pos.len(), s.scene.n_total());
    // positions too far out for f64 to resolve the springs
    let e = scene("r0 = 1e-300\nbox = 6").unwrap_err().to_string();
    assert!(e.contains("scene.box") && e.contains("box / r0"), "{e}");
    let e = scene("n_membranes = 1000000\nn_points = 65536")
        .unwrap_err()
        .to_string();
    assert!(e.contains("scene.n_points") && e.contains("2^24"), "{e}");
    // NaN is named as NaN, before any other check of the schedule
    let e = Scenario::from_str("[protocol]\np_l0 = [0, nan]\n", Path::new("s.toml"))
        .unwrap_err()
        .to_string();
    assert!(e.contains("protocol.p_l0") && e.contains("NaN"), "{e}");
    // a huge plan is refused at once, naming the limit
    let t0 = std::time::Instant::now();
    let e = Plan::from_str(
        "name = \"x\"\nseeds = 100\n[protocol]\np_l0 = { start = 0, stop = 9999999, step = 1 }\n",
        Path::new("x.toml"),
    )
    .unwrap_err()
    .to_string();
    assert!(e.contains("at most 100000"), "{e}");
    let e = Plan::from_str(
        "name = \"x\"\nseeds = 100000\n[protocol]\np_l0 = { start = 0, stop = 9999, step = 1 }\n",
        Path::new("x.toml"),
    )
    .unwrap_err()
    .to_string();
    assert!(e.contains("1e8 pressures"), "{e}");
    let e = Plan::from_str(
        "name = \"x\"\n[scene]\nn_membranes = 100000\nn_points = 128\nbox = 400\n[protocol]\np_l0 = { start = 0, stop = 9999, step = 1 }\n",
        Path::new("x.toml"),
    )
    .unwrap_err()
    .to_string();
    assert!(e.contains("GiB"), "{e}");
    assert!(t0.elapsed().as_secs() < 60);
    // a ramp that would take forever is refused with the step count
    let e = Scenario::from_str(
        "[protocol]\nmode = \"ramped\"\nrate = 1e-9\np_l0 = [0, 1e6]\n",
        Path::new("s.toml"),
    )
    .unwrap_err()
    .to_string();
    assert!(e.contains("protocol.rate") && e.contains("MD steps"), "{e}");
}
