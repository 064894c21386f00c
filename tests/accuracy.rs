//! The accuracy study runs end to end on a tiny scene: every knob appears, its rows are what
//! independent runs of the same settings give (the last step from the shared start, errors
//! against the reference's step from the same start), tighter tolerances are not worse than
//! looser ones, and the two-sample KS distance is correct on known samples.

use softgrain::SceneParams;
use softgrain::accuracy::{accuracy, ks_two_sample};
use softgrain::protocol::{ProtocolParams, relax_from, run_replica};
use softgrain::relax::RelaxParams;

#[test]
fn tiny_accuracy_study() {
    let scene = SceneParams {
        n_membranes: 4,
        n_points: 12,
        box_size: 6.0,
        // E = 100: r_e(30) = 1.56 r0, so the four membranes press on each other and the walls
        eps_l0: 100.0,
        ..Default::default()
    };
    let proto = ProtocolParams {
        schedule: vec![0.0, 15.0, 30.0].into(),
        ..Default::default()
    };
    let rows = accuracy(
        &scene,
        &proto,
        &RelaxParams::default(),
        &[1],
        true,
        &softgrain::progress::Meter::quiet(),
    );
    for knob in [
        "numerics",
        "method",
        "dt_frac",
        "fire_dt_max",
        "tol",
        "contact_stiffness",
        "n_points",
    ] {
        assert!(rows.iter().any(|r| r.knob.name() == knob), "{knob} missing");
    }
    // the rows are what independent runs of their settings give: the shared start (the
    // schedule but its last pressure, relaxed by the tight reference), then the last step from
    // it by the reference (tol 1e-10, dt_frac 0.05) and by one variant, the variant's error
    // computed against the reference
    let tight = RelaxParams {
        tol: 1e-10,
        dt_frac: 0.05,
        ..Default::default()
    };
    let seeded = SceneParams {
        seed: 1,
        ..scene.clone()
    };
    let mut start = None;
    run_replica(
        &seeded,
        &ProtocolParams {
            schedule: vec![0.0, 15.0].into(),
            ..Default::default()
        },
        &tight,
        |_, p| start = Some(p.clone()),
    )
    .unwrap();
    let start = start.unwrap();
    let last = |rp: &RelaxParams| {
        let mut pack = start.clone();
        relax_from(&seeded, rp, &mut pack, 30.0).unwrap().obs
    };
    let reference = last(&tight);
    let loose = last(&RelaxParams {
        tol: 1e-4,
        ..Default::default()
    });
    let row = |knob: &str, value: f64| {
        rows.iter()
            .find(|r| r.knob.name() == knob && r.value.to_bits() == value.to_bits())
            .unwrap_or_else(|| panic!("no row {knob} = {value}"))
    };
    assert_eq!(
        row("numerics", 0.0).f_wall.to_bits(),
        reference.f_wall.to_bits()
    );
    let r = row("tol", 1e-4);
    assert_eq!(r.f_wall.to_bits(), loose.f_wall.to_bits());
    let want = (loose.f_wall - reference.f_wall).abs() / reference.f_wall.abs();
    assert_eq!(r.err_f_wall.to_bits(), want.to_bits());
    assert!(
        r.err_f_wall > 0.0,
        "a tolerance of 1e-4 must be measurably off the reference"
    );
    assert_eq!(r.err_z.to_bits(), (loose.z - reference.z).abs().to_bits());
    let tol = |t: f64| {
        rows.iter()
            .find(|r| r.knob.name() == "tol" && r.value == t)
            .unwrap()
            .err_f_wall
    };
    assert!(
        tol(1e-6) <= tol(1e-4) + 1e-12,
        "tol 1e-6 error {} > tol 1e-4 error {}",
        tol(1e-6),
        tol(1e-4)
    );
    assert!(rows.iter().all(|r| r.point_steps > 0));
    assert!(
        rows.iter().any(|r| r.z > 0.0),
        "the scene must have contacts"
    );
}

#[test]
fn ks_two_sample_known_values() {
    assert_eq!(ks_two_sample(&[1.0, 2.0, 3.0], &[1.0, 2.0, 3.0]), 0.0);
    assert_eq!(ks_two_sample(&[1.0, 2.0], &[3.0, 4.0]), 1.0);
    assert!((ks_two_sample(&[1.0, 2.0, 3.0, 4.0], &[3.0, 4.0, 5.0, 6.0]) - 0.5).abs() < 1e-15);
}
