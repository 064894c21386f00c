//! The variants of the study: each knob at its values with the others at their defaults, and
//! the references they are measured against.

use super::Knob;
use crate::params::{Method, ProtocolParams, RelaxParams, SceneParams};

/// One variant.
pub(super) struct Job {
    pub(super) knob: Knob,
    pub(super) value: f64,
    pub(super) label: String,
    pub(super) reference: bool,
    /// Relaxes the last step from the shared state (false: runs the whole schedule).
    pub(super) restart: bool,
    pub(super) scene: SceneParams,
    pub(super) relax: RelaxParams,
    /// Schedule of P*l0 (scaled with l0 for the n knob, so that the pressure P is fixed).
    pub(super) protocol: ProtocolParams,
}

/// The tight relaxation of the references and of the shared states.
pub(super) fn tight(base: &RelaxParams) -> RelaxParams {
    RelaxParams {
        tol: 1e-10,
        dt_frac: 0.05,
        ..base.clone()
    }
}

/// The variants being collected, with the scene and schedule they vary from.
struct Variants<'a> {
    scene: &'a SceneParams,
    proto: &'a ProtocolParams,
    jobs: Vec<Job>,
}

impl Variants<'_> {
    fn push(
        &mut self,
        knob: Knob,
        value: f64,
        label: String,
        reference: bool,
        s: SceneParams,
        relax: RelaxParams,
    ) {
        // fixed physics across n: E (tension per strain), P (force per length), d_c (length);
        // the schedule is in P*l0, so it scales with l0
        let k = s.l0() / self.scene.l0();
        let protocol = ProtocolParams {
            schedule: self.proto.schedule.iter().map(|p| p * k).collect(),
            ..self.proto.clone()
        };
        self.jobs.push(Job {
            knob,
            value,
            label,
            reference,
            restart: knob != Knob::NPoints,
            scene: s,
            relax,
            protocol,
        });
    }
}

/// Every variant, in the order of the table: the numerical knobs against the shared tight
/// reference, then the contact stiffness and the points per membrane against their own.
pub(super) fn variants(
    scene: &SceneParams,
    proto: &ProtocolParams,
    base: &RelaxParams,
    quick: bool,
) -> Vec<Job> {
    let mut v = Variants {
        scene,
        proto,
        jobs: Vec::new(),
    };
    numerics(&mut v, base, quick);
    physics(&mut v, base, quick);
    v.jobs
}

/// The relaxer, the MD step, FIRE's largest step and the tolerance.
fn numerics(v: &mut Variants, base: &RelaxParams, quick: bool) {
    let scene = v.scene.clone();
    v.push(
        Knob::Numerics,
        0.0,
        "reference tol 1e-10 dt_frac 0.05".into(),
        true,
        scene.clone(),
        tight(base),
    );
    // every relaxer, by construction
    for (i, &m) in Method::ALL.iter().enumerate() {
        let relax = RelaxParams {
            method: m,
            ..base.clone()
        };
        v.push(
            Knob::Method,
            i as f64,
            m.to_string(),
            false,
            scene.clone(),
            relax,
        );
    }
    let dts: &[f64] = if quick {
        &[0.05, 0.2]
    } else {
        &[0.05, 0.1, 0.2, 0.3]
    };
    for &d in dts {
        let relax = RelaxParams {
            dt_frac: d,
            ..base.clone()
        };
        v.push(
            Knob::DtFrac,
            d,
            format!("dt_frac {d}"),
            false,
            scene.clone(),
            relax,
        );
    }
    let fdm: &[f64] = if quick { &[5.0] } else { &[2.0, 5.0, 10.0] };
    for &d in fdm {
        let relax = RelaxParams {
            fire_dt_max: d,
            ..base.clone()
        };
        let label = format!("fire_dt_max {d}");
        v.push(Knob::FireDtMax, d, label, false, scene.clone(), relax);
    }
    let tols: &[f64] = if quick {
        &[1e-4, 1e-6]
    } else {
        &[1e-3, 1e-4, 1e-5, 1e-6, 1e-7, 1e-8]
    };
    for &t in tols {
        let relax = RelaxParams {
            tol: t,
            ..base.clone()
        };
        v.push(
            Knob::Tol,
            t,
            format!("tol {t:e}"),
            false,
            scene.clone(),
            relax,
        );
    }
}

/// The contact stiffness (physics changes: it converges to the hard-contact limit) and the
/// points per membrane at fixed physics (d_c fixed in units of r0).
fn physics(v: &mut Variants, base: &RelaxParams, quick: bool) {
    let scene = v.scene.clone();
    let kcs: &[f64] = if quick {
        &[3.0, 10.0]
    } else {
        &[3.0, 10.0, 30.0]
    };
    let at_k = |k: f64| SceneParams {
        contact_stiffness: k,
        wall_stiffness: k,
        ..scene.clone()
    };
    let kc_ref = 100.0;
    let label = format!("reference k_c = {kc_ref} eps");
    v.push(
        Knob::ContactStiffness,
        kc_ref,
        label,
        true,
        at_k(kc_ref),
        tight(base),
    );
    for &k in kcs {
        let label = format!("k_c = {k} eps");
        v.push(
            Knob::ContactStiffness,
            k,
            label,
            false,
            at_k(k),
            base.clone(),
        );
    }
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
    let label = format!("reference n = {n_ref}");
    v.push(
        Knob::NPoints,
        n_ref as f64,
        label,
        true,
        at_n(n_ref),
        tight(base),
    );
    let ns: Vec<usize> = if quick {
        vec![scene.n_points / 2, scene.n_points]
    } else {
        vec![scene.n_points / 2, scene.n_points, scene.n_points * 2]
    };
    for n in ns {
        v.push(
            Knob::NPoints,
            n as f64,
            format!("n = {n}"),
            false,
            at_n(n),
            base.clone(),
        );
    }
}
