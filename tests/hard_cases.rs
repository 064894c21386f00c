//! Hard corners of the model: each ends with the right stop reason or a clear error,
//! with finite records, within a bounded number of steps.

use crate::common;

use common::*;
use softgrain::forces::{ForceField, ForceParams};
use softgrain::protocol::{ProtocolParams, run_replica};
use softgrain::relax::{RelaxContext, RelaxParams, StopReason, damping_rate, md_step, relax};
use softgrain::{Friction, Packing, PressureLaw, Real, SceneParams, StepRecord, Vec2};

fn run(
    scene: &SceneParams,
    schedule: Vec<Real>,
    rp: &RelaxParams,
) -> (Vec<StepRecord>, softgrain::ReplicaSummary) {
    let mut recs = Vec::new();
    let proto = ProtocolParams {
        schedule: schedule.into(),
        ..Default::default()
    };
    let s = run_replica(scene, &proto, rp, |r, _| recs.push(r.clone())).unwrap();
    for r in &recs {
        let j = softgrain::io::tables::record_json(r);
        for (k, v) in j.as_object().unwrap() {
            if let Some(x) = v.as_f64() {
                assert!(x.is_finite(), "record {} key {k} = {x}", r.step);
            }
        }
        for c in &r.obs.contacts {
            assert!(c.f.is_finite());
        }
    }
    (recs, s)
}

fn bounded() -> RelaxParams {
    RelaxParams {
        max_steps: 200_000,
        ..Default::default()
    }
}

#[test]
fn area_law_one_percent_below_and_above_burst() {
    let scene = SceneParams {
        n_membranes: 1,
        n_points: 32,
        box_size: 300.0,
        pressure_law: PressureLaw::Area,
        ..Default::default()
    };
    let pb = scene.burst_p_l0().unwrap();
    let (recs, s) = run(&scene, vec![0.99 * pb], &bounded());
    assert_eq!(s.stop, StopReason::Converged, "{}", s.stop);
    assert_eq!(recs.len(), 1);
    let (recs, s) = run(&scene, vec![0.5 * pb, 1.01 * pb], &bounded());
    assert!(matches!(s.stop, StopReason::Burst(_)), "{}", s.stop);
    assert_eq!(recs.len(), 1);
    assert!(s.stop.to_string().contains("burst pressure"));
}

#[test]
fn contact_stiffness_1e3_eps_survives() {
    let scene = SceneParams {
        n_membranes: 4,
        n_points: 16,
        box_size: 5.0,
        eps_l0: 300.0,
        contact_stiffness: 1e3,
        wall_stiffness: 1e3,
        seed: 2,
        ..Default::default()
    };
    let (recs, s) = run(&scene, vec![0.0, 20.0, 40.0], &bounded());
    assert!(!s.stop.is_fatal(), "{}", s.stop);
    assert_eq!(recs.len(), 3);
    assert!(recs[2].obs.z > 0.0 && recs[2].obs.f_wall > 0.0);
    // the step is bounded by the stiffest constant, so this converges rather than diverging
    assert_eq!(s.stop, StopReason::Converged, "{}", s.stop);
}

#[test]
fn stretch_beyond_contact_range_tangles() {
    let scene = SceneParams {
        n_membranes: 4,
        n_points: 16,
        box_size: 4.5,
        eps_l0: 50.0,
        contact_range: 0.1,
        seed: 3,
        ..Default::default()
    };
    let (_, s) = run(&scene, (0..=40).map(|k| k as Real).collect(), &bounded());
    assert!(matches!(s.stop, StopReason::Tangled(_)), "{}", s.stop);
    assert!(s.stop.to_string().contains("inside membrane") || s.stop.to_string().contains("cross"));
}

#[test]
fn a_single_membrane_and_triangles() {
    let one = SceneParams {
        n_membranes: 1,
        n_points: 8,
        box_size: 6.0,
        ..Default::default()
    };
    let (recs, s) = run(&one, vec![0.0, 50.0, 100.0], &bounded());
    assert_eq!(s.stop, StopReason::Converged);
    assert_eq!(recs[2].obs.z, 0.0);
    assert_eq!(recs[2].obs.n_contacts, 0);
    let tri = SceneParams {
        n_membranes: 4,
        n_points: 3,
        box_size: 8.0,
        eps_l0: 100.0,
        ..Default::default()
    };
    let (recs, s) = run(&tri, vec![0.0, 5.0, 10.0], &bounded());
    assert!(!matches!(s.stop, StopReason::Diverged(_)), "{}", s.stop);
    assert!(!recs.is_empty());
}

#[test]
fn box_too_small_is_a_clear_error() {
    let scene = SceneParams {
        n_membranes: 30,
        box_size: 6.0,
        ..Default::default()
    };
    let e = run_replica(&scene, &ProtocolParams::default(), &bounded(), |_, _| {}).unwrap_err();
    let m = e.to_string();
    assert!(
        m.contains("box too small") && m.contains("enlarge 'scene.box'"),
        "{m}"
    );
}

#[test]
fn very_soft_and_very_stiff_membranes() {
    // E = 1e-2: the pressure overwhelms the springs; the walls hold the membranes
    let soft = SceneParams {
        n_membranes: 2,
        n_points: 16,
        box_size: 6.0,
        eps_l0: 1e-2,
        ..Default::default()
    };
    let (recs, s) = run(&soft, vec![0.0, 1e-3, 1e-2], &bounded());
    assert!(
        matches!(
            s.stop,
            StopReason::Converged | StopReason::MaxSteps | StopReason::Tangled(_)
        ),
        "{}",
        s.stop
    );
    assert!(!recs.is_empty());
    // E = 1e6: stiff springs, tiny MD step: still converges within the budget at P*l0 = 100
    let stiff = SceneParams {
        n_membranes: 2,
        n_points: 16,
        box_size: 6.0,
        eps_l0: 1e6,
        ..Default::default()
    };
    let (recs, s) = run(&stiff, vec![0.0, 100.0], &bounded());
    assert_eq!(s.stop, StopReason::Converged, "{}", s.stop);
    let r_e = softgrain::theory::equilibrium_radius(&stiff, 100.0).unwrap();
    let polygon = 0.5 * 16.0 * r_e * r_e * (2.0 * std::f64::consts::PI / 16.0).sin();
    assert!(
        (recs[1].obs.area_mean - polygon).abs() / polygon < 1e-6,
        "{} vs {polygon}",
        recs[1].obs.area_mean
    );
}

#[test]
fn a_thousand_step_ramp() {
    let scene = SceneParams {
        n_membranes: 1,
        n_points: 8,
        box_size: 10.0,
        ..Default::default()
    };
    let (recs, s) = run(
        &scene,
        (0..=1000).map(|k| k as Real * 0.02).collect(),
        &bounded(),
    );
    assert_eq!(s.stop, StopReason::Converged);
    assert_eq!(recs.len(), 1001);
    assert!(
        recs.windows(2)
            .all(|w| w[1].obs.area_mean >= w[0].obs.area_mean - 1e-12)
    );
}

#[test]
fn l0_law_at_p_l0_1e3() {
    let scene = SceneParams {
        n_membranes: 1,
        n_points: 64,
        box_size: 40.0,
        ..Default::default()
    };
    let (recs, s) = run(
        &scene,
        vec![1e3],
        &RelaxParams {
            tol: 1e-9,
            ..bounded()
        },
    );
    assert_eq!(s.stop, StopReason::Converged, "{}", s.stop);
    let r_e = softgrain::theory::equilibrium_radius(&scene, 1e3).unwrap();
    assert!(r_e > 11.0);
    let a = recs[0].obs.area_mean;
    let exact = 0.5 * 64.0 * r_e * r_e * (2.0 * std::f64::consts::PI / 64.0).sin();
    assert!(
        (a - exact).abs() / exact < 1e-7,
        "area {a} vs regular 64-gon {exact}"
    );
}

#[test]
fn membranes_touching_the_walls_at_the_start() {
    // a membrane pushed 0.2 r0 through the left wall and one into the bottom-right corner
    let scene = SceneParams {
        n_membranes: 2,
        n_points: 24,
        box_size: 6.0,
        ..Default::default()
    };
    let mut pos = ring(Vec2::new(0.8, 3.0), 1.0, 24, 0.0);
    pos.extend(ring(Vec2::new(5.1, 0.9), 1.0, 24, 0.1));
    let mut pack = Packing::from_positions(24, 6.0, pos);
    let rp = bounded();
    let fp = ForceParams::new(&scene, 10.0);
    let mut ff = ForceField::new(fp, rp.skin * scene.dc());
    let ctx = RelaxContext {
        mass: 1.0,
        dt_md: md_step(rp.dt_frac, 1.0, scene.k_max()),
        tol_abs: rp.tol * 10.0,
        gamma: damping_rate(&rp, 1.0, scene.k_max()),
    };
    let mut f0 = vec![Vec2::ZERO; pack.len()];
    ff.compute(&pack.pos, &mut f0);
    assert!(
        ff.walls.left > 0.0 && ff.walls.bottom > 0.0 && ff.walls.right > 0.0,
        "the start must press on three walls"
    );
    let out = relax(&mut pack, &mut ff, &rp, ctx);
    assert_eq!(out.stop, StopReason::Converged, "{}", out.stop);
    // the walls push the membranes back inside (at P*l0 = 10 they fit without touching)
    assert!(
        pack.pos
            .iter()
            .all(|p| p.x > 0.0 && p.x < 6.0 && p.y > 0.0 && p.y < 6.0)
    );
    assert!(ff.walls.total().is_finite());
    assert!(softgrain::topology::find_tangle(&pack).is_none());
    let _ = Friction::High;
}
