//! Engine benchmark: prints a table. Run with `cargo bench --bench engine` (`-- --quick` for a fast look;
//! `-- --friction` for only the cost per point-step of friction high against zero).
//!
//! Bench scene: N = 50, n = 64, E = 1000, L = 18, friction high, law l0, d_c = 2 l0, k_c = 10 eps,
//! dense at P*l0 = 60. Measures, single-threaded:
//! 1. point-steps/s of FIRE steps (one force evaluation plus one integration step each);
//! 2. wall time and steps for FIRE to take the packing from P*l0 = 50 to 60 at tol 1e-6;
//! 3. point-steps/s at N = 50, 200, 800, 3200 at equal area fraction (the relaxed N = 50 packing
//!    tiled k x k in a box of side k L), so that cost per point can be compared across N;
//! 4. the random placement at N = 50 to 3200 at the bench density: its time against the first
//!    relaxation (P*l0 = 1) that follows it, and the hexatic order of random and lattice starts.

use softgrain::forces::{ForceField, ForceParams};
use softgrain::math::polygon_centroid;
use softgrain::model::placement::{hexatic_order, place};
use softgrain::params::Placement;
use softgrain::protocol::{ProtocolParams, run_replica};
use softgrain::relax::{RelaxContext, RelaxParams, damping_rate, md_step, relax};
use softgrain::{Friction, Packing, PressureLaw, Real, SceneParams, Vec2};
use std::time::Instant;

fn bench_scene() -> SceneParams {
    SceneParams {
        n_membranes: 50,
        n_points: 64,
        r0: 1.0,
        eps_l0: 1000.0,
        box_size: 18.0,
        friction: Friction::High,
        pressure_law: PressureLaw::L0,
        contact_range: 2.0,
        contact_stiffness: 10.0,
        wall_stiffness: 10.0,
        mass: 1.0,
        seed: 1,
        placement: Placement::Random,
        high_fraction: None,
        mixed_rule: softgrain::params::MixedRule::Both,
    }
}

fn ctx(scene: &SceneParams, rp: &RelaxParams, p_l0: Real) -> RelaxContext {
    RelaxContext {
        mass: scene.mass,
        dt_md: md_step(rp.dt_frac, scene.mass, scene.k_max()),
        tol_abs: rp.tol * p_l0,
        gamma: damping_rate(rp, scene.mass, scene.k_max()),
    }
}

/// Relaxed packing at each pressure of `schedule`; returns the last state.
fn prepare(scene: &SceneParams, schedule: Vec<Real>) -> Packing {
    let proto = ProtocolParams {
        schedule: schedule.into(),
        ..Default::default()
    };
    let mut last = None;
    let s = run_replica(scene, &proto, &RelaxParams::default(), |_, p| {
        last = Some(p.clone())
    })
    .unwrap();
    assert!(!s.stop.is_fatal(), "bench preparation failed: {}", s.stop);
    last.unwrap()
}

fn tile(p: &Packing, k: usize) -> Packing {
    let l = p.box_size;
    let mut pos = Vec::with_capacity(p.len() * k * k);
    for i in 0..k {
        for j in 0..k {
            let off = Vec2::new(i as Real * l, j as Real * l);
            pos.extend(p.pos.iter().map(|x| *x + off));
        }
    }
    let mut big = Packing::from_positions(p.n_points, l * k as Real, pos);
    // the memory order a placed scene of this size has
    softgrain::model::placement::sort_membranes_morton(&mut big, 2.0 * bench_scene().r0);
    big
}

/// How many of the candidate `pairs` are closer than the contact range `dc`.
fn pairs_in_range(pairs: &[(u32, u32)], pos: &[Vec2], dc: Real) -> usize {
    pairs
        .iter()
        .filter(|&&(a, b)| (pos[a as usize] - pos[b as usize]).norm2() < dc * dc)
        .count()
}

thread_local! {
    /// Candidate pairs per point in the list at the end of the last `throughput` run.
    static PAIRS_PER_POINT: std::cell::Cell<Real> = const { std::cell::Cell::new(0.0) };
}

/// How the runs of [`throughput`] make a timing.
#[derive(Clone, Copy, PartialEq)]
enum Sample {
    /// The best single run (this shared VM's timings are noisy: the best run is the least
    /// disturbed one).
    BestRun,
    /// All runs together, as one timing: for comparing sizes, so that a small N's timing is not
    /// the luckiest of many short runs against one long run of a large N.
    Pooled,
}

/// FIRE for a fixed number of steps (tolerance 0 so it never stops early), `reps` runs from the
/// same state: point-steps/s (see [`Sample`]), and the list builds of one run.
fn throughput(
    scene: &SceneParams,
    start: &Packing,
    p_l0: Real,
    steps: u64,
    reps: usize,
    fused: bool,
    sample: Sample,
) -> (Real, u64) {
    let rp = RelaxParams {
        tol: 1e-15,
        max_steps: steps,
        ..Default::default()
    };
    let mut best = Real::INFINITY;
    let mut total = 0.0;
    let mut builds = 0;
    for _ in 0..reps {
        let mut pack = start.clone();
        let mut ff = softgrain::protocol::scene_force_field(
            scene,
            ForceParams {
                box_size: pack.box_size,
                ..ForceParams::new(scene, p_l0)
            },
            rp.skin * scene.dc(),
        );
        ff.fused = fused;
        let c = RelaxContext {
            tol_abs: 0.0,
            ..ctx(scene, &rp, p_l0)
        };
        let t = Instant::now();
        let out = relax(&mut pack, &mut ff, &rp, c);
        let dt = t.elapsed().as_secs_f64();
        best = best.min(dt);
        total += dt;
        assert_eq!(out.steps, steps, "{}", out.stop);
        builds = ff.nl.builds;
        // candidates per point: pairs (friction high), terms (friction zero), or both kinds
        let candidates = match scene.friction {
            Friction::High => ff.nl.pairs.len(),
            Friction::Zero => ff.nl.terms.len(),
            Friction::Mixed => ff.nl.terms.len() + ff.nl.hpairs.len(),
        };
        PAIRS_PER_POINT.with(|c| c.set(candidates as Real / start.len() as Real));
        if std::env::var_os("BENCH_DIAG").is_some() {
            // how far back in memory the lower ring of each pair lies (in rings)
            let n = start.n_points as u32;
            let mut h = [0usize; 6];
            for &(a, b) in &ff.nl.pairs {
                let d = b / n - a / n;
                h[match d {
                    0 => 0,
                    1 => 1,
                    2..=8 => 2,
                    9..=64 => 3,
                    65..=512 => 4,
                    _ => 5,
                }] += 1;
            }
            let mut nl = softgrain::forces::neighbors::NeighborList::new();
            let mut ts = vec![];
            for _ in 0..10 {
                let t = Instant::now();
                nl.build(
                    &pack.pos,
                    start.n_points,
                    scene.dc(),
                    rp.skin * scene.dc(),
                    0.0,
                );
                ts.push((t.elapsed().as_secs_f64() / start.len() as Real * 1e9).round());
            }
            eprintln!("list builds, ns per point: {ts:?}");
            let active = pairs_in_range(&ff.nl.pairs, &pack.pos, scene.dc());
            eprintln!(
                "pairs in range per point: {:.3}",
                active as Real / start.len() as Real
            );
            eprintln!("ring distance of pairs 0 / 1 / 2-8 / 9-64 / 65-512 / >512: {h:?}");
            eprintln!(
                "{} points, fused {fused}: {} builds, {} resumes, {} redos in {steps} steps",
                start.len(),
                ff.nl.builds,
                ff.resumes,
                ff.redos
            );
        }
    }
    let point_steps = steps as Real * start.len() as Real;
    match sample {
        Sample::BestRun => (point_steps / best, builds),
        Sample::Pooled => (point_steps * reps as Real / total, builds),
    }
}

/// Memory bandwidth at a working set like the state's (positions, velocities and forces of
/// `points` points): a STREAM-like triad `a = b + s c` over three arrays of `2 points` reals,
/// best of 3, in GB/s. It shows how much of the cost per point at large N is the machine's.
fn triad_gbs(points: usize) -> Real {
    let m = 2 * points;
    let (mut a, b, c) = (vec![0.0; m], vec![1.0; m], vec![2.0; m]);
    let reps = (2e8 / m as Real).ceil() as usize;
    let mut best = Real::INFINITY;
    for _ in 0..3 {
        let t = Instant::now();
        for r in 0..reps {
            let s = 1.0 + r as Real * 1e-9;
            for ((a, b), c) in a.iter_mut().zip(&b).zip(&c) {
                *a = *b + s * *c;
            }
            std::hint::black_box(&mut a);
        }
        best = best.min(t.elapsed().as_secs_f64());
    }
    (24 * m * reps) as Real / best / 1e9
}

/// The random placement at N = 50 k^2 (box k L, the bench density): its best time, the first
/// relaxation (P*l0 = 1) that follows it, and the hexatic order of random and lattice starts.
fn placement_table(scene: &SceneParams, quick: bool) {
    println!();
    println!(
        "| placement (density of the bench scene) | random: place | first relaxation (P*l0 = 1) | place / relaxation | hexatic order random / lattice (mean over seeds) |"
    );
    println!("|---|---|---|---|---|");
    let ks: &[usize] = if quick { &[1] } else { &[1, 2, 4, 8] };
    for &k in ks {
        let sc = SceneParams {
            n_membranes: scene.n_membranes * k * k,
            box_size: scene.box_size * k as Real,
            ..scene.clone()
        };
        let seeds: Vec<u64> = (1..=if quick { 2 } else { 8 }).collect();
        let (mut t_place, mut t_relax) = (Real::INFINITY, Real::INFINITY);
        let (mut psi_r, mut psi_l) = (0.0, 0.0);
        let reach = 1.4 * (2.0 * sc.r0 + sc.dc());
        let centres = |p: &Packing| -> Vec<Vec2> {
            (0..p.n_membranes)
                .map(|m| polygon_centroid(p.membrane(m)))
                .collect()
        };
        for &seed in &seeds {
            let s = SceneParams { seed, ..sc.clone() };
            let t = Instant::now();
            let p = place(&s).expect("the bench density places");
            t_place = t_place.min(t.elapsed().as_secs_f64());
            psi_r += hexatic_order(&centres(&p), reach);
            let l = place(&SceneParams {
                placement: Placement::Lattice,
                ..s.clone()
            })
            .expect("the bench density places");
            psi_l += hexatic_order(&centres(&l), reach);
            if seed <= 2 {
                // the first relaxation with a pressure: P*l0 = 1 from the placement
                let rp = RelaxParams::default();
                let mut pack = p.clone();
                let mut ff = ForceField::new(ForceParams::new(&s, 1.0), rp.skin * s.dc());
                let t = Instant::now();
                let out = relax(&mut pack, &mut ff, &rp, ctx(&s, &rp, 1.0));
                t_relax = t_relax.min(t.elapsed().as_secs_f64());
                assert_eq!(out.stop, softgrain::StopReason::Converged);
            }
        }
        let m = seeds.len() as Real;
        println!(
            "| N = {} | {:.2} ms | {:.0} ms | {:.1e} | {:.2} / {:.2} |",
            sc.n_membranes,
            t_place * 1e3,
            t_relax * 1e3,
            t_place / t_relax,
            psi_r / m,
            psi_l / m
        );
    }
}

/// Point-steps/s of FIRE steps with friction high and friction zero on the same dense state
/// (the bench packing relaxed at P*l0 = 50, stepped at 60), in interleaved rounds (best of each),
/// and candidates per point (pairs for friction high, point-segment and point-point terms for
/// friction zero).
fn friction_table(scene: &SceneParams, quick: bool) {
    let at50 = prepare(scene, (0..=10).map(|k| 5.0 * k as Real).collect());
    let n_steps = if quick { 1000 } else { 5000 };
    let rounds = if quick { 1 } else { 5 };
    // friction mixed: half the membranes frictional, rule both (about a quarter of the
    // contacts in law high)
    let frictions = [
        (Friction::High, None),
        (Friction::Zero, None),
        (Friction::Mixed, Some(0.5)),
    ];
    let mut best = [0.0 as Real; 3];
    let mut ppp = [0.0 as Real; 3];
    for _ in 0..rounds {
        for (i, &(friction, high_fraction)) in frictions.iter().enumerate() {
            let sc = SceneParams {
                friction,
                high_fraction,
                ..scene.clone()
            };
            let (tp, _) = throughput(&sc, &at50, 60.0, n_steps, 1, true, Sample::BestRun);
            best[i] = best[i].max(tp);
            ppp[i] = PAIRS_PER_POINT.with(|c| c.get());
        }
    }
    println!(
        "| friction | point-steps/s (best of {rounds} rounds) | candidates per point (high: pairs, zero: terms, mixed: both) | cost per point-step against high |"
    );
    println!("|---|---|---|---|");
    for (i, (f, hf)) in frictions.iter().enumerate() {
        let f = match hf {
            Some(x) => format!("{f} (high_fraction {x}, rule both)"),
            None => f.to_string(),
        };
        println!(
            "| {f} | {:.3e} | {:.1} | {:.2}x |",
            best[i],
            ppp[i],
            best[0] / best[i]
        );
    }
}

fn main() {
    let quick = std::env::args().any(|a| a == "--quick");
    // `--placement`: only the placement table
    if std::env::args().any(|a| a == "--placement") {
        placement_table(&bench_scene(), quick);
        return;
    }
    // `--friction`: only the table of cost per point-step of both frictions
    if std::env::args().any(|a| a == "--friction") {
        friction_table(&bench_scene(), quick);
        return;
    }
    // `--scaling`: one seed, then only the N-scaling table (full length)
    let scaling_only = std::env::args().any(|a| a == "--scaling");
    let scene = bench_scene();
    // 2. FIRE from 50 to 60 at tol 1e-6, on packings prepared from several seeds. The step count
    // depends on the packing's history and even on rounding (FIRE's restarts are a threshold
    // process): report each seed, the median and the mean, and the time per step, which is what
    // the engine controls.
    let rp = RelaxParams::default();
    let seeds: Vec<u64> = if quick || scaling_only {
        vec![1]
    } else {
        (1..=8).collect()
    };
    let mut rows = Vec::new();
    let mut at50 = None;
    let mut at60 = None;
    // prepare every seed first, then time the relaxations in interleaved rounds (best per seed):
    // a disturbed stretch of this shared VM then hurts one round, not one seed
    let mut prepared = Vec::new();
    for &seed in &seeds {
        let sc = SceneParams {
            seed,
            ..scene.clone()
        };
        let t = Instant::now();
        let p50 = prepare(&sc, (0..=10).map(|k| 5.0 * k as Real).collect());
        eprintln!(
            "seed {seed}: prepared the packing at P*l0 = 50 in {:.1} s",
            t.elapsed().as_secs_f64()
        );
        prepared.push((sc, p50));
    }
    let mut best = vec![Real::INFINITY; seeds.len()];
    let mut results = vec![None; seeds.len()];
    for _round in 0..if quick { 1 } else { 3 } {
        for (i, (sc, p50)) in prepared.iter().enumerate() {
            let mut pack = p50.clone();
            let mut ff = ForceField::new(ForceParams::new(sc, 60.0), rp.skin * sc.dc());
            let t = Instant::now();
            let out = relax(&mut pack, &mut ff, &rp, ctx(sc, &rp, 60.0));
            best[i] = best[i].min(t.elapsed().as_secs_f64());
            assert_eq!(out.stop, softgrain::StopReason::Converged);
            results[i] = Some((out.steps, pack));
        }
    }
    for (i, (sc, p50)) in prepared.into_iter().enumerate() {
        let (steps, fin) = results[i].take().unwrap();
        let comp = fin
            .force
            .iter()
            .map(|f| f.x.abs().max(f.y.abs()))
            .fold(0.0, Real::max);
        rows.push((sc.seed, steps, best[i], comp));
        if at50.is_none() {
            at50 = Some(p50);
            at60 = Some(fin);
        }
    }
    let (at50, at60) = (at50.unwrap(), at60.unwrap());
    println!(
        "| FIRE P*l0 50 -> 60, tol 1e-6 | steps | wall time (best of runs) | us per step | largest force component |"
    );
    println!("|---|---|---|---|---|");
    for (seed, steps, t, comp) in &rows {
        println!(
            "| seed {seed} | {steps} | {t:.3} s | {:.1} | {comp:.2e} |",
            t / *steps as Real * 1e6
        );
    }
    let k = rows.len() as Real;
    let median = |mut v: Vec<Real>| {
        v.sort_by(Real::total_cmp);
        let m = v.len();
        if m % 2 == 1 {
            v[m / 2]
        } else {
            0.5 * (v[m / 2 - 1] + v[m / 2])
        }
    };
    let (steps_all, t_all): (Vec<Real>, Vec<Real>) =
        rows.iter().map(|r| (r.1 as Real, r.2)).unzip();
    let per_step: Vec<Real> = rows.iter().map(|r| r.2 / r.1 as Real * 1e6).collect();
    println!(
        "| median | {:.0} | {:.3} s | {:.1} | |",
        median(steps_all.clone()),
        median(t_all.clone()),
        median(per_step.clone())
    );
    println!(
        "| mean | {:.0} | {:.3} s | {:.1} | |",
        steps_all.iter().sum::<Real>() / k,
        t_all.iter().sum::<Real>() / k,
        per_step.iter().sum::<Real>() / k
    );
    println!();
    println!("| measurement | value |");
    println!("|---|---|");

    // 1. throughput on the dense state (perturbed by starting at 50 with P*l0 = 60: moving).
    let n_steps = if quick { 2000 } else { 10_000 };
    let (tp, builds) = throughput(&scene, &at50, 60.0, n_steps, 3, true, Sample::BestRun);
    println!(
        "| FIRE steps on the bench scene (N = 50): point-steps/s | {tp:.3e} ({builds} list builds in {n_steps} steps) |"
    );

    // 4. time to tolerance against tolerance, for each relaxer (P*l0 50 -> 60, seed 1 packing)
    let tols: &[f64] = match (scaling_only, quick) {
        (true, _) => &[],
        (false, true) => &[1e-4, 1e-6],
        (false, false) => &[1e-4, 1e-5, 1e-6, 1e-7, 1e-8],
    };
    println!();
    println!("| relaxer | tol | steps | wall time | stop |");
    println!("|---|---|---|---|---|");
    for method in [softgrain::Method::Fire, softgrain::Method::Damped] {
        for &tol in tols {
            let rp = RelaxParams {
                method,
                tol,
                max_steps: 2_000_000,
                ..Default::default()
            };
            let mut pack = at50.clone();
            let mut ff = ForceField::new(ForceParams::new(&scene, 60.0), rp.skin * scene.dc());
            let t = Instant::now();
            let out = relax(&mut pack, &mut ff, &rp, ctx(&scene, &rp, 60.0));
            println!(
                "| {method} | {tol:e} | {} | {:.3} s | {} |",
                out.steps,
                t.elapsed().as_secs_f64(),
                out.stop.name()
            );
        }
    }

    // 5. cost of recording each observable on the dense packing, in units of one FIRE step
    if !scaling_only {
        let mut ff = ForceField::new(ForceParams::new(&scene, 60.0), rp.skin * scene.dc());
        let mut f = vec![Vec2::ZERO; at60.len()];
        let reps = if quick { 20 } else { 200 };
        let time = |f: &mut dyn FnMut()| {
            let t = Instant::now();
            for _ in 0..reps {
                f();
            }
            t.elapsed().as_secs_f64() / reps as f64
        };
        // warm up: the first call builds the Verlet list
        ff.compute(&at60.pos, &mut f);
        let in_range = pairs_in_range(&ff.nl.pairs, &at60.pos, scene.dc());
        println!();
        println!(
            "Dense packing (N = 50): {} points, {} candidate pairs in the Verlet list, {} in contact range.",
            at60.len(),
            ff.nl.pairs.len(),
            in_range
        );
        let step = time(&mut || ff.compute(&at60.pos, &mut f));
        let pairs = time(&mut || {
            std::hint::black_box(ff.pair_forces(&at60.pos));
        });
        let energy = time(&mut || {
            std::hint::black_box(ff.energy(&at60.pos));
        });
        let build = time(&mut || {
            let reach = scene.dc();
            ff.nl
                .build(&at60.pos, scene.n_points, reach, rp.skin * scene.dc(), 0.0);
        });
        let tangle = time(&mut || {
            std::hint::black_box(softgrain::topology::find_tangle(&at60));
        });
        let mut packed = at60.clone();
        ff.compute(&packed.pos, &mut packed.force);
        let all = time(&mut || {
            std::hint::black_box(softgrain::observables::observe(
                &scene, &packed, &mut ff, 60.0,
            ));
        });
        println!();
        println!("| recorded per step (N = 50, n = 64, dense) | time | in force evaluations |");
        println!("|---|---|---|");
        for (name, t) in [
            ("one force evaluation", step),
            ("contact forces per membrane pair", pairs),
            ("energy", energy),
            ("one Verlet list build (cell list + pair search)", build),
            ("tangle check", tangle),
            ("all observables (observe)", all),
        ] {
            println!("| {name} | {:.1} us | {:.1} |", t * 1e6, t / step);
        }
    }

    if !scaling_only {
        placement_table(&scene, quick);
    }

    // 3. scaling with N at equal area fraction: the N = 50 packing relaxed at P*l0 = 50, tiled
    // k x k in a box of side k L and relaxed again at 50 (to 1e-3, or 15000 steps), then stepped with FIRE at
    // P*l0 = 60 as the throughput row above: every N runs the same dynamics, in motion, with its
    // list rebuilds.
    println!();
    println!(
        "| N | points | point-steps/s (best) | ns per point-step (best / median of rounds) | relative to the first row (best / median) | ns as separate passes (best / median) | list builds | candidate pairs per point | memory triad at this size |"
    );
    println!("|---|---|---|---|---|---|---|---|---|");
    // `BENCH_TILES=1,8` restricts the table to those tilings (for profiling one size)
    let sizes: Vec<usize> = match std::env::var("BENCH_TILES") {
        Ok(v) => v
            .split(',')
            .map(|k| {
                k.trim()
                    .parse()
                    .expect("BENCH_TILES: tile factors like 1,8")
            })
            .collect(),
        Err(_) => vec![1, 2, 4, 8],
    };
    let cases: Vec<(SceneParams, Packing)> = sizes
        .iter()
        .map(|&k| {
            let s = SceneParams {
                n_membranes: 50 * k * k,
                box_size: scene.box_size * k as Real,
                ..scene.clone()
            };
            let mut big = tile(&at50, k);
            if k > 1 {
                // the seams between tiles (walls in the N = 50 box, membranes here) are not in
                // balance: relax the tiling at P*l0 = 50 first, so that every N starts from a
                // packing in balance at 50, as the N = 50 row does
                let rp = RelaxParams {
                    tol: 1e-3,
                    max_steps: 15_000,
                    ..Default::default()
                };
                let mut ff = ForceField::new(ForceParams::new(&s, 50.0), rp.skin * s.dc());
                let t = Instant::now();
                let out = relax(&mut big, &mut ff, &rp, ctx(&s, &rp, 50.0));
                eprintln!(
                    "N = {}: tiling relaxed at P*l0 = 50 ({}, {} steps, residual {:.2e}) in {:.1} s",
                    s.n_membranes,
                    out.stop,
                    out.steps,
                    out.residual,
                    t.elapsed().as_secs_f64()
                );
                assert!(!out.stop.is_fatal(), "{}", out.stop);
                big.vel.iter_mut().for_each(|v| *v = Vec2::ZERO);
            }
            (s, big)
        })
        .collect();
    // Every N takes the same steps of the same dynamics (the first SCALING_STEPS after the
    // jump to 60, with the list rebuilds they need), repeated for small N so that each timing
    // covers at least 4e6 point-steps (all repeats in one timing: see `Sample::Pooled`);
    // interleaved rounds, best and median over rounds per size and kind of step. (Running a
    // fixed number of point-steps instead would compare the violent first steps at N = 3200
    // with the calm late ones at N = 50.)
    const SCALING_STEPS: u64 = 250;
    let mut sweep_ns = vec![Vec::new(); cases.len()];
    let mut passes_ns = vec![Vec::new(); cases.len()];
    let mut builds = vec![0u64; cases.len()];
    let mut pairs = vec![0.0 as Real; cases.len()];
    // `BENCH_ROUNDS=K` overrides the number of rounds (to profile the timed steps)
    let rounds = std::env::var("BENCH_ROUNDS")
        .map(|v| v.parse().expect("BENCH_ROUNDS: a count"))
        .unwrap_or(if quick { 1 } else { 5 });
    for _round in 0..rounds {
        for (i, (s, big)) in cases.iter().enumerate() {
            let reps = (4e6 / (big.len() as Real * SCALING_STEPS as Real)).ceil() as usize;
            let (tp, b) = throughput(s, big, 60.0, SCALING_STEPS, reps, true, Sample::Pooled);
            sweep_ns[i].push(1e9 / tp);
            builds[i] = b;
            pairs[i] = PAIRS_PER_POINT.with(|c| c.get());
            // `BENCH_NO_PASSES=1` skips the separate passes (to profile the sweep alone)
            if std::env::var_os("BENCH_NO_PASSES").is_none() {
                let (tp, _) = throughput(s, big, 60.0, SCALING_STEPS, reps, false, Sample::Pooled);
                passes_ns[i].push(1e9 / tp);
            }
        }
    }
    let best = |v: &[Real]| v.iter().copied().fold(Real::NAN, Real::min);
    let median = |v: &[Real]| {
        let mut v = v.to_vec();
        v.sort_by(Real::total_cmp);
        if v.is_empty() {
            Real::NAN
        } else {
            0.5 * (v[(v.len() - 1) / 2] + v[v.len() / 2])
        }
    };
    let (base_best, base_median) = (best(&sweep_ns[0]), median(&sweep_ns[0]));
    for (i, (s, big)) in cases.iter().enumerate() {
        let b = best(&sweep_ns[i]);
        let m = median(&sweep_ns[i]);
        println!(
            "| {} | {} | {:.3e} | {:.2} / {:.2} | {:.2} / {:.2} | {:.2} / {:.2} | {} in {} steps | {:.2} | {:.0} GB/s |",
            s.n_membranes,
            big.len(),
            1e9 / b,
            b,
            m,
            b / base_best,
            m / base_median,
            best(&passes_ns[i]),
            median(&passes_ns[i]),
            builds[i],
            SCALING_STEPS,
            pairs[i],
            triad_gbs(big.len())
        );
    }
}
