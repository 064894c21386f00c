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

//!
//! Files: [`variants`] (the knobs and their values), [`runs`] (one run of a variant: the last
//! step from the shared state, or the whole schedule), [`summary`] (means over seeds, the
//! Markdown table, the Parquet file and the plot).

mod runs;
mod summary;
mod variants;

pub use summary::{VariantSummary, markdown, save, summarise};

use crate::model::Packing;
use crate::params::{Friction, PressureLaw, ProtocolParams, RelaxParams, SceneParams};
use crate::protocol::StepRecord;
use rayon::prelude::*;
use runs::Outcome;
use variants::Job;

crate::table! {
    /// The accuracy table (`accuracy.parquet`): one measured variant per row.
    pub struct Accuracy / AccuracyRow ("accuracy", "one row per knob value and seed") {
        /// The numerical knob varied (`numerics` for the shared reference).
        knob: Knob = "category",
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

crate::choice! {
    /// The knobs the study varies (`numerics` is the shared reference of the relaxation knobs).
    Knob {
        /// The shared reference of the relaxation knobs (tol 1e-10, dt_frac 0.05).
        Numerics = "numerics",
        /// The relaxer (`relax.method`), every one of them.
        Method = "method",
        /// The MD step fraction.
        DtFrac = "dt_frac",
        /// FIRE's largest step.
        FireDtMax = "fire_dt_max",
        /// The force tolerance.
        Tol = "tol",
        /// The contact and wall stiffness ratio.
        ContactStiffness = "contact_stiffness",
        /// The points per membrane at fixed physics.
        NPoints = "n_points",
    }
}

impl Knob {
    /// The knob whose reference rows this knob's errors are measured against.
    fn reference(self) -> Knob {
        match self {
            Knob::ContactStiffness | Knob::NPoints => self,
            _ => Knob::Numerics,
        }
    }
}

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
    let tight = variants::tight(base);
    let jobs = variants::variants(scene, proto, base, quick);
    meter.set_total((seeds.len() * (1 + jobs.len())) as u64);
    let starts: Vec<Option<Packing>> = seeds
        .par_iter()
        .with_max_len(1)
        .map(|&seed| {
            let s = runs::shared_start(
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
            let k = seeds
                .iter()
                .position(|&s| s == seed)
                .expect("a seed of the study");
            runs::run(&jobs[j], seed, starts[k].as_ref(), p_last, meter)
        })
        .collect();
    let find = |knob: Knob, seed: u64| -> Option<&Outcome> {
        work.iter()
            .zip(&results)
            .find(|((j, s), _)| {
                jobs[*j].reference && jobs[*j].knob == knob.reference() && *s == seed
            })
            .map(|(_, o)| o)
    };
    work.iter()
        .zip(&results)
        .map(|((j, seed), o)| {
            let job = &jobs[*j];
            let reference = find(job.knob, *seed).and_then(|r| r.last.as_ref());
            row(job, *seed, o, reference)
        })
        .collect()
}

/// The row of one run against its reference (errors NaN where either has no last record).
fn row(job: &Job, seed: u64, o: &Outcome, reference: Option<&StepRecord>) -> AccuracyRow {
    let mut r = AccuracyRow {
        knob: job.knob,
        value: job.value,
        label: job.label.clone(),
        seed: seed as i64,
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
    };
    let (Some(last), Some(rf)) = (o.last.as_ref(), reference) else {
        return r;
    };
    let rel = |a: f64, b: f64| (a - b).abs() / b.abs().max(1e-300);
    let (a, b) = (&last.obs, &rf.obs);
    r.f_wall = a.f_wall;
    r.porosity = a.porosity;
    r.z = a.z;
    r.area_mean = a.area_mean;
    r.f_contact_mean = a.f_contact_mean;
    r.err_f_wall = rel(a.f_wall, b.f_wall);
    r.err_porosity = rel(a.porosity, b.porosity);
    r.err_z = (a.z - b.z).abs();
    r.err_area = rel(a.area_mean, b.area_mean);
    r.err_f_contact = rel(a.f_contact_mean, b.f_contact_mean);
    r.ks_pf = ks_two_sample(&normalised_forces(last), &normalised_forces(rf));
    r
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
