//! Friction `mixed`: a seeded fraction of frictional membranes, law `high` between two of them
//! and law `zero` for every other contact. The forces stay conservative (finite differences),
//! balance (momentum, action = reaction), reduce exactly to the pure frictions at fractions 0
//! and 1, run the same bits on every instruction set and in the fused step, and the tables say
//! which membrane is frictional and which law each contact used.

use crate::common;

use common::*;
use softgrain::forces::{ForceField, ForceParams, Isa, Kick, MixedLaws, inflation_net_force};
use softgrain::protocol::{ProtocolParams, run_replica, scene_force_field};
use softgrain::relax::RelaxParams;
use softgrain::{Friction, PressureLaw, Real, SceneParams, Vec2};

fn params(friction: Friction, law: PressureLaw, p_l0: Real, n: usize) -> ForceParams {
    let scene = SceneParams {
        n_points: n,
        friction,
        pressure_law: law,
        box_size: 50.0,
        contact_range: 1.5,
        high_fraction: (friction == Friction::Mixed).then_some(0.5),
        ..Default::default()
    };
    ForceParams::new(&scene, p_l0)
}

/// Three overlapping wobbly rings: every pair in contact.
fn three_rings(n: usize, seed: u64) -> Vec<Vec2> {
    let mut g = rng(seed);
    let mut pos = wobbly_ring(Vec2::new(25.0, 25.0), 1.0, n, 0.03, &mut g);
    pos.extend(wobbly_ring(Vec2::new(27.05, 25.1), 1.0, n, 0.03, &mut g));
    pos.extend(wobbly_ring(Vec2::new(26.0, 26.85), 1.0, n, 0.03, &mut g));
    pos
}

fn field(fp: ForceParams, flags: &[bool]) -> ForceField {
    let mut ff = ForceField::new(fp, 0.5 * fp.dc);
    ff.set_frictional(flags.to_vec());
    ff
}

#[test]
fn mixed_contact_force_is_minus_the_gradient_of_its_energy() {
    let n = 16;
    let fp = params(Friction::Mixed, PressureLaw::Area, 0.0, n);
    // membranes 0 and 1 frictional: (0, 1) is a law-high contact, (0, 2) and (1, 2) law zero
    let flags = [true, true, false];
    let pos = three_rings(n, 11);
    let mut ff = field(fp, &flags);
    let mut force = vec![Vec2::ZERO; pos.len()];
    ff.compute(&pos, &mut force);
    let pairs = ff.pair_forces(&pos);
    assert_eq!(pairs.len(), 3, "every pair must touch: {:?}", pairs.keys());
    assert!(ff.pair_is_high(0, 1) && !ff.pair_is_high(0, 2) && !ff.pair_is_high(1, 2));
    let scale = force.iter().map(|f| f.norm()).fold(0.0, Real::max);
    assert!(scale > 0.0);
    let h = 1e-6 * fp.l0;
    let mut worst: Real = 0.0;
    for i in 0..pos.len() {
        for axis in 0..2 {
            let mut p = pos.clone();
            let bump = |p: &mut Vec<Vec2>, d: Real| {
                if axis == 0 { p[i].x += d } else { p[i].y += d }
            };
            bump(&mut p, h);
            let ep = ff.energy(&p).total();
            bump(&mut p, -2.0 * h);
            let em = ff.energy(&p).total();
            let fd = -(ep - em) / (2.0 * h);
            let an = if axis == 0 { force[i].x } else { force[i].y };
            worst = worst.max((fd - an).abs() / scale);
        }
    }
    assert!(worst < 1e-6, "worst |F + dE/dx| / max|F| = {worst:e}");
}

#[test]
fn mixed_forces_balance_pair_by_pair() {
    let n = 24;
    for law in [PressureLaw::Area, PressureLaw::L0] {
        let fp = params(Friction::Mixed, law, 25.0, n);
        let pos = three_rings(n, 5);
        for flags in [
            [true, true, false],
            [true, false, true],
            [false, true, true],
        ] {
            let mut ff = field(fp, &flags);
            let mut f = vec![Vec2::ZERO; pos.len()];
            ff.compute(&pos, &mut f);
            let scale = f.iter().map(|x| x.norm()).fold(0.0, Real::max);
            let sum = f.iter().fold(Vec2::ZERO, |a, x| a + *x);
            let resid = sum - inflation_net_force(&fp, &pos);
            assert!(
                resid.norm() < 1e-11 * scale * pos.len() as Real,
                "{law} {flags:?}: net internal force {resid:?}"
            );
            // each membrane's total minus its own internal forces is the sum of the pair
            // forces on it (action = reaction across both laws)
            let pf = ff.pair_forces(&pos);
            for m in 0..3u32 {
                let mut on = Vec2::ZERO;
                for (&(a, b), p) in &pf {
                    if a == m {
                        on += p.force;
                    } else if b == m {
                        on -= p.force;
                    }
                }
                let r = m as usize * n..(m as usize + 1) * n;
                let tot = f[r.clone()].iter().fold(Vec2::ZERO, |a, x| a + *x);
                let own = inflation_net_force(&fp, &pos[r]);
                assert!(
                    (tot - own - on).norm() < 1e-9 * scale,
                    "{law} {flags:?} membrane {m}: {:?} against {on:?}",
                    tot - own
                );
            }
        }
    }
}

/// All membranes smooth: the same bits as friction zero. All frictional: friction high's forces
/// (its pairs are kept from a longer list, so the sums run in another order: equal to
/// rounding).
#[test]
fn mixed_reduces_to_the_pure_frictions() {
    let n = 24;
    let pos = three_rings(n, 7);
    let run = |friction: Friction, flags: &[bool]| {
        let fp = params(friction, PressureLaw::L0, 20.0, n);
        let mut ff = field(fp, flags);
        let mut f = vec![Vec2::ZERO; pos.len()];
        ff.compute(&pos, &mut f);
        (f, ff.energy(&pos).contacts)
    };
    let (fz, ez) = run(Friction::Zero, &[]);
    let (fm, em) = run(Friction::Mixed, &[false; 3]);
    assert!(
        fz.iter()
            .zip(&fm)
            .all(|(a, b)| bits(a.x) == bits(b.x) && bits(a.y) == bits(b.y))
    );
    assert_eq!(bits(ez), bits(em));
    let (fh, eh) = run(Friction::High, &[]);
    let (fm, em) = run(Friction::Mixed, &[true; 3]);
    let scale = fh.iter().map(|x| x.norm()).fold(0.0, Real::max);
    for (i, (a, b)) in fh.iter().zip(&fm).enumerate() {
        assert!(
            (*a - *b).norm() <= 1e-12 * scale,
            "point {i}: {a:?} against {b:?}"
        );
    }
    assert!((eh - em).abs() <= 1e-12 * eh.abs(), "{eh} against {em}");
    assert!(eh != ez, "the two laws must differ on this state");
}

/// The fused step and every instruction set give the bits of the separate passes.
#[test]
fn mixed_fused_step_is_the_same_on_every_instruction_set() {
    let n = 15;
    let fp = params(Friction::Mixed, PressureLaw::L0, 20.0, n);
    let pos = three_rings(n, 9);
    let flags = [true, false, true];
    let mut results = Vec::new();
    for isa in Isa::available() {
        for fused in [true, false] {
            let mut ff = field(fp, &flags);
            ff.set_isa(isa);
            ff.fused = fused;
            let mut f = vec![Vec2::ZERO; pos.len()];
            ff.compute(&pos, &mut f);
            let (mut x, mut v, mut g) = (
                pos.clone(),
                f.iter().map(|f| f.perp_right() * 1e-7).collect::<Vec<_>>(),
                f.clone(),
            );
            for (keep, back) in [(None, None), (Some(0.9), None), (Some(0.7), Some(0.3))] {
                let kick = Kick {
                    keep,
                    force: 1e-6,
                    back,
                    dt: 1.0,
                };
                ff.advance_and_compute(&mut x, &mut v, &mut g, kick);
            }
            results.push((isa, fused, f, x, g));
        }
    }
    let same = |a: &[Vec2], b: &[Vec2]| {
        a.iter()
            .zip(b)
            .all(|(p, q)| bits(p.x) == bits(q.x) && bits(p.y) == bits(q.y))
    };
    let (_, _, f0, x0, g0) = &results[0];
    for (isa, fused, f, x, g) in &results[1..] {
        assert!(
            same(f0, f) && same(x0, x) && same(g0, g),
            "{isa:?} fused = {fused}: differs"
        );
    }
}

fn mixed_scene(f: Real, seed: u64) -> SceneParams {
    SceneParams {
        n_membranes: 10,
        n_points: 24,
        box_size: 8.0,
        eps_l0: 300.0,
        friction: Friction::Mixed,
        high_fraction: Some(f),
        seed,
        ..Default::default()
    }
}

#[test]
fn frictional_membranes_are_a_seeded_exact_nested_fraction() {
    for seed in [1, 2, 3] {
        let mut prev = vec![false; 10];
        for k in 0..=10 {
            let flags = mixed_scene(k as Real / 10.0, seed).frictional_membranes();
            assert_eq!(flags.iter().filter(|&&x| x).count(), k, "seed {seed}");
            // nested: every membrane frictional at a lower fraction stays so
            assert!(prev.iter().zip(&flags).all(|(a, b)| !a || *b));
            assert_eq!(
                flags,
                mixed_scene(k as Real / 10.0, seed).frictional_membranes()
            );
            prev = flags;
        }
    }
    let a = mixed_scene(0.5, 1).frictional_membranes();
    let b = mixed_scene(0.5, 2).frictional_membranes();
    assert_ne!(a, b, "another seed, another choice");
    // round(f N): 0.25 * 10 = 2.5 rounds to 3
    let c = mixed_scene(0.25, 1).frictional_membranes();
    assert_eq!(c.iter().filter(|&&x| x).count(), 3);
}

#[test]
fn high_fraction_belongs_to_friction_mixed_only() {
    let e = SceneParams {
        high_fraction: None,
        ..mixed_scene(0.5, 1)
    }
    .validate()
    .unwrap_err();
    assert_eq!(e.key, "scene.high_fraction");
    assert!(e.message.contains("mixed"), "{e}");
    let e = SceneParams {
        friction: Friction::High,
        ..mixed_scene(0.5, 1)
    }
    .validate()
    .unwrap_err();
    assert_eq!(e.key, "scene.high_fraction");
    assert!(e.message.contains("leave it out"), "{e}");
    let e = SceneParams {
        friction: Friction::Zero,
        high_fraction: None,
        mixed_rule: softgrain::params::MixedRule::Either,
        ..mixed_scene(0.5, 1)
    }
    .validate()
    .unwrap_err();
    assert_eq!(e.key, "scene.mixed_rule");
    let e = mixed_scene(1.5, 1).validate().unwrap_err();
    assert_eq!(e.key, "scene.high_fraction");
    assert!(mixed_scene(0.0, 1).validate().is_ok() && mixed_scene(1.0, 1).validate().is_ok());
}

/// A relaxed mixed packing: the recorded flags are the scene's, each contact's law follows the
/// both-frictional rule, and both laws occur.
#[test]
fn recorded_laws_follow_the_membranes() {
    let scene = mixed_scene(0.5, 4);
    let flags = scene.frictional_membranes();
    let proto = ProtocolParams {
        schedule: vec![5.0, 15.0].into(),
        ..Default::default()
    };
    let mut recs = Vec::new();
    let s = run_replica(&scene, &proto, &RelaxParams::default(), |r, _| {
        recs.push(r.clone())
    })
    .unwrap();
    assert!(!s.stop.is_fatal(), "{}", s.stop);
    let last = recs.last().unwrap();
    let got: Vec<Option<bool>> = last.obs.membranes.iter().map(|m| m.frictional).collect();
    assert_eq!(got, flags.iter().map(|&f| Some(f)).collect::<Vec<_>>());
    let mut laws = [0, 0];
    for c in &last.obs.contacts {
        let want = flags[c.i as usize] && flags[c.j as usize];
        assert_eq!(c.high, want, "contact {}-{}", c.i, c.j);
        laws[usize::from(!c.high)] += 1;
    }
    assert!(laws[0] > 0 && laws[1] > 0, "both laws must occur: {laws:?}");
    // the scene's force field carries the same flags
    let ff = scene_force_field(&scene, ForceParams::new(&scene, 15.0), 0.1);
    assert_eq!(ff.mixed_laws(), &MixedLaws::of_scene(&scene));
}

/// Every rule at fractions 0, 0.5 and 1 in a run: each contact's law is the rule's (all `zero`
/// at 0, all `high` at 1, both at 0.5), and each membrane's own flag is the seeded one under
/// `both` and `either` and null under `pairs`, whose law belongs to the pair.
#[test]
fn recorded_laws_follow_each_rule() {
    use softgrain::params::MixedRule;
    for rule in [MixedRule::Both, MixedRule::Either, MixedRule::Pairs] {
        for fraction in [0.0, 0.5, 1.0] {
            let scene = SceneParams {
                mixed_rule: rule,
                ..mixed_scene(fraction, 4)
            };
            let laws = softgrain::forces::MixedLaws::of_scene(&scene);
            let proto = ProtocolParams {
                schedule: vec![15.0].into(),
                ..Default::default()
            };
            let mut recs = Vec::new();
            let s = run_replica(&scene, &proto, &RelaxParams::default(), |r, _| {
                recs.push(r.clone())
            })
            .unwrap();
            assert!(!s.stop.is_fatal(), "{}", s.stop);
            let last = recs.last().unwrap();
            let mut seen = [0, 0];
            for c in &last.obs.contacts {
                assert_eq!(c.high, laws.high(c.i as usize, c.j as usize), "{rule}");
                seen[usize::from(!c.high)] += 1;
            }
            let what = format!("{rule} at {fraction}: {seen:?} high/zero contacts");
            match fraction {
                0.0 => assert!(seen[0] == 0 && seen[1] > 0, "{what}"),
                1.0 => assert!(seen[0] > 0 && seen[1] == 0, "{what}"),
                _ => assert!(seen[0] > 0 && seen[1] > 0, "{what}"),
            }
            let own: Vec<Option<bool>> = last.obs.membranes.iter().map(|m| m.frictional).collect();
            let flags = scene.frictional_membranes();
            match rule {
                MixedRule::Pairs => assert!(own.iter().all(Option::is_none), "{what}"),
                _ => {
                    assert_eq!(own, flags.iter().map(|&f| Some(f)).collect::<Vec<_>>());
                    let n = flags.iter().filter(|&&f| f).count();
                    assert_eq!(n, (fraction * scene.n_membranes as Real).round() as usize);
                }
            }
        }
    }
}

/// The three rules on one set of flags, and the pair rule's fraction: symmetric, nested in the
/// fraction, and close to it over many pairs.
#[test]
fn the_rules_decide_as_documented() {
    use softgrain::forces::laws::pair_uniform;
    let flags = vec![true, false, true, false];
    let both = MixedLaws::Membranes {
        flags: flags.clone(),
        either: false,
    };
    let either = MixedLaws::Membranes {
        flags,
        either: true,
    };
    for (a, b, hb, he) in [
        (0, 2, true, true),
        (0, 1, false, true),
        (1, 3, false, false),
        (2, 9, false, true),
    ] {
        assert_eq!(both.high(a, b), hb, "both {a} {b}");
        assert_eq!(either.high(a, b), he, "either {a} {b}");
    }
    let (mut n, mut hit) = (0, [0usize; 3]);
    for a in 0..200 {
        for b in a + 1..200 {
            let u = pair_uniform(7, a, b);
            assert_eq!(u, pair_uniform(7, b, a));
            assert!((0.0..1.0).contains(&u));
            for (k, f) in [0.1, 0.25, 0.5].iter().enumerate() {
                let l = MixedLaws::Pairs {
                    fraction: *f,
                    seed: 7,
                };
                hit[k] += usize::from(l.high(a, b));
            }
            n += 1;
        }
    }
    for (k, f) in [0.1, 0.25, 0.5].iter().enumerate() {
        let got = hit[k] as f64 / n as f64;
        // 19900 pairs: a binomial standard error below 0.004
        assert!((got - f).abs() < 0.015, "fraction {f}: {got}");
    }
    assert!(hit[0] <= hit[1] && hit[1] <= hit[2]);
}

/// The forces are summed in an order fixed by the pairs in range alone, so a whole replica is
/// bit for bit the same whatever the Verlet skin (another cell grid, other rebuilds), and
/// friction mixed at fraction 1 (a list of reach d_c + l_max, rebuilt when springs grow) is
/// friction high bit for bit, as fraction 0 is friction zero.
#[test]
fn replicas_are_bitwise_independent_of_the_list_and_mixed_reduces_exactly() {
    let proto = ProtocolParams {
        schedule: vec![0.0, 10.0, 25.0].into(),
        ..Default::default()
    };
    let run = |scene: &SceneParams, skin: Real| {
        let rp = RelaxParams {
            skin,
            ..Default::default()
        };
        let mut out = Vec::new();
        let s = run_replica(scene, &proto, &rp, |r, p| {
            out.push((
                r.relax_steps,
                bits(r.obs.f_wall),
                p.pos
                    .iter()
                    .map(|q| (bits(q.x), bits(q.y)))
                    .collect::<Vec<_>>(),
            ))
        })
        .unwrap();
        assert!(!s.stop.is_fatal(), "{}", s.stop);
        out
    };
    let base = |friction: Friction, f: Option<Real>| SceneParams {
        friction,
        high_fraction: f,
        ..mixed_scene(0.5, 6)
    };
    for friction in [Friction::High, Friction::Zero] {
        let sc = base(friction, None);
        let a = run(&sc, RelaxParams::default().skin);
        assert!(a == run(&sc, 0.17), "{friction}: another skin, other bits");
    }
    let high = run(&base(Friction::High, None), RelaxParams::default().skin);
    let all = run(
        &base(Friction::Mixed, Some(1.0)),
        RelaxParams::default().skin,
    );
    assert!(high == all, "mixed at fraction 1 differs from high");
    let zero = run(&base(Friction::Zero, None), RelaxParams::default().skin);
    let none = run(
        &base(Friction::Mixed, Some(0.0)),
        RelaxParams::default().skin,
    );
    assert!(zero == none, "mixed at fraction 0 differs from zero");
    assert!(high != zero);
}
