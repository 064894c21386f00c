//! The candidate-pair search finds exactly the brute-force pair set, and the skin criterion
//! never lets an interacting pair escape the list (property tests over random configurations,
//! including stretched membranes, points near walls and on cell borders).

use crate::common;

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
    fn pairs_are_keyed_by_their_higher_point_with_a_valid_finalisation_schedule(seed in 0u64..1_000_000, n_mem in 1usize..14, n in 3usize..24, reach in 0.05f64..0.6) {
        let pos = config(seed, n_mem, n, 6.0, false);
        let mut nl = NeighborList::new();
        nl.build(&pos, n, reach, 0.5 * reach, 0.0);
        // per-ring ranges of pairs: b on ring r, a on an earlier ring, sorted by b
        prop_assert_eq!(nl.ring_pairs.len(), n_mem + 1);
        prop_assert_eq!(nl.ring_pairs[n_mem] as usize, nl.pairs.len());
        let mut last_b = 0;
        for r in 0..n_mem {
            for &(a, b) in &nl.pairs[nl.ring_pairs[r] as usize..nl.ring_pairs[r + 1] as usize] {
                prop_assert_eq!(b as usize / n, r);
                prop_assert!((a as usize) / n < r);
                prop_assert!(b >= last_b);
                last_b = b;
            }
        }
        // every ring is finalised exactly once, after every ring it has a pair with
        let mut at = vec![usize::MAX; n_mem];
        for r in 0..n_mem {
            for &q in &nl.fin_rings[nl.fin_start[r] as usize..nl.fin_start[r + 1] as usize] {
                prop_assert_eq!(at[q as usize], usize::MAX, "ring {} finalised twice", q);
                at[q as usize] = r;
            }
        }
        for (q, &r) in at.iter().enumerate() {
            prop_assert!(r != usize::MAX && r >= q, "ring {} finalised at {}", q, r);
        }
        for &(a, b) in &nl.pairs {
            prop_assert!(at[a as usize / n] >= b as usize / n);
            prop_assert!(at[b as usize / n] >= b as usize / n);
        }
    }

    /// Friction `zero`'s terms: built from the pairs within `d_c + l_max + skin`, they hold
    /// every point-segment and point-point term within `d_c` after any moves that leave the
    /// skin criterion unmet, however much the moves stretch the springs (no rebuild for
    /// stretching). With friction `mixed`'s flags (`mixed`), the pairs of two frictional
    /// membranes within `d_c` are in the law-high pairs instead, and give no terms.
    #[test]
    fn zero_friction_terms_keep_every_term_in_range_while_the_skin_holds(seed in 0u64..1_000_000, n_mem in 2usize..9, n in 3usize..18, frac in 0.0f64..1.2, stretch in 1.0f64..1.6, mixed: bool) {
        use softgrain::forces::terms::{RingIndex, point_term, segment_term};
        let pos = config(seed, n_mem, n, 5.0, false);
        let (dc, skin) = (0.3, 0.15);
        let ri = RingIndex::new(n);
        let lmax = (0..pos.len()).map(|i| (pos[ri.next(i)] - pos[i]).norm()).fold(0.0, Real::max);
        let mut nl = NeighborList::new();
        nl.build(&pos, n, dc + lmax, skin, lmax);
        let flags: Vec<bool> = (0..n_mem).map(|k| mixed && (seed >> k) & 1 == 1).collect();
        let laws = softgrain::forces::MixedLaws::Membranes { flags: flags.clone(), either: false };
        nl.build_terms(&pos, n, dc + skin, mixed.then_some(&laws));
        let high = |p: usize, s: usize| flags[p / n] && flags[s / n];
        // stretch every membrane about its first point, then shift membranes 2k and 2k + 1
        // towards each other, the two moves together by frac * skin / 2 per point
        let centroid = |k: usize| {
            pos[k * n..(k + 1) * n].iter().fold(Vec2::ZERO, |a, &p| a + p) * (1.0 / n as Real)
        };
        let dirs: Vec<Vec2> = (0..n_mem)
            .map(|k| {
                let other = if k % 2 == 0 { k + 1 } else { k - 1 };
                if other >= n_mem {
                    return Vec2::ZERO;
                }
                let d = centroid(other) - centroid(k);
                d * (1.0 / d.norm().max(1e-12))
            })
            .collect();
        let mut moved = pos.clone();
        for ring in moved.chunks_mut(n) {
            let c = ring[0];
            for p in ring.iter_mut() {
                let d = *p - c;
                let s = (frac * 0.25 * skin / d.norm().max(1e-12)).min(stretch - 1.0);
                *p = c + d * (1.0 + s);
            }
        }
        for (i, (p, q)) in moved.iter_mut().zip(&pos).enumerate() {
            let left = frac * 0.5 * skin - (*p - *q).norm();
            if left > 0.0 {
                *p += dirs[i / n] * left;
            }
        }
        if !nl.needs_rebuild(&moved, 0.0, false) {
            let mut have = nl.terms.clone();
            have.sort_unstable();
            prop_assert!(have.iter().all(|t| !high(t[0] as usize, t[1] as usize)));
            prop_assert!(mixed || nl.hpairs.is_empty());
            for p in 0..moved.len() {
                for s in 0..moved.len() {
                    if p / n == s / n {
                        continue;
                    }
                    if high(p, s) {
                        if p < s && point_term(moved[p], moved[s], dc, 1.0).is_some() {
                            let t = (p as u32, s as u32);
                            prop_assert!(nl.hpairs.contains(&t), "law-high pair {:?} in range but not in the list", t);
                        }
                        continue;
                    }
                    let q = ri.next(s);
                    if segment_term(moved[p], moved[s], moved[q], dc, 1.0).is_some() {
                        let t = [p as u32, s as u32, q as u32];
                        prop_assert!(have.binary_search(&t).is_ok(), "segment term {:?} in range but not in the list", t);
                    }
                    if p < s && point_term(moved[p], moved[s], dc, 1.0).is_some() {
                        let t = [p as u32, s as u32, s as u32];
                        prop_assert!(have.binary_search(&t).is_ok(), "point term {:?} in range but not in the list", t);
                    }
                }
            }
        } else {
            prop_assert!(frac > 0.0);
        }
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

#[test]
fn single_sweep_equals_kick_then_compute_bit_for_bit() {
    // The fused step (kick, ring forces, contacts and reductions ring by ring) against the same
    // kick as a plain loop followed by `compute` and `stats` on a copy of the force field: with
    // the same list (no rebuild in either), forces, positions, velocities and FIRE's reductions
    // must be identical, for both frictions and both laws, on every instruction set, through
    // steps where the sweep stops and resumes or redoes the step.
    use softgrain::forces::Isa;
    use softgrain::{ForceField, ForceParams, Friction, PressureLaw, SceneParams};
    // the first component whose bits differ, if any
    let differ = |a: &[Vec2], b: &[Vec2]| {
        a.iter()
            .zip(b)
            .position(|(p, q)| p.x.to_bits() != q.x.to_bits() || p.y.to_bits() != q.y.to_bits())
    };
    for friction in [Friction::High, Friction::Zero] {
        for law in [PressureLaw::L0, PressureLaw::Area] {
            for isa in Isa::available() {
                let n = 15;
                let mut g = rng(5);
                let mut pos = Vec::new();
                for k in 0..9 {
                    let c = Vec2::new(1.8 + 2.9 * (k % 3) as Real, 1.8 + 2.9 * (k / 3) as Real);
                    pos.extend(wobbly_ring(c, 1.45, n, 0.03, &mut g));
                }
                let scene = SceneParams {
                    n_points: n,
                    friction,
                    pressure_law: law,
                    contact_range: 1.0,
                    box_size: 9.5,
                    ..Default::default()
                };
                let fp = ForceParams::new(&scene, 10.0);
                let mut a = ForceField::new(fp, 0.3 * fp.dc);
                a.set_isa(isa);
                let mut vel: Vec<Vec2> = (0..pos.len())
                    .map(|_| {
                        use rand::RngExt;
                        Vec2::new(g.random::<f64>() - 0.5, g.random::<f64>() - 0.5) * 0.3
                    })
                    .collect();
                let mut force = vec![Vec2::ZERO; pos.len()];
                a.compute(&pos, &mut force);
                let (mut compared, mut resumed) = (0, 0);
                for step in 0..200 {
                    // back and forth (velocities reversed every 10 steps), so that the exact
                    // displacements stay well below the summed step bound: sweeps stop, check
                    // the list and resume
                    let keep = if step % 10 == 9 { -1.0 } else { 0.99 };
                    let kick = Kick {
                        keep: Some(keep),
                        force: 1e-5,
                        back: (step % 7 == 3).then_some(-0.002),
                        dt: 0.01,
                    };
                    let mut b = a.clone();
                    let (mut pb, mut vb, mut fb) = (pos.clone(), vel.clone(), force.clone());
                    let (builds, resumes) = (a.nl.builds, a.resumes);
                    let st = a.advance_and_compute(&mut pos, &mut vel, &mut force, kick);
                    let this_resumed = a.resumes > resumes;
                    for ((x, v), f) in pb.iter_mut().zip(&mut vb).zip(&fb) {
                        let vn = *v * keep + *f * 1e-5;
                        *x += match kick.back {
                            Some(k) => *v * k + vn * 0.01,
                            None => vn * 0.01,
                        };
                        *v = vn;
                    }
                    b.compute(&pb, &mut fb);
                    if a.nl.builds == builds && b.nl.builds == builds {
                        let ctx = format!("{friction:?}, {law:?}, {isa:?}, step {step}");
                        assert_eq!(
                            differ(&pos, &pb),
                            None,
                            "positions differ at that point, {ctx}"
                        );
                        assert_eq!(
                            differ(&vel, &vb),
                            None,
                            "velocities differ at that point, {ctx}"
                        );
                        assert_eq!(
                            differ(&force, &fb),
                            None,
                            "forces differ at that point, {ctx}"
                        );
                        assert_eq!(st, b.stats(&fb, &vb), "reductions, {ctx}");
                        assert_eq!(a.walls, b.walls, "walls, {ctx}");
                        compared += 1;
                        resumed += usize::from(this_resumed);
                    }
                }
                let ctx = format!("{friction:?}, {law:?}, {isa:?}");
                assert!(
                    compared > 100 && resumed >= 3 && a.redos >= 2,
                    "{ctx}: {compared} steps compared, {resumed} of them resumed, {} redone",
                    a.redos
                );
            }
        }
    }
}
