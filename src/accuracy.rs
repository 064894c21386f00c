//! Speed against error (`softgrain accuracy`): every numerical knob gets a measured price.
//!
//! For a reference scene (default: 16 membranes of 32 points, E = 300, friction high, law l0,
//! P*l0 = 0..30), each knob is varied with the others at their defaults: the relaxer (FIRE,
//! damped Verlet), the MD step fraction, FIRE's largest step, the tolerance, the contact stiffness
//! ratio and the number of points per membrane n (at fixed physics: E, the pressure P and d_c
//! are held fixed, so the P*l0 schedule scales with l0 = 2 r0 sin(pi/n)).
//!
//! A dense packing remembers its path: two runs whose relaxations differ at the 1e-7 level can
//! end in different, equally valid packings (one contact made or not, a membrane slipped or
//! not), and comparing those measures the ensemble's spread, not the numerics. So every
//! relaxation knob and k_c is measured on the same step: each seed is taken through the schedule
//! but its last pressure by the tight reference (tol 1e-10, dt_frac 0.05), and from that one
//! state every variant relaxes to the last pressure; its error is against the tight relaxation
//! from the same state (for k_c, against the stiffest k_c), its cost that one relaxation. The
//! discretisation n has no shared state: each n runs the whole schedule and is compared with
//! the largest n, seed by seed, so its errors include the spread of the ensemble.
//!
//! Errors: relative for F_w, porosity, mean area and mean contact force, absolute for Z, and
//! the two-sample KS distance between P(f/<f>) and the reference's. Cost is point-steps and wall
//! time. Runs go in parallel (one per thread), each deterministic.

use crate::io::schema::Cat;
use crate::model::Packing;
use crate::params::{Friction, Method, PressureLaw, ProtocolParams, RelaxParams, SceneParams};
use crate::protocol::{StepRecord, relax_from, run_replica};
use rayon::prelude::*;
use std::time::Instant;

crate::table! {
    /// The accuracy table (`accuracy.parquet`): one measured variant per row.
    pub struct Accuracy / AccuracyRow ("accuracy", "one row per knob value and seed") {
        /// The numerical knob varied (`numerics` for the shared reference).
        knob: Cat = "category" in KNOBS,
        /// Its value (for `method`: the relaxer's place in the list of methods, 0 fire, 1 damped).
        value: f64 = "1",
        /// The variant as text.
        label: String = "text",
        /// Placement seed.
        seed: i64 = "seed",
        /// How the run ended.
        stop: String = "text",
        /// Relaxations that ran out of steps.
        unconverged: i32 = "count",
        /// F_w at the last inflation record.
        f_wall: f64 = "F",
        /// Porosity at the last inflation record.
        porosity: f64 = "1",
        /// Z at the last inflation record.
        z: f64 = "contacts/membrane",
        /// Mean membrane area at the last inflation record.
        area_mean: f64 = "r0^2",
        /// Mean contact force at the last inflation record.
        f_contact_mean: f64 = "F",
        /// Relative error of F_w against the reference.
        err_f_wall: f64 = "relative",
        /// Relative error of the porosity.
        err_porosity: f64 = "relative",
        /// Absolute error of Z.
        err_z: f64 = "contacts/membrane",
        /// Relative error of the mean area.
        err_area: f64 = "relative",
        /// Relative error of the mean contact force.
        err_f_contact: f64 = "relative",
        /// Two-sample KS distance between P(f/<f>) and the reference's.
        ks_pf: f64 = "1",
        /// Integration steps times points.
        point_steps: i64 = "count",
        /// Force evaluations (one per integration step) per pressure step relaxed: the whole
        /// schedule's for the `n_points` variants, the last step's for the others.
        evals_per_pressure: f64 = "count",
        /// Wall-clock seconds (timing).
        wall_time_s: f64 = "s",
    }
}

/// The knobs the study varies (`numerics` is the shared reference of the relaxation knobs).
pub const KNOBS: &[&str] = &[
    "numerics",
    "method",
    "dt_frac",
    "fire_dt_max",
    "tol",
    "contact_stiffness",
    "n_points",
];

/// The default reference scene.
pub fn default_scene() -> (SceneParams, ProtocolParams) {
    let s = SceneParams {
        n_membranes: 16,
        n_points: 32,
        box_size: 9.5,
        eps_l0: 300.0,
        friction: Friction::High,
        pressure_law: PressureLaw::L0,
        ..Default::default()
    };
    let p = ProtocolParams {
        schedule: (0..=6).map(|k| 5.0 * k as f64).collect(),
        ..Default::default()
    };
    (s, p)
}

struct Job {
    knob: &'static str,
    value: f64,
    label: String,
    reference: bool,
    /// Relaxes the last step from the shared state (false: runs the whole schedule).
    restart: bool,
    scene: SceneParams,
    relax: RelaxParams,
    /// Schedule of P*l0 (scaled with l0 for the n knob, so that the pressure P is fixed).
    protocol: ProtocolParams,
}

struct Outcome {
    last: Option<StepRecord>,
    stop: String,
    unconverged: u32,
    point_steps: u64,
    /// Force evaluations (one per integration step) and the pressure steps they relaxed.
    evals: u64,
    pressures: u32,
    wall_s: f64,
}

impl Outcome {
    fn evals_per_pressure(&self) -> f64 {
        if self.pressures == 0 {
            f64::NAN
        } else {
            self.evals as f64 / f64::from(self.pressures)
        }
    }
}

/// The last step only, from `start`.
fn simulate_from(scene: &SceneParams, rp: &RelaxParams, start: &Packing, p_l0: f64) -> Outcome {
    let t = Instant::now();
    let mut pack = start.clone();
    let r = relax_from(scene, rp, &mut pack, p_l0);
    let wall_s = t.elapsed().as_secs_f64();
    match r {
        Ok(rec) => Outcome {
            stop: rec.stop.name().to_string(),
            unconverged: u32::from(rec.stop == crate::StopReason::MaxSteps),
            point_steps: rec.relax_steps * scene.n_total() as u64,
            evals: rec.relax_steps,
            pressures: 1,
            wall_s,
            last: Some(rec),
        },
        Err(e) => Outcome {
            last: None,
            stop: e.to_string(),
            unconverged: 0,
            point_steps: 0,
            evals: 0,
            pressures: 0,
            wall_s,
        },
    }
}

/// The state every restarted variant starts from: the schedule but its last pressure, relaxed
/// by `tight` (the placement when the schedule has one pressure).
fn shared_start(
    scene: &SceneParams,
    proto: &ProtocolParams,
    tight: &RelaxParams,
) -> Option<Packing> {
    let n = proto.schedule.len();
    if n < 2 {
        return crate::model::placement::place(scene).ok();
    }
    let head = ProtocolParams {
        schedule: proto.schedule[..n - 1].into(),
        compress: None,
        ..proto.clone()
    };
    let mut last = None;
    let s = run_replica(scene, &head, tight, |_, p| last = Some(p.clone())).ok()?;
    (!s.stop.is_fatal()).then_some(last).flatten()
}

fn simulate(scene: &SceneParams, proto: &ProtocolParams, rp: &RelaxParams) -> Outcome {
    let t = Instant::now();
    let mut last = None;
    let mut pressures = 0;
    let r = run_replica(scene, proto, rp, |rec, _| {
        if rec.stage == crate::Stage::Inflate {
            last = Some(rec.clone());
            pressures += 1;
        }
    });
    let wall_s = t.elapsed().as_secs_f64();
    match r {
        Ok(s) => Outcome {
            last,
            stop: s.stop.name().to_string(),
            unconverged: s.n_unconverged,
            point_steps: s.point_steps,
            evals: s.total_steps,
            pressures,
            wall_s,
        },
        Err(e) => Outcome {
            last: None,
            stop: e.to_string(),
            unconverged: 0,
            point_steps: 0,
            evals: 0,
            pressures: 0,
            wall_s,
        },
    }
}

/// Two-sample KS distance.
pub fn ks_two_sample(a: &[f64], b: &[f64]) -> f64 {
    if a.is_empty() || b.is_empty() {
        return f64::NAN;
    }
    let mut a = a.to_vec();
    let mut b = b.to_vec();
    a.sort_by(f64::total_cmp);
    b.sort_by(f64::total_cmp);
    let (mut i, mut j, mut d) = (0usize, 0usize, 0f64);
    while i < a.len() && j < b.len() {
        let x = a[i].min(b[j]);
        while i < a.len() && a[i] <= x {
            i += 1;
        }
        while j < b.len() && b[j] <= x {
            j += 1;
        }
        d = d.max((i as f64 / a.len() as f64 - j as f64 / b.len() as f64).abs());
    }
    d
}

fn normalised_forces(r: &StepRecord) -> Vec<f64> {
    let f: Vec<f64> = r
        .obs
        .contacts
        .iter()
        .map(|c| c.f)
        .filter(|f| *f > 0.0)
        .collect();
    let m = f.iter().sum::<f64>() / f.len().max(1) as f64;
    f.iter().map(|x| x / m).collect()
}

/// Advances a meter by one when dropped (at every return of a run).
struct Tick<'a>(&'a crate::progress::Meter);

impl Drop for Tick<'_> {
    fn drop(&mut self) {
        self.0.inc(1);
    }
}

/// Runs every variant for every seed; `quick` uses fewer values; `meter` advances by one per
/// shared start and per run.
pub fn accuracy(
    scene: &SceneParams,
    proto: &ProtocolParams,
    base: &RelaxParams,
    seeds: &[u64],
    quick: bool,
    meter: &crate::progress::Meter,
) -> Vec<AccuracyRow> {
    let tight = RelaxParams {
        tol: 1e-10,
        dt_frac: 0.05,
        ..base.clone()
    };
    let mut jobs: Vec<Job> = Vec::new();
    let mut push = |knob: &'static str,
                    value: f64,
                    label: String,
                    reference: bool,
                    s: SceneParams,
                    relax: RelaxParams| {
        let restart = knob != "n_points";
        // fixed physics across n: E (tension per strain), P (force per length), d_c (length);
        // the schedule is in P*l0, so it scales with l0
        let k = s.l0() / scene.l0();
        let protocol = ProtocolParams {
            schedule: proto.schedule.iter().map(|p| p * k).collect(),
            ..proto.clone()
        };
        jobs.push(Job {
            knob,
            value,
            label,
            reference,
            restart,
            scene: s,
            relax,
            protocol,
        });
    };
    // numerics share one reference
    push(
        "numerics",
        0.0,
        "reference tol 1e-10 dt_frac 0.05".into(),
        true,
        scene.clone(),
        tight.clone(),
    );
    // every relaxer, by construction
    for (i, &m) in Method::ALL.iter().enumerate() {
        push(
            "method",
            i as f64,
            m.to_string(),
            false,
            scene.clone(),
            RelaxParams {
                method: m,
                ..base.clone()
            },
        );
    }
    let dts: &[f64] = if quick {
        &[0.05, 0.2]
    } else {
        &[0.05, 0.1, 0.2, 0.3]
    };
    for &d in dts {
        push(
            "dt_frac",
            d,
            format!("dt_frac {d}"),
            false,
            scene.clone(),
            RelaxParams {
                dt_frac: d,
                ..base.clone()
            },
        );
    }
    let fdm: &[f64] = if quick { &[5.0] } else { &[2.0, 5.0, 10.0] };
    for &d in fdm {
        push(
            "fire_dt_max",
            d,
            format!("fire_dt_max {d}"),
            false,
            scene.clone(),
            RelaxParams {
                fire_dt_max: d,
                ..base.clone()
            },
        );
    }
    let tols: &[f64] = if quick {
        &[1e-4, 1e-6]
    } else {
        &[1e-3, 1e-4, 1e-5, 1e-6, 1e-7, 1e-8]
    };
    for &t in tols {
        push(
            "tol",
            t,
            format!("tol {t:e}"),
            false,
            scene.clone(),
            RelaxParams {
                tol: t,
                ..base.clone()
            },
        );
    }
    // contact stiffness: physics changes; converges to the hard-contact limit
    let kcs: &[f64] = if quick {
        &[3.0, 10.0]
    } else {
        &[3.0, 10.0, 30.0]
    };
    let kc_ref = 100.0;
    push(
        "contact_stiffness",
        kc_ref,
        format!("reference k_c = {kc_ref} eps"),
        true,
        SceneParams {
            contact_stiffness: kc_ref,
            wall_stiffness: kc_ref,
            ..scene.clone()
        },
        tight.clone(),
    );
    for &k in kcs {
        push(
            "contact_stiffness",
            k,
            format!("k_c = {k} eps"),
            false,
            SceneParams {
                contact_stiffness: k,
                wall_stiffness: k,
                ..scene.clone()
            },
            base.clone(),
        );
    }
    // n at fixed physics: d_c fixed in units of r0
    let dc = scene.dc();
    let at_n = |n: usize| {
        let mut s = SceneParams {
            n_points: n,
            ..scene.clone()
        };
        s.contact_range = dc / s.l0();
        s
    };
    let n_ref = scene.n_points * 4;
    push(
        "n_points",
        n_ref as f64,
        format!("reference n = {n_ref}"),
        true,
        at_n(n_ref),
        tight.clone(),
    );
    let ns: Vec<usize> = if quick {
        vec![scene.n_points / 2, scene.n_points]
    } else {
        vec![scene.n_points / 2, scene.n_points, scene.n_points * 2]
    };
    for n in ns {
        push(
            "n_points",
            n as f64,
            format!("n = {n}"),
            false,
            at_n(n),
            base.clone(),
        );
    }
    meter.set_total((seeds.len() * (1 + jobs.len())) as u64);
    let starts: Vec<Option<Packing>> = seeds
        .par_iter()
        .with_max_len(1)
        .map(|&seed| {
            let s = shared_start(
                &SceneParams {
                    seed,
                    ..scene.clone()
                },
                proto,
                &tight,
            );
            meter.inc(1);
            s
        })
        .collect();
    let p_last = proto.schedule[proto.schedule.len() - 1];
    let work: Vec<(usize, u64)> = (0..jobs.len())
        .flat_map(|j| seeds.iter().map(move |&s| (j, s)))
        .collect();
    let results: Vec<Outcome> = work
        .par_iter()
        .with_max_len(1)
        .map(|&(j, seed)| {
            let job = &jobs[j];
            let sc = SceneParams {
                seed,
                ..job.scene.clone()
            };
            let _done = Tick(meter);
            if !job.restart {
                return simulate(&sc, &job.protocol, &job.relax);
            }
            let k = seeds
                .iter()
                .position(|&s| s == seed)
                .expect("a seed of the study");
            match &starts[k] {
                Some(start) => simulate_from(&sc, &job.relax, start, p_last),
                None => Outcome {
                    last: None,
                    stop: "no shared start (the reference run failed before the last pressure)"
                        .into(),
                    unconverged: 0,
                    point_steps: 0,
                    evals: 0,
                    pressures: 0,
                    wall_s: 0.0,
                },
            }
        })
        .collect();
    let find = |knob: &str, seed: u64| -> Option<&Outcome> {
        let refknob = match knob {
            "contact_stiffness" | "n_points" => knob,
            _ => "numerics",
        };
        work.iter()
            .zip(&results)
            .find(|((j, s), _)| jobs[*j].reference && jobs[*j].knob == refknob && *s == seed)
            .map(|(_, o)| o)
    };
    let mut rows = Vec::new();
    for ((j, seed), o) in work.iter().zip(&results) {
        let job = &jobs[*j];
        let reference = find(job.knob, *seed).and_then(|r| r.last.as_ref());
        let (Some(last), Some(rf)) = (o.last.as_ref(), reference) else {
            rows.push(AccuracyRow {
                knob: Cat::from(job.knob),
                value: job.value,
                label: job.label.clone(),
                seed: *seed as i64,
                stop: o.stop.clone(),
                unconverged: o.unconverged as i32,
                f_wall: f64::NAN,
                porosity: f64::NAN,
                z: f64::NAN,
                area_mean: f64::NAN,
                f_contact_mean: f64::NAN,
                err_f_wall: f64::NAN,
                err_porosity: f64::NAN,
                err_z: f64::NAN,
                err_area: f64::NAN,
                err_f_contact: f64::NAN,
                ks_pf: f64::NAN,
                point_steps: o.point_steps as i64,
                evals_per_pressure: o.evals_per_pressure(),
                wall_time_s: o.wall_s,
            });
            continue;
        };
        let rel = |a: f64, b: f64| (a - b).abs() / b.abs().max(1e-300);
        let (a, b) = (&last.obs, &rf.obs);
        rows.push(AccuracyRow {
            knob: Cat::from(job.knob),
            value: job.value,
            label: job.label.clone(),
            seed: *seed as i64,
            stop: o.stop.clone(),
            unconverged: o.unconverged as i32,
            f_wall: a.f_wall,
            porosity: a.porosity,
            z: a.z,
            area_mean: a.area_mean,
            f_contact_mean: a.f_contact_mean,
            err_f_wall: rel(a.f_wall, b.f_wall),
            err_porosity: rel(a.porosity, b.porosity),
            err_z: (a.z - b.z).abs(),
            err_area: rel(a.area_mean, b.area_mean),
            err_f_contact: rel(a.f_contact_mean, b.f_contact_mean),
            ks_pf: ks_two_sample(&normalised_forces(last), &normalised_forces(rf)),
            point_steps: o.point_steps as i64,
            evals_per_pressure: o.evals_per_pressure(),
            wall_time_s: o.wall_s,
        });
    }
    rows
}

/// The mean over seeds of one variant (one knob value).
#[derive(Clone, Debug, PartialEq)]
pub struct VariantSummary {
    /// The knob.
    pub knob: String,
    /// Its value.
    pub value: f64,
    /// The variant as text.
    pub label: String,
    /// Seeds averaged.
    pub seeds: usize,
    /// Mean relative error of F_w.
    pub err_f_wall: f64,
    /// Mean relative error of the porosity.
    pub err_porosity: f64,
    /// Mean absolute error of Z.
    pub err_z: f64,
    /// Mean relative error of the mean area.
    pub err_area: f64,
    /// Mean relative error of the mean contact force.
    pub err_f_contact: f64,
    /// Mean KS distance of P(f/<f>).
    pub ks_pf: f64,
    /// Mean point-steps.
    pub point_steps: f64,
    /// Mean force evaluations per pressure step.
    pub evals_per_pressure: f64,
    /// Mean wall seconds.
    pub wall_time_s: f64,
    /// The distinct stop reasons, sorted.
    pub stops: Vec<String>,
}

/// Means over seeds per (knob, value), in the order the variants first appear.
pub fn summarise(rows: &[AccuracyRow]) -> Vec<VariantSummary> {
    let mut keys: Vec<(&str, u64, &str)> = Vec::new();
    for r in rows {
        let k = (r.knob.as_str(), r.value.to_bits(), r.label.as_str());
        if !keys.iter().any(|x| x.0 == k.0 && x.1 == k.1) {
            keys.push(k);
        }
    }
    keys.into_iter()
        .map(|(knob, vbits, label)| {
            let g: Vec<&AccuracyRow> = rows
                .iter()
                .filter(|r| r.knob == knob && r.value.to_bits() == vbits)
                .collect();
            let m =
                |f: fn(&AccuracyRow) -> f64| g.iter().map(|r| f(r)).sum::<f64>() / g.len() as f64;
            let stops: std::collections::BTreeSet<String> =
                g.iter().map(|r| r.stop.clone()).collect();
            VariantSummary {
                knob: knob.to_string(),
                value: f64::from_bits(vbits),
                label: label.to_string(),
                seeds: g.len(),
                err_f_wall: m(|r| r.err_f_wall),
                err_porosity: m(|r| r.err_porosity),
                err_z: m(|r| r.err_z),
                err_area: m(|r| r.err_area),
                err_f_contact: m(|r| r.err_f_contact),
                ks_pf: m(|r| r.ks_pf),
                point_steps: m(|r| r.point_steps as f64),
                evals_per_pressure: m(|r| r.evals_per_pressure),
                wall_time_s: m(|r| r.wall_time_s),
                stops: stops.into_iter().collect(),
            }
        })
        .collect()
}

/// The summary as the Markdown table of the README.
pub fn markdown(summary: &[VariantSummary]) -> String {
    let mut s = String::from(
        "| knob | value | err F_w | err porosity | err Z | err area | err f_contact | KS P(f) | point-steps | evals / pressure | wall s | stops |\n|---|---|---|---|---|---|---|---|---|---|---|---|\n",
    );
    for v in summary {
        s.push_str(&format!(
            "| {} | {} | {:.2e} | {:.2e} | {:.3} | {:.2e} | {:.2e} | {:.3} | {:.2e} | {:.0} | {:.2} | {} |\n",
            v.knob,
            v.label,
            v.err_f_wall,
            v.err_porosity,
            v.err_z,
            v.err_area,
            v.err_f_contact,
            v.ks_pf,
            v.point_steps,
            v.evals_per_pressure,
            v.wall_time_s,
            v.stops.join(",")
        ));
    }
    s
}

/// Writes `accuracy.parquet` (every row, with the study's settings as provenance) and the plot
/// of the F_w error against cost (`accuracy.svg`, `accuracy.png`) into `out`; returns the files.
pub fn save(
    out: &std::path::Path,
    rows: &[AccuracyRow],
    provenance: &serde_json::Value,
) -> Result<Vec<std::path::PathBuf>, crate::plot::PlotError> {
    use crate::plot::figure::{Axis, Figure, Mark, Output, Series};
    let mut table = Accuracy::default();
    for r in rows {
        table.push(r.clone());
    }
    let path = out.join("accuracy.parquet");
    crate::io::tables::write_parquet(
        &path,
        &crate::io::schema::plain_batch(&table),
        &provenance.to_string(),
    )?;
    let mut series: std::collections::BTreeMap<String, Vec<(f64, f64)>> = Default::default();
    for v in summarise(rows) {
        if v.err_f_wall > 0.0 && v.err_f_wall.is_finite() && v.point_steps > 0.0 {
            series
                .entry(v.knob)
                .or_default()
                .push((v.point_steps, v.err_f_wall));
        }
    }
    let fig = Figure::single(
        "Error of F_w against cost (mean over seeds)",
        Axis::log("cost (point-steps)"),
        Axis::log("relative error of F_w (1)"),
        series
            .into_iter()
            .enumerate()
            .map(|(i, (k, mut xy))| {
                xy.sort_by(|a, b| a.0.total_cmp(&b.0));
                Series {
                    label: format!("knob {k}"),
                    xy,
                    err: None,
                    mark: Mark::marker(i),
                    color: i,
                }
            })
            .collect(),
    );
    let mut files = fig.save(&out.join("accuracy"), &Output::default())?;
    files.push(path);
    Ok(files)
}
