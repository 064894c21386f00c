//! The candidate-pair search finds exactly the brute-force pair set, and the skin criterion
//! never lets an interacting pair escape the list (property tests over random configurations,
//! including stretched membranes, points near walls and on cell borders).

mod common;

use common::*;
use proptest::prelude::*;
use softgrain::forces::Kick;
use softgrain::forces::neighbors::{NeighborList, brute_force_pairs};
use softgrain::{Real, Vec2};

/// Random membranes: centres anywhere in [0, L]^2 (so points poke past walls and cell borders),
/// radii from unstretched to 3x stretched, wobble up to a third of the spacing.
fn config(seed: u64, n_mem: usize, n: usize, l: Real, snap: bool) -> Vec<Vec2> {
    use rand::RngExt;
    let mut g = rng(seed);
    let mut pos = Vec::new();
    for _ in 0..n_mem {
        let c = Vec2::new(g.random::<f64>() * l, g.random::<f64>() * l);
        let r = 0.5 + 1.5 * g.random::<f64>();
        pos.extend(wobbly_ring(c, r, n, 0.3 * r / n as Real, &mut g));
    }
    if snap {
        // put points exactly on multiples of the cell size (cell borders) and on walls
        for p in pos.iter_mut().step_by(3) {
            p.x = (p.x / 0.25).round() * 0.25;
        }
        for p in pos.iter_mut().step_by(7) {
            p.y = 0.0;
        }
    }
    pos
}

fn sorted(mut v: Vec<(u32, u32)>) -> Vec<(u32, u32)> {
    v.sort_unstable();
    v
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 64, ..ProptestConfig::default() })]

    #[test]
    fn list_equals_brute_force(seed in 0u64..1_000_000, n_mem in 1usize..12, n in 3usize..24, reach in 0.05f64..0.6, snap: bool) {
        let pos = config(seed, n_mem, n, 6.0, snap);
        let skin = 0.5 * reach;
        let mut nl = NeighborList::new();
        nl.build(&pos, n, reach, skin, 0.0);
        prop_assert_eq!(sorted(nl.pairs.clone()), brute_force_pairs(&pos, n, reach + skin));
    }

    #[test]
    fn skin_criterion_keeps_every_interacting_pair(seed in 0u64..1_000_000, n_mem in 2usize..10, n in 3usize..20, frac in 0.0f64..1.2) {
        use rand::RngExt;
        let pos = config(seed, n_mem, n, 5.0, false);
        let (reach, skin) = (0.3, 0.15);
        let mut nl = NeighborList::new();
        nl.build(&pos, n, reach, skin, 0.0);
        // move every point by up to frac * skin/2 in a random direction
        let mut g = rng(seed ^ 99);
        let moved: Vec<Vec2> = pos.iter().map(|p| {
            let a = g.random::<f64>() * std::f64::consts::TAU;
            *p + Vec2::new(a.cos(), a.sin()) * (frac * 0.5 * skin * g.random::<f64>())
        }).collect();
        if !nl.needs_rebuild(&moved, 0.0, false) {
            let have = sorted(nl.pairs.clone());
            for pr in brute_force_pairs(&moved, n, reach) {
                prop_assert!(have.binary_search(&pr).is_ok(), "pair {:?} within reach but not in the list", pr);
            }
        } else {
            prop_assert!(frac > 0.0);
        }
    }
}

/// Friction `zero` reaches a segment through its start point, up to `d_c + l_max` away: forces
/// from the Verlet list equal forces from a list holding every pair, on stretched membranes.
#[test]
fn zero_friction_forces_from_list_match_all_pairs() {
    use softgrain::{ForceField, ForceParams, Friction, SceneParams};
    for seed in 0..20 {
        let n = 12;
        // springs stretched to ~2.5 l0 (r = 2.5 r0) in a crowded box
        let mut g = rng(seed);
        let mut pos = Vec::new();
        for k in 0..4 {
            let c = Vec2::new(2.6 + 4.6 * (k % 2) as Real, 2.6 + 4.6 * (k / 2) as Real);
            pos.extend(wobbly_ring(c, 2.5, n, 0.05, &mut g));
        }
        let scene = SceneParams {
            n_points: n,
            friction: Friction::Zero,
            contact_range: 1.0,
            box_size: 10.0,
            ..Default::default()
        };
        let fp = ForceParams::new(&scene, 10.0);
        let mut a = ForceField::new(fp, 0.3 * fp.dc);
        let mut b = ForceField::new(fp, 100.0);
        let mut fa = vec![Vec2::ZERO; pos.len()];
        let mut fb = fa.clone();
        a.compute(&pos, &mut fa);
        b.compute(&pos, &mut fb);
        assert!(b.nl.pairs.len() > a.nl.pairs.len());
        let active = a.pair_forces(&pos);
        assert!(!active.is_empty());
        assert_eq!(active.len(), b.pair_forces(&pos).len());
        let scale = fa.iter().map(|f| f.norm()).fold(0.0, Real::max);
        for (x, y) in fa.iter().zip(&fb) {
            assert!(
                (*x - *y).norm() <= 1e-12 * scale,
                "seed {seed}: {x:?} vs {y:?}"
            );
        }
    }
}

#[test]
fn list_stays_complete_over_fast_dynamics_with_the_step_bound() {
    // Points move fast (random velocities), so the list is refreshed many times by the
    // accumulated step bound of `advance_and_compute`; at every step its forces must equal those
    // of a list with a skin so large that it never misses a pair.
    use softgrain::{ForceField, ForceParams, Friction, SceneParams};
    for friction in [Friction::High, Friction::Zero] {
        let n = 16;
        let mut g = rng(11);
        let mut pos = Vec::new();
        for k in 0..6 {
            let c = Vec2::new(1.8 + 2.9 * (k % 3) as Real, 1.8 + 2.9 * (k / 3) as Real);
            pos.extend(wobbly_ring(c, 1.45, n, 0.03, &mut g));
        }
        let scene = SceneParams {
            n_points: n,
            friction,
            contact_range: 1.0,
            box_size: 9.5,
            ..Default::default()
        };
        let fp = ForceParams::new(&scene, 10.0);
        let mut a = ForceField::new(fp, 0.2 * fp.dc);
        let mut b = ForceField::new(fp, 100.0);
        let mut vel: Vec<Vec2> = (0..pos.len())
            .map(|_| {
                use rand::RngExt;
                Vec2::new(g.random::<f64>() - 0.5, g.random::<f64>() - 0.5) * 0.4
            })
            .collect();
        let mut fa = vec![Vec2::ZERO; pos.len()];
        let mut fb = fa.clone();
        a.compute(&pos, &mut fa);
        let dt = 0.01;
        for step in 0..300 {
            // plain drift with a little of the force: large, irregular steps
            let kick = Kick {
                keep: Some(1.0),
                force: 1e-5,
                back: None,
                dt,
            };
            a.advance_and_compute(&mut pos, &mut vel, &mut fa, kick);
            b.compute(&pos, &mut fb);
            let scale = fb.iter().map(|f| f.norm()).fold(1.0, Real::max);
            for (i, (x, y)) in fa.iter().zip(&fb).enumerate() {
                assert!(
                    (*x - *y).norm() <= 1e-11 * scale,
                    "{friction:?}, step {step}, point {i}: {x:?} vs {y:?}"
                );
            }
        }
        assert!(a.nl.builds > 5, "{friction:?}: only {} builds", a.nl.builds);
        assert_eq!(b.nl.builds, 1);
    }
}

#[test]
fn two_largest_displacements_are_exact() {
    use rand::RngExt;
    let pos = config(5, 4, 9, 5.0, false);
    let mut nl = NeighborList::new();
    nl.build(&pos, 9, 0.3, 0.15, 0.0);
    let mut g = rng(8);
    for _ in 0..50 {
        let moved: Vec<Vec2> = pos
            .iter()
            .map(|p| *p + Vec2::new(g.random::<f64>() - 0.5, g.random::<f64>() - 0.5) * 0.1)
            .collect();
        let mut d: Vec<Real> = moved
            .iter()
            .zip(&pos)
            .map(|(a, b)| (*a - *b).norm())
            .collect();
        d.sort_by(|a, b| b.total_cmp(a));
        let (d1, d2) = nl.largest_displacements(&moved);
        assert!((d1 - d[0]).abs() <= 1e-15 && (d2 - d[1]).abs() <= 1e-15);
    }
    let mut bad = pos.clone();
    bad[3].x = Real::NAN;
    assert_eq!(nl.largest_displacements(&bad).0, Real::INFINITY);
    assert!(nl.needs_rebuild(&bad, 0.0, false));
}
