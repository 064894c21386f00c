//! Physics checks a physicist would trust: exact discrete equilibria, force = -grad E by finite
//! differences, momentum balance, the pressure law's net force, wall balance, bursts, tangles.

use crate::common;

use common::*;
use softgrain::forces::{ForceField, ForceParams, Kick, inflation_net_force, segment_term};
use softgrain::math::polygon_centroid;
use softgrain::protocol::{Mode, ProtocolParams, run_replica};
use softgrain::relax::{Method, RelaxParams, StopReason};
use softgrain::theory::equilibrium_radius;
use softgrain::{Friction, Packing, PressureLaw, Real, SceneParams, Vec2};

fn run_collect(
    scene: &SceneParams,
    proto: &ProtocolParams,
    rp: &RelaxParams,
) -> (
    Vec<softgrain::StepRecord>,
    softgrain::ReplicaSummary,
    Option<Packing>,
) {
    let mut recs = Vec::new();
    let mut last = None;
    let s = run_replica(scene, proto, rp, |r, p| {
        recs.push(r.clone());
        last = Some(p.clone());
    })
    .unwrap();
    (recs, s, last)
}

fn one_pressure(p: Real) -> ProtocolParams {
    ProtocolParams {
        schedule: vec![p].into(),
        ..Default::default()
    }
}

#[test]
fn isolated_membrane_reaches_exact_radius_both_laws() {
    for law in [PressureLaw::L0, PressureLaw::Area] {
        for n in [8usize, 64, 256] {
            let mut scene = SceneParams {
                n_membranes: 1,
                n_points: n,
                box_size: 12.0,
                pressure_law: law,
                ..Default::default()
            };
            let p_l0 = match law {
                PressureLaw::L0 => 20.0,
                PressureLaw::Area => 0.3 * scene.burst_p_l0().unwrap(),
            };
            scene.seed = 7;
            // 1e-10 of P*l0 pins r to ~1e-9 relative (radial stiffness ~ 2 eps sin^2(pi/n));
            // 1e-12 is below the rounding floor of forces built from tensions ~ 1e2.
            let rp = RelaxParams {
                tol: 1e-10,
                ..Default::default()
            };
            let (recs, sum, pack) = run_collect(&scene, &one_pressure(p_l0), &rp);
            assert_eq!(sum.stop, StopReason::Converged, "{law} n={n}");
            assert_eq!(recs.len(), 1);
            let pack = pack.unwrap();
            let c = polygon_centroid(pack.membrane(0));
            let re = equilibrium_radius(&scene, p_l0).unwrap();
            for p in pack.membrane(0) {
                let r = (*p - c).norm();
                assert!(
                    ((r - re) / re).abs() < 1e-8,
                    "{law} n={n}: r = {r}, exact {re}"
                );
            }
        }
    }
}

#[test]
fn area_law_bursts_just_above_limit_and_holds_just_below() {
    let scene = SceneParams {
        n_membranes: 1,
        n_points: 16,
        box_size: 400.0,
        pressure_law: PressureLaw::Area,
        ..Default::default()
    };
    let pb = scene.burst_p_l0().unwrap();
    let proto = ProtocolParams {
        schedule: vec![0.0, 0.5 * pb, 1.01 * pb].into(),
        ..Default::default()
    };
    let (recs, sum, _) = run_collect(&scene, &proto, &RelaxParams::default());
    assert!(matches!(sum.stop, StopReason::Burst(_)), "{:?}", sum.stop);
    assert_eq!(recs.len(), 2);
    assert_eq!(sum.failed_at_p_l0, Some(1.01 * pb));
    for r in &recs {
        let j = softgrain::io::tables::record_json(r);
        for (k, v) in j.as_object().unwrap() {
            if let Some(x) = v.as_f64() {
                assert!(x.is_finite(), "{k} = {x}");
            }
        }
    }
    // 1% below: an equilibrium exists (r_e = 100 r0 fits the box) and is reached.
    let rp = RelaxParams {
        tol: 1e-9,
        ..Default::default()
    };
    let (recs, sum, pack) = run_collect(&scene, &one_pressure(0.99 * pb), &rp);
    assert_eq!(sum.stop, StopReason::Converged);
    let re = equilibrium_radius(&scene, 0.99 * pb).unwrap();
    let pack = pack.unwrap();
    let c = polygon_centroid(pack.membrane(0));
    assert!((((pack.pos[0] - c).norm() - re) / re).abs() < 1e-6);
    assert!(recs[0].obs.residual.is_finite());
}

/// Central finite differences of `energy` against `compute` at every coordinate.
fn check_gradient(fp: ForceParams, pos: Vec<Vec2>, what: &str) {
    let mut ff = ForceField::new(fp, 0.5 * fp.dc);
    let mut force = vec![Vec2::ZERO; pos.len()];
    ff.compute(&pos, &mut force);
    let e0 = ff.energy(&pos).total();
    let scale = force.iter().map(|f| f.norm()).fold(0.0, Real::max);
    assert!(
        scale > 0.0,
        "{what}: no force at all; the test would prove nothing"
    );
    let h = 1e-6 * fp.l0;
    let mut worst: Real = 0.0;
    for i in 0..pos.len() {
        for axis in 0..2 {
            let mut p = pos.clone();
            let bump =
                |p: &mut Vec<Vec2>, d: Real| if axis == 0 { p[i].x += d } else { p[i].y += d };
            bump(&mut p, h);
            let ep = ff.energy(&p).total();
            bump(&mut p, -2.0 * h);
            let em = ff.energy(&p).total();
            let fd = -(ep - em) / (2.0 * h);
            let an = if axis == 0 { force[i].x } else { force[i].y };
            worst = worst.max((fd - an).abs() / scale);
        }
    }
    assert!(
        worst < 1e-6,
        "{what}: worst |F + dE/dx| / max|F| = {worst:e} (E = {e0})"
    );
}

fn params(
    friction: Friction,
    law: PressureLaw,
    p_l0: Real,
    n: usize,
    box_size: Real,
) -> ForceParams {
    let scene = SceneParams {
        n_points: n,
        friction,
        pressure_law: law,
        box_size,
        contact_range: 1.5,
        ..Default::default()
    };
    ForceParams::new(&scene, p_l0)
}

#[test]
fn force_is_minus_gradient_for_every_conservative_part() {
    let mut g = rng(11);
    let n = 16;
    // Springs alone (P = 0, far from walls, one membrane).
    let fp = params(Friction::High, PressureLaw::Area, 0.0, n, 50.0);
    check_gradient(
        fp,
        wobbly_ring(Vec2::new(25.0, 25.0), 1.1, n, 0.05, &mut g),
        "springs",
    );
    // Law area (hydrostatic pressure) with springs.
    let fp = params(Friction::High, PressureLaw::Area, 40.0, n, 50.0);
    check_gradient(
        fp,
        wobbly_ring(Vec2::new(25.0, 25.0), 1.1, n, 0.05, &mut g),
        "pressure (law area)",
    );
    // Contacts, both friction types: two overlapping wobbly rings (surfaces within d_c).
    for friction in [Friction::High, Friction::Zero] {
        let fp = params(friction, PressureLaw::Area, 0.0, n, 50.0);
        let mut pos = wobbly_ring(Vec2::new(25.0, 25.0), 1.0, n, 0.03, &mut g);
        pos.extend(wobbly_ring(Vec2::new(27.05, 25.1), 1.0, n, 0.03, &mut g));
        pos.extend(wobbly_ring(Vec2::new(26.0, 26.85), 1.0, n, 0.03, &mut g));
        check_gradient(fp, pos, &format!("contacts {friction}"));
    }
    // Walls: a ring pushed into the lower-left corner.
    let fp = params(Friction::High, PressureLaw::Area, 0.0, n, 5.0);
    check_gradient(
        fp,
        wobbly_ring(Vec2::new(1.0, 1.02), 1.0, n, 0.02, &mut g),
        "walls",
    );
    // Walls of a box under pure shear (sides 5.5 and 5 / 1.1): a ring in the upper-right corner.
    let fp = ForceParams {
        box_shear: 1.1,
        ..params(Friction::High, PressureLaw::Area, 0.0, n, 5.0)
    };
    let (lx, ly) = fp.sides();
    check_gradient(
        fp,
        wobbly_ring(Vec2::new(lx - 1.0, ly - 1.02), 1.0, n, 0.02, &mut g),
        "walls of a sheared box",
    );
}

/// Under pure shear the walls stand at x = L s and y = L / s: a ring set the same distance from
/// the upper-right corner of a sheared box as from the lower-left one feels the same wall
/// forces on both pairs of walls, and none when it sits clear of them.
#[test]
fn sheared_walls_stand_at_their_sides() {
    let n = 32;
    let ring = |c: Vec2| {
        (0..n)
            .map(|k| {
                let a = std::f64::consts::TAU * k as Real / n as Real;
                c + Vec2::new(a.cos(), a.sin())
            })
            .collect::<Vec<_>>()
    };
    let fp = ForceParams {
        box_shear: 1.1,
        ..params(Friction::High, PressureLaw::Area, 0.0, n, 5.0)
    };
    let (lx, ly) = fp.sides();
    assert_eq!((lx, ly), (5.0 * 1.1, 5.0 / 1.1));
    let mut ff = ForceField::new(fp, 0.5 * fp.dc);
    let mut f = vec![Vec2::ZERO; n];
    // clear of every wall by 0.1 at the upper right: no wall force
    ff.compute(&ring(Vec2::new(lx - 1.1 - fp.dc, ly - 1.1 - fp.dc)), &mut f);
    assert_eq!(ff.walls.total(), 0.0);
    // 0.05 into both walls at the upper right, then at the lower left
    ff.compute(&ring(Vec2::new(lx - 0.95, ly - 0.95)), &mut f);
    let up = ff.walls;
    ff.compute(&ring(Vec2::new(0.95, 0.95)), &mut f);
    let lo = ff.walls;
    assert!(up.right > 0.0 && up.top > 0.0 && up.left == 0.0 && up.bottom == 0.0);
    for (a, b) in [(up.right, lo.left), (up.top, lo.bottom)] {
        assert!((a - b).abs() < 1e-9 * b, "{a} {b}");
    }
}

#[test]
fn internal_forces_balance_for_both_frictions() {
    let mut g = rng(5);
    let n = 24;
    for friction in [Friction::High, Friction::Zero] {
        for law in [PressureLaw::Area, PressureLaw::L0] {
            let fp = params(friction, law, 25.0, n, 100.0);
            let mut pos = wobbly_ring(Vec2::new(50.0, 50.0), 1.1, n, 0.04, &mut g);
            pos.extend(wobbly_ring(Vec2::new(52.15, 50.1), 1.1, n, 0.04, &mut g));
            let mut ff = ForceField::new(fp, 0.5 * fp.dc);
            let mut f = vec![Vec2::ZERO; pos.len()];
            ff.compute(&pos, &mut f);
            assert!(!ff.pair_forces(&pos).is_empty(), "rings must be in contact");
            let mut sum = Vec2::ZERO;
            let mut scale: Real = 0.0;
            for x in &f {
                sum += *x;
                scale = scale.max(x.norm());
            }
            // Under law l0 the pressure forces have a net push (MODEL.md section 2).
            let net = inflation_net_force(&fp, &pos);
            if law == PressureLaw::Area {
                assert!(
                    net.norm() < 1e-12 * scale * pos.len() as Real,
                    "area-law inflation must sum to 0: {net:?}"
                );
            } else {
                assert!(
                    net.norm() > 1e-6 * fp.p * fp.l0,
                    "uneven membranes must feel a net l0-law push"
                );
            }
            let resid = sum - net;
            assert!(
                resid.norm() < 1e-11 * scale * pos.len() as Real,
                "{friction} {law}: net internal force {resid:?}"
            );
            // Action = reaction between the two membranes: F_AB is the force B exerts on A;
            // A's total force minus its own internal forces equals it.
            let pf = ff.pair_forces(&pos)[&(0, 1)].force;
            let mut fa = Vec2::ZERO;
            for x in &f[..n] {
                fa += *x;
            }
            let net_a = inflation_net_force(&fp, &pos[..n]);
            assert!(
                (fa - net_a - pf).norm() < 1e-9 * scale,
                "{friction}: pair force {pf:?} vs membrane total {:?}",
                fa - net_a
            );
        }
    }
}

#[test]
fn zero_friction_force_has_no_tangential_component() {
    // A point above the interior of segment [p, q] feels a force along the segment normal only,
    // and the same holds for a point against a whole (nearly flat) membrane.
    let (p, q) = (Vec2::new(0.0, 0.0), Vec2::new(1.0, 0.2));
    let a = Vec2::new(0.4, 0.3);
    let (f, t, _) = segment_term(a, p, q, 0.5, 1000.0).unwrap();
    assert!(t > 0.0 && t < 1.0);
    let tangent = (q - p) * (1.0 / (q - p).norm());
    assert!(f.dot(tangent).abs() < 1e-12 * f.norm());
    // A point of A near the flat bottom of a big many-sided B (one way: A's point against B).
    let n = 400;
    let big = ring(Vec2::new(0.0, 0.0), 20.0, n, 0.0);
    let scene = SceneParams {
        n_points: n,
        friction: Friction::Zero,
        box_size: 1e3,
        ..Default::default()
    };
    let fp = ForceParams::new(&scene, 0.0);
    let a = Vec2::new(20.0 + 0.5 * fp.dc, 0.013);
    // sum over B's segments minus points, exactly the model's energy of a against B.
    let mut fa = Vec2::ZERO;
    for s in 0..n {
        if let Some((f, _, _)) = segment_term(a, big[s], big[(s + 1) % n], fp.dc, fp.kc) {
            fa += f;
        }
        if let Some((f, _)) = softgrain::forces::point_term(a, big[s], fp.dc, fp.kc) {
            fa -= f;
        }
    }
    // the segment whose interior is nearest to a
    let s = (0..n)
        .filter(|&i| {
            segment_term(a, big[i], big[(i + 1) % n], 1.0, 1.0)
                .is_some_and(|(_, t, _)| t > 0.0 && t < 1.0)
        })
        .min_by(|&i, &j| {
            let d = |k: usize| {
                segment_term(a, big[k], big[(k + 1) % n], 1.0, 1.0)
                    .unwrap()
                    .2
            };
            d(j).total_cmp(&d(i))
        })
        .unwrap();
    let e = big[(s + 1) % n] - big[s];
    let tang = e * (1.0 / e.norm());
    assert!(fa.norm() > 0.0);
    assert!(
        fa.dot(tang).abs() < 1e-9 * fa.norm(),
        "tangential part {} of {}",
        fa.dot(tang),
        fa.norm()
    );
}

fn dense_scene(friction: Friction, law: PressureLaw) -> SceneParams {
    SceneParams {
        n_membranes: 8,
        n_points: 24,
        box_size: 7.5,
        eps_l0: 300.0,
        friction,
        pressure_law: law,
        seed: 4,
        ..Default::default()
    }
}

#[test]
fn relaxed_packing_balances_walls() {
    for friction in [Friction::High, Friction::Zero] {
        for law in [PressureLaw::Area, PressureLaw::L0] {
            let scene = dense_scene(friction, law);
            let proto = ProtocolParams {
                schedule: (0..=7).map(|k| 5.0 * k as Real).collect(),
                ..Default::default()
            };
            let rp = RelaxParams {
                tol: 1e-9,
                ..Default::default()
            };
            let (recs, sum, _) = run_collect(&scene, &proto, &rp);
            assert_eq!(sum.stop, StopReason::Converged, "{friction} {law}");
            let last = recs.last().unwrap();
            let o = &last.obs;
            assert!(o.f_wall > 0.0, "{friction} {law}: packing must touch walls");
            // Sum of all point forces is at most (points * tolerance).
            let slack = (scene.n_total() as Real) * rp.tol * last.p_l0;
            let (dx, dy) = (
                o.f_wall_right - o.f_wall_left,
                o.f_wall_top - o.f_wall_bottom,
            );
            match law {
                PressureLaw::Area => {
                    assert!(
                        dx.abs() < slack && dy.abs() < slack,
                        "{friction}: {dx} {dy} > {slack}"
                    );
                    assert!(o.f_inflation_net_x.abs() < 1e-9 && o.f_inflation_net_y.abs() < 1e-9);
                }
                PressureLaw::L0 => {
                    assert!(
                        (dx - o.f_inflation_net_x).abs() < slack,
                        "{friction}: {dx} vs net {}",
                        o.f_inflation_net_x
                    );
                    assert!(
                        (dy - o.f_inflation_net_y).abs() < slack,
                        "{friction}: {dy} vs net {}",
                        o.f_inflation_net_y
                    );
                }
            }
        }
    }
}

#[test]
fn fire_and_damped_verlet_agree_on_a_small_packing() {
    let scene = SceneParams {
        n_membranes: 4,
        n_points: 16,
        box_size: 5.0,
        eps_l0: 300.0,
        friction: Friction::Zero,
        pressure_law: PressureLaw::Area,
        seed: 2,
        ..Default::default()
    };
    let proto = ProtocolParams {
        schedule: vec![0.0, 25.0, 50.0].into(),
        ..Default::default()
    };
    let tol = 1e-8;
    let fire = RelaxParams {
        tol,
        ..Default::default()
    };
    let damped = RelaxParams {
        tol,
        method: Method::Damped,
        ..Default::default()
    };
    let (a, sa, _) = run_collect(&scene, &proto, &fire);
    let (b, sb, _) = run_collect(&scene, &proto, &damped);
    assert_eq!(sa.stop, StopReason::Converged);
    assert_eq!(sb.stop, StopReason::Converged);
    let (oa, ob) = (&a[2].obs, &b[2].obs);
    assert!(oa.f_wall > 0.0 && oa.z > 0.0);
    let rel = |x: Real, y: Real| (x - y).abs() / x.abs().max(y.abs()).max(1e-300);
    assert!(
        rel(oa.f_wall, ob.f_wall) < 1e-5,
        "{} vs {}",
        oa.f_wall,
        ob.f_wall
    );
    assert!(rel(oa.area_mean, ob.area_mean) < 1e-6);
    assert!(rel(oa.energy.unwrap(), ob.energy.unwrap()) < 1e-6);
    assert!((oa.z - ob.z).abs() < 1e-12);
}

#[test]
fn reruns_are_bitwise_identical() {
    let scene = dense_scene(Friction::High, PressureLaw::L0);
    let proto = ProtocolParams {
        schedule: vec![0.0, 10.0, 25.0].into(),
        compress: Some(0.01),
        ..Default::default()
    };
    let rp = RelaxParams::default();
    let (a, sa, pa) = run_collect(&scene, &proto, &rp);
    let (b, sb, pb) = run_collect(&scene, &proto, &rp);
    assert_eq!(sa, sb);
    assert_eq!(a.len(), b.len());
    for (x, y) in a.iter().zip(&b) {
        let (jx, jy) = (
            softgrain::io::tables::record_json(x).to_string(),
            softgrain::io::tables::record_json(y).to_string(),
        );
        assert_eq!(jx, jy, "record {} differs", x.step);
        for (cx, cy) in x.obs.contacts.iter().zip(&y.obs.contacts) {
            assert_eq!((bits(cx.fx), bits(cx.fy)), (bits(cy.fx), bits(cy.fy)));
        }
    }
    let (pa, pb) = (pa.unwrap(), pb.unwrap());
    assert!(
        pa.pos
            .iter()
            .zip(&pb.pos)
            .all(|(p, q)| bits(p.x) == bits(q.x) && bits(p.y) == bits(q.y))
    );
    assert!(sa.bulk_modulus.unwrap().is_finite());
}

#[test]
fn membrane_forced_through_another_stops_as_tangled() {
    // Contact range far below the stretched spacing: springs reach ~3 l0 while d_c = 0.1 l0,
    // so points slip between the other membrane's points.
    let scene = SceneParams {
        n_membranes: 4,
        n_points: 16,
        box_size: 4.5,
        eps_l0: 50.0,
        contact_range: 0.1,
        seed: 3,
        ..Default::default()
    };
    let proto = ProtocolParams {
        schedule: (0..=40).map(|k| k as Real).collect(),
        ..Default::default()
    };
    let rp = RelaxParams {
        max_steps: 200_000,
        ..Default::default()
    };
    let (recs, sum, _) = run_collect(&scene, &proto, &rp);
    assert!(matches!(sum.stop, StopReason::Tangled(_)), "{:?}", sum.stop);
    assert!(sum.failed_at_p_l0.is_some());
    for r in &recs {
        assert!(r.obs.f_wall.is_finite() && r.obs.porosity.is_finite());
    }
}

#[test]
fn ramped_protocol_records_at_schedule_and_is_near_quasistatic_when_slow() {
    let scene = SceneParams {
        n_membranes: 1,
        n_points: 16,
        box_size: 10.0,
        ..Default::default()
    };
    let proto = ProtocolParams {
        schedule: vec![0.0, 5.0, 10.0].into(),
        mode: Mode::Ramped,
        rate: 2.0,
        ..Default::default()
    };
    let (recs, sum, pack) = run_collect(&scene, &proto, &RelaxParams::default());
    assert_eq!(sum.stop, StopReason::Ramped);
    assert_eq!(
        recs.iter().map(|r| r.p_l0).collect::<Vec<_>>(),
        vec![0.0, 5.0, 10.0]
    );
    assert_eq!(recs[2].stop, StopReason::Ramped);
    let pack = pack.unwrap();
    let c = polygon_centroid(pack.membrane(0));
    let re = equilibrium_radius(&scene, 10.0).unwrap();
    let r = (pack.pos[0] - c).norm();
    // Damped dynamics lags the ramp a little; it must be close to equilibrium, not at it.
    assert!(((r - re) / (re - 1.0)).abs() < 0.05, "r = {r}, r_e = {re}");
}

/// Springs, pressure and walls written the plain way, point by point (the reference for the
/// vectorised ring pass).
fn ring_forces_reference(fp: &ForceParams, pos: &[Vec2]) -> Vec<Vec2> {
    let n = fp.n_points;
    let mut f = vec![Vec2::ZERO; pos.len()];
    for m in 0..pos.len() / n {
        for s in 0..n {
            let (i, j) = (m * n + s, m * n + (s + 1) % n);
            let d = pos[j] - pos[i];
            let l = d.norm();
            let tension = d * (fp.eps * (l - fp.l0) / l);
            let lambda = match fp.law {
                PressureLaw::L0 => fp.l0,
                PressureLaw::Area => l,
            };
            let push = d.perp_right() * (0.5 * fp.p * lambda / l);
            f[i] += tension + push;
            f[j] += push - tension;
        }
    }
    let h = 0.5 * fp.dc;
    for (p, f) in pos.iter().zip(&mut f) {
        f.x += fp.kw * ((h - p.x).max(0.0) - (p.x - (fp.box_size - h)).max(0.0));
        f.y += fp.kw * ((h - p.y).max(0.0) - (p.y - (fp.box_size - h)).max(0.0));
    }
    f
}

/// Every instruction set this CPU runs; fails when the build machine had AVX2 and this one does
/// not, so that a cross-ISA test never passes by comparing one set with itself.
fn every_isa() -> Vec<softgrain::forces::Isa> {
    let isas = softgrain::forces::Isa::available();
    assert!(
        isas.len() >= 2,
        "built where AVX2 runs, tested where it does not: {isas:?}"
    );
    isas
}

#[test]
#[cfg_attr(
    not(softgrain_host_avx2),
    ignore = "this CPU has no AVX2: only the portable kernels run here, nothing to compare them with"
)]
fn ring_pass_is_bitwise_the_same_on_every_instruction_set() {
    ring_pass_checks(&every_isa());
}

#[test]
fn ring_pass_matches_the_plain_sum() {
    ring_pass_checks(&[softgrain::forces::Isa::Portable]);
}

/// The ring pass and the fused step on each of `isas` (same bits as the first), and the
/// portable forces against the plain sum of MODEL.md's terms.
fn ring_pass_checks(isas: &[softgrain::forces::Isa]) {
    // n = 24 fills whole blocks of four points; n = 13, 14 and 15 leave one, two and three
    // points over in every ring (and odd n starts every other ring mid-vector).
    for n in [24usize, 13, 14, 15] {
        for friction in [Friction::High, Friction::Zero] {
            for law in [PressureLaw::L0, PressureLaw::Area] {
                let scene = SceneParams {
                    n_points: n,
                    ..dense_scene(friction, law)
                };
                let (_, s, last) =
                    run_collect(&scene, &one_pressure(15.0), &RelaxParams::default());
                assert!(!s.stop.is_fatal(), "{}", s.stop);
                let mut pack = last.unwrap();
                // push some points into the walls so that every wall term is exercised
                let mut r = rng(3);
                for p in pack.pos.iter_mut().step_by(5) {
                    p.x += 0.05 * (rand::RngExt::random::<f64>(&mut r) - 0.5);
                }
                let fp = ForceParams::new(&scene, 15.0);
                let mut results = Vec::new();
                for &isa in isas {
                    let mut ff = ForceField::new(fp, 0.5 * fp.dc);
                    ff.set_isa(isa);
                    let mut f = vec![Vec2::ZERO; pack.len()];
                    ff.compute(&pack.pos, &mut f);
                    let walls = ff.walls;
                    // fused steps with every form of kick, from the same state and a nonzero
                    // velocity
                    let (mut x, mut v, mut g) = (
                        pack.pos.clone(),
                        f.iter().map(|f| f.perp_right() * 1e-7).collect::<Vec<_>>(),
                        f.clone(),
                    );
                    for (keep, back) in [
                        (None, None),
                        (Some(0.9), None),
                        (None, Some(-0.5)),
                        (Some(0.7), Some(0.3)),
                    ] {
                        let kick = Kick {
                            keep,
                            force: 1e-6,
                            back,
                            dt: 1.0,
                        };
                        ff.advance_and_compute(&mut x, &mut v, &mut g, kick);
                    }
                    x.extend_from_slice(&v);
                    results.push((isa, f, walls, x, g));
                }
                let (_, f0, w0, x0, g0) = &results[0];
                for (isa, f, w, x, g) in &results[1..] {
                    let same = |a: &[Vec2], b: &[Vec2]| {
                        a.iter()
                            .zip(b)
                            .all(|(p, q)| bits(p.x) == bits(q.x) && bits(p.y) == bits(q.y))
                    };
                    assert!(
                        same(f0, f),
                        "{isa:?}: forces differ ({friction:?}, {law:?}, n = {n})"
                    );
                    assert!(same(x0, x) && same(g0, g), "{isa:?}: fused step differs");
                    assert_eq!(w0, w, "{isa:?}: wall forces differ");
                }
                // against the plain sum: contacts are the only other term, so compare with them
                // switched off (contact stiffness 0)
                let fp0 = ForceParams { kc: 0.0, ..fp };
                let mut ff = ForceField::new(fp0, 0.5 * fp.dc);
                ff.set_isa(isas[0]);
                let mut f = vec![Vec2::ZERO; pack.len()];
                ff.compute(&pack.pos, &mut f);
                let want = ring_forces_reference(&fp0, &pack.pos);
                let scale = fp.eps * fp.l0;
                for (i, (a, b)) in f.iter().zip(&want).enumerate() {
                    assert!(
                        (*a - *b).norm() <= 1e-12 * scale,
                        "point {i}: {a:?} against {b:?} ({friction:?}, {law:?}, n = {n})"
                    );
                }
            }
        }
    }
}

#[test]
#[cfg_attr(
    not(softgrain_host_avx2),
    ignore = "this CPU has no AVX2: only the portable kernels run here, nothing to compare them with"
)]
fn fire_reductions_are_bitwise_the_same_on_every_instruction_set() {
    fire_reduction_checks(&every_isa());
}

#[test]
fn fire_reductions_match_plain_sums() {
    fire_reduction_checks(&[softgrain::forces::Isa::Portable]);
}

fn fire_reduction_checks(isas: &[softgrain::forces::Isa]) {
    // FIRE's F.v, sum |F|^2, sum |v|^2 and max |F|^2 over the rings in the list's order: the
    // same bits on every instruction set, for rings that fill the eight lanes and rings that
    // leave a remainder, equal to plain sums up to rounding, and NaN when a force is NaN.
    use rand::RngExt;
    for n in [24usize, 13, 15] {
        let scene = SceneParams {
            n_points: n,
            ..dense_scene(Friction::High, PressureLaw::L0)
        };
        let (_, s, last) = run_collect(&scene, &one_pressure(15.0), &RelaxParams::default());
        assert!(!s.stop.is_fatal(), "{}", s.stop);
        let pack = last.unwrap();
        let fp = ForceParams::new(&scene, 15.0);
        let mut g = rng(9);
        let vel: Vec<Vec2> = (0..pack.len())
            .map(|_| Vec2::new(g.random::<f64>() - 0.5, g.random::<f64>() - 0.5))
            .collect();
        let mut out = Vec::new();
        for &isa in isas {
            let mut ff = ForceField::new(fp, 0.3 * fp.dc);
            ff.set_isa(isa);
            let mut f = vec![Vec2::ZERO; pack.len()];
            ff.compute(&pack.pos, &mut f);
            let st = ff.stats(&f, &vel);
            let mut bad = f.clone();
            bad[pack.len() / 2].x = Real::NAN;
            assert!(ff.stats(&bad, &vel).fmax2.is_nan(), "{isa:?}: NaN lost");
            out.push((isa, st, f));
        }
        let (_, st0, f) = &out[0];
        for (isa, st, _) in &out[1..] {
            let b = |s: &softgrain::forces::PassStats| {
                [s.fv, s.f2sum, s.v2sum, s.fmax2].map(|x| x.to_bits())
            };
            assert_eq!(b(st), b(st0), "{isa:?}, n = {n}");
        }
        let fv: Real = f.iter().zip(&vel).map(|(a, b)| a.dot(*b)).sum();
        let ff: Real = f.iter().map(|a| a.norm2()).sum();
        let vv: Real = vel.iter().map(|a| a.norm2()).sum();
        let fm = f.iter().map(|a| a.norm2()).fold(0.0, Real::max);
        assert!((st0.fv - fv).abs() <= 1e-12 * (ff * vv).sqrt(), "n = {n}");
        assert!((st0.f2sum - ff).abs() <= 1e-12 * ff);
        assert!((st0.v2sum - vv).abs() <= 1e-12 * vv);
        assert_eq!(st0.fmax2, fm);
    }
}

/// Before any contact the measured area fraction is the exact n-gon form `tau_d_exact` to the
/// relaxation tolerance, and differs from the paper's circle form by the n-gon/circle ratio.
#[test]
fn dilute_area_fraction_is_the_exact_ngon_form() {
    use softgrain::theory::{tau_dilute_exact, tau_dilute_paper};
    for n in [8usize, 16, 64] {
        let scene = SceneParams {
            n_membranes: 4,
            n_points: n,
            box_size: 12.0,
            seed: 3,
            // lattice sites 6 apart: no contact up to r_e = 2.5
            placement: softgrain::params::Placement::Lattice,
            ..Default::default()
        };
        let rp = RelaxParams {
            tol: 1e-10,
            ..Default::default()
        };
        let proto = ProtocolParams {
            schedule: vec![0.0, 10.0, 20.0].into(),
            ..Default::default()
        };
        let (recs, sum, _) = run_collect(&scene, &proto, &rp);
        assert_eq!(sum.stop, StopReason::Converged);
        for r in &recs {
            assert_eq!(r.obs.n_contacts, 0, "n={n}: dilute");
            let tau = 1.0 - r.obs.porosity;
            let exact = tau_dilute_exact(&scene, r.p_l0).unwrap();
            let paper = tau_dilute_paper(&scene, r.p_l0).unwrap();
            assert!(
                ((tau - exact) / exact).abs() < 1e-8,
                "n={n} P*l0={}: measured {tau}, exact {exact}",
                r.p_l0
            );
            let ratio = (n as Real / 2.0) * (2.0 * std::f64::consts::PI / n as Real).sin()
                / std::f64::consts::PI;
            assert!(((exact / paper) - ratio).abs() < 1e-12);
            assert!(((tau - paper) / paper).abs() > 0.5 * (1.0 - ratio));
        }
    }
}

/// K is measured at dL/L and dL/2L: a replica whose contact network changes across the strain
/// step is flagged `rearranged`, one whose two moduli disagree `nonlinear`, and only the rest
/// `ok` (same contacts, moduli within 10%). The sweep below (E = 300, N = 15 near jamming)
/// holds both kinds: its seeds are given (seed 11 rearranges; about 1 in 12 does), so that
/// they stay the same draws whatever the physics version.
#[test]
fn bulk_modulus_flags_rearrangements_within_the_strain_step() {
    use softgrain::protocol::BulkFlag;
    let plan = softgrain::sweep::Plan::from_str(
        r#"
name = "bulk"
seed = 1
seeds = [1, 2, 11, 12]
[scene]
n_membranes = 15
n_points = 32
eps_l0 = 300.0
box = 11.0
[protocol]
p_l0 = { start = 0, stop = 30, step = 5 }
compress = 0.004
"#,
        std::path::Path::new("bulk.toml"),
    )
    .unwrap();
    let mut flags = Vec::new();
    for j in &plan.replicas {
        let s = run_replica(&j.scene, &j.protocol, &j.relax, |_, _| {}).unwrap();
        assert_eq!(s.stop, StopReason::Converged);
        let (k, kh) = (s.bulk_modulus.unwrap(), s.bulk_modulus_half.unwrap());
        let changes = s.bulk_contact_changes.unwrap();
        let flag = s.bulk_flag.unwrap();
        assert_eq!(flag, BulkFlag::judge(k, kh, changes));
        if flag == BulkFlag::Ok {
            assert_eq!(changes, 0);
            assert!((k - kh).abs() <= 0.1 * kh, "{k} {kh}");
            // the paper's scale K ~ E / (2 r0) within a factor of a few
            assert!(k > 0.1 * 300.0 && k < 2.0 * 300.0, "{k}");
        }
        flags.push(flag);
    }
    assert!(flags.contains(&BulkFlag::Ok), "{flags:?}");
    assert!(flags.iter().any(|f| *f != BulkFlag::Ok), "{flags:?}");
}

/// Pure shear of a single inflated membrane that fills the box (law area, frictionless walls):
/// a fluid cell, whose only shear stiffness comes from its tension. Cutting it along
/// x = L_x / 2, the wall x = 0 carries `P (L_y - 2 y0) - 2 T` (the pressure over the inner
/// height, the tension at the two cut points), so `p_y - p_x = 2 (T + P y0) (1/L_y - 1/L_x)` and
/// `G = (T + P y0) / L` to first order, with T the membrane tension and y0 the points' distance
/// from their wall. The free energy's G = 0 is the limit of no tension. Measured G approaches
/// that as n grows (the corners' discreteness), both strains agree, the area is kept, and
/// there are no contacts to change.
#[test]
fn shear_modulus_of_a_box_filling_membrane_is_its_tension() {
    use softgrain::protocol::{BulkFlag, Stage};
    let mut errors = Vec::new();
    for n in [64usize, 128, 256] {
        let scene = SceneParams {
            n_membranes: 1,
            n_points: n,
            box_size: 2.4,
            eps_l0: 300.0,
            pressure_law: PressureLaw::Area,
            ..Default::default()
        };
        // the same pressure P = 150 at both n, half law area's burst 2 eps tan(pi/n)
        let p_l0 = 150.0 * scene.l0();
        let proto = ProtocolParams {
            schedule: vec![0.0, 0.5 * p_l0, p_l0].into(),
            shear: Some(0.004),
            ..Default::default()
        };
        let rp = RelaxParams {
            tol: 1e-9,
            ..Default::default()
        };
        let mut last: Option<Packing> = None;
        let mut sheared = Vec::new();
        let s = run_replica(&scene, &proto, &rp, |rec, pack| {
            if rec.stage == Stage::Inflate {
                last = Some(pack.clone());
            } else {
                sheared.push((rec.box_shear, rec.obs.area_mean));
            }
        })
        .unwrap();
        assert_eq!(s.stop, StopReason::Converged);
        let pack = last.unwrap();
        let (l, l0, eps) = (scene.box_size, scene.l0(), scene.eps());
        let tension: Vec<Real> = (0..n)
            .map(|i| eps * ((pack.pos[(i + 1) % n] - pack.pos[i]).norm() - l0))
            .collect();
        let t = tension.iter().sum::<Real>() / n as Real;
        // uniform: no tangential force acts on a frictionless, pressurised membrane
        assert!(tension.iter().all(|x| (x - t).abs() < 0.01 * t), "n={n}");
        let bottom: Vec<Real> = pack
            .pos
            .iter()
            .map(|p| p.y)
            .filter(|&y| y < 0.5 * scene.dc())
            .collect();
        assert!(
            bottom.len() > n / 8,
            "n={n}: the membrane presses on the walls"
        );
        let y0 = bottom.iter().sum::<Real>() / bottom.len() as Real;
        let want = (t + p_l0 / l0 * y0) / l;
        let g = s.shear_modulus.unwrap();
        errors.push((g - want).abs() / want);
        assert!(
            (g - s.shear_modulus_half.unwrap()).abs() < 0.01 * g,
            "n={n}"
        );
        assert_eq!(s.shear_contact_changes, Some(0));
        assert_eq!(s.shear_flag, Some(BulkFlag::Ok));
        // four sheared records, s = 1 -+ g/2 and 1 -+ g/4, the area kept to the tolerance
        let ss: Vec<Real> = sheared.iter().map(|x| x.0).collect();
        assert_eq!(ss, vec![0.998, 1.002, 0.999, 1.001]);
        let a0 = softgrain::math::polygon_area(&pack.pos);
        for (_, a) in &sheared {
            assert!(((a - a0) / a0).abs() < 1e-3, "n={n}: {a} {a0}");
        }
    }
    // first order in 1/n: about halved at each doubling
    assert!(errors[0] < 0.1, "{errors:?}");
    assert!(errors.windows(2).all(|e| e[1] < 0.65 * e[0]), "{errors:?}");
}
