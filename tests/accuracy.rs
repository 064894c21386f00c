//! The accuracy study runs end to end on a tiny scene: every knob appears, references have zero
//! error against themselves, tighter tolerances are not worse than looser ones, and the
//! two-sample KS distance is correct on known samples.

use softgrain::SceneParams;
use softgrain::accuracy::{accuracy, ks_two_sample};
use softgrain::protocol::ProtocolParams;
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
        schedule: vec![0.0, 15.0, 30.0],
        ..Default::default()
    };
    let rows = accuracy(&scene, &proto, &RelaxParams::default(), &[1], true);
    for knob in [
        "numerics",
        "method",
        "dt_frac",
        "fire_dt_max",
        "tol",
        "contact_stiffness",
        "n_points",
    ] {
        assert!(rows.iter().any(|r| r.knob == knob), "{knob} missing");
    }
    for r in rows.iter().filter(|r| r.label.starts_with("reference")) {
        assert_eq!(
            (r.err_f_wall, r.err_z, r.ks_pf),
            (0.0, 0.0, 0.0),
            "{}",
            r.label
        );
    }
    let tol = |t: f64| {
        rows.iter()
            .find(|r| r.knob == "tol" && r.value == t)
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
