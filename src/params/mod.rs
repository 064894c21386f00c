//! What a replica simulates, as validated plain data: [`SceneParams`] (physics, MODEL.md
//! sections 1-4), [`ProtocolParams`] (section 5) and [`RelaxParams`] (numerics), together a
//! [`Scenario`]. Plain data and its validation only: no physics runs here, and nothing here
//! reads files (that is [`crate::spec`]).
//!
//! Every user-facing key of these structs is declared once, in [`registry`]: its name, section,
//! type, allowed range or values, unit, one-line meaning and how it maps onto the struct field.
//! That one declaration drives the TOML input ([`crate::spec`]), sweep axes
//! ([`crate::sweep`]), validation with messages that name the key and the range, the typed
//! Parquet columns of every table ([`crate::io`]) and the key table of the README
//! (`softgrain keys`). The default of a key is the value of the field in the struct's
//! `Default`, so it too is stated once.
//!
//! ## Adding a key
//! Add the field (and its default) to the struct, one entry to the section's list in
//! [`registry`], and the physics that uses it. Replica ids hash the structs' serde form, so a new
//! field changes every id: bump [`crate::PHYSICS_VERSION`] with it.

pub mod registry;

use crate::math::Real;
use serde::{Deserialize, Serialize};
use std::f64::consts::PI;
use std::fmt;
use std::sync::Arc;

/// Version of the physics: bump by hand whenever results of a replica would change (the
/// parameters' canonical form and every replica id include it; CHANGELOG.md lists the versions).
pub const PHYSICS_VERSION: u32 = 9;

/// A value out of a fixed list of names, as declared by [`choice!`](crate::choice): the
/// category columns of the tables hold these names, and readers compare the enum values.
pub trait Choice: Copy + Eq + fmt::Debug + fmt::Display + 'static {
    /// Every name, in declaration order (the dictionary of its columns).
    const NAMES: &'static [&'static str];
    /// The name used in files and columns.
    fn name(self) -> &'static str;
    /// The value of a name.
    fn from_name(s: &str) -> Option<Self>;
}

/// Declares a choice: an enum whose variants have fixed lowercase names, used in input files,
/// in replica ids (serde) and as column values, with its [`Choice`] implementation.
#[macro_export]
macro_rules! choice {
    ($(#[$m:meta])* $name:ident { $($(#[$vm:meta])* $var:ident = $s:literal),+ $(,)? }) => {
        $(#[$m])*
        #[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord, Hash, serde::Serialize, serde::Deserialize)]
        pub enum $name {
            $($(#[$vm])* #[serde(rename = $s)] $var),+
        }
        impl $name {
            /// Every value, in declaration order.
            pub const ALL: &'static [$name] = &[$($name::$var),+];
            /// Their names, in the same order.
            pub const NAMES: &'static [&'static str] = &[$($s),+];
            /// The name used in files and columns.
            pub fn name(self) -> &'static str {
                match self { $($name::$var => $s),+ }
            }
            /// The value of a name.
            pub fn from_name(s: &str) -> Option<$name> {
                match s { $($s => Some($name::$var),)+ _ => None }
            }
        }
        impl $crate::params::Choice for $name {
            const NAMES: &'static [&'static str] = $name::NAMES;
            fn name(self) -> &'static str {
                $name::name(self)
            }
            fn from_name(s: &str) -> Option<Self> {
                $name::from_name(s)
            }
        }
        impl std::fmt::Display for $name {
            fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
                f.pad(self.name())
            }
        }
    };
}

choice! {
    /// How contact forces between membranes act (MODEL.md section 3).
    Friction {
        /// Paper's type I: central point-point repulsion; bumpy surfaces interlock.
        High = "high",
        /// Paper's type II: point against the other membrane's polygon as a smooth surface.
        Zero = "zero",
        /// Frustrated packings: a seeded fraction `high_fraction` of the membranes is frictional
        /// (type I surfaces); a contact uses law `high` when both of its membranes are
        /// frictional and law `zero` otherwise (MODEL.md section 3).
        Mixed = "mixed",
    }
}

choice! {
    /// Friction `mixed`: which contacts use law `high` (MODEL.md section 3;
    /// [`crate::forces::laws`] gives the physical reasons).
    MixedRule {
        /// Between two frictional membranes (interlocking and homophilic adhesion need both).
        Both = "both",
        /// When either membrane is frictional.
        Either = "either",
        /// A seeded fraction of membrane pairs, whatever the membranes.
        Pairs = "pairs",
    }
}

choice! {
    /// How inflation pressure acts on a spring's end points (MODEL.md section 2).
    PressureLaw {
        /// Paper's equation 1: a constant push `P*l0/2` per spring end (not conservative).
        L0 = "l0",
        /// True hydrostatic pressure `-P dA/dx` (conservative, energy `-P*A`).
        Area = "area",
    }
}

choice! {
    /// How the initial placement is made (MODEL.md section 5).
    Placement {
        /// Random centres, then overlap removal: disordered at any density a placement reaches.
        Random = "random",
        /// Sites of a hexagonal or square lattice, chosen at random and jittered.
        Lattice = "lattice",
    }
}

choice! {
    /// How the pressure is raised (MODEL.md section 5).
    Mode {
        /// Relax to mechanical equilibrium at every pressure of the schedule.
        Quasistatic = "quasistatic",
        /// Damped dynamics with P*l0 rising continuously at `rate`, recorded at the schedule.
        Ramped = "ramped",
        /// Finite relaxation: at every pressure of the schedule, at most `budget` steps of the
        /// relaxer (`relax.method`), recorded with stop `budget` when they end it.
        Finite = "finite",
    }
}

choice! {
    /// Which relaxer.
    Method {
        /// FIRE 2.0 with adaptive step.
        Fire = "fire",
        /// Velocity Verlet with viscous damping.
        Damped = "damped",
    }
}

/// A parameter outside its allowed range: which key, and why (the input layer adds the file
/// position).
#[derive(Clone, Debug, PartialEq)]
pub struct ParamError {
    /// The dotted key (`scene.eps_l0`, ...).
    pub key: &'static str,
    /// What is allowed and what was given.
    pub message: String,
}

impl fmt::Display for ParamError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "'{}': {}", self.key, self.message)
    }
}

impl std::error::Error for ParamError {}

/// Everything physical one replica needs (MODEL.md sections 1-4), in reduced units. Keys,
/// ranges, units and meanings: [`registry::SCENE`].
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct SceneParams {
    /// N, membranes in the box (`scene.n_membranes`).
    pub n_membranes: usize,
    /// n, mass points per membrane (`scene.n_points`).
    pub n_points: usize,
    /// r0, radius of an unstretched membrane (`scene.r0`).
    pub r0: Real,
    /// E = eps*l0, the paper's stiffness force (`scene.eps_l0`).
    pub eps_l0: Real,
    /// L, side of the square box (`scene.box`).
    pub box_size: Real,
    /// Friction type (`scene.friction`).
    pub friction: Friction,
    /// Pressure law (`scene.pressure_law`).
    pub pressure_law: PressureLaw,
    /// d_c in units of l0 (`scene.contact_range`).
    pub contact_range: Real,
    /// k_c in units of eps (`scene.contact_stiffness`).
    pub contact_stiffness: Real,
    /// k_w in units of eps (`scene.wall_stiffness`).
    pub wall_stiffness: Real,
    /// m, mass of one point (`scene.mass`).
    pub mass: Real,
    /// Seed of the initial placement (`scene.seed`).
    pub seed: u64,
    /// How the initial placement is made (`scene.placement`).
    pub placement: Placement,
    /// Friction `mixed`: the fraction of frictional membranes (`scene.high_fraction`); `None`
    /// for the other frictions. Left out of the serialised scene when `None`, so that scenes
    /// without it keep their identity.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub high_fraction: Option<Real>,
    /// Friction `mixed`: which contacts use law `high` (`scene.mixed_rule`).
    pub mixed_rule: MixedRule,
}

impl Default for SceneParams {
    fn default() -> Self {
        SceneParams {
            n_membranes: 50,
            n_points: 64,
            r0: 1.0,
            eps_l0: 1000.0,
            box_size: 18.0,
            friction: Friction::High,
            pressure_law: PressureLaw::L0,
            contact_range: 1.0,
            contact_stiffness: 10.0,
            wall_stiffness: 10.0,
            mass: 1.0,
            seed: 1,
            placement: Placement::Random,
            high_fraction: None,
            mixed_rule: MixedRule::Both,
        }
    }
}

impl SceneParams {
    /// Checks every key's range and the combined limits; the error names the key.
    pub fn validate(&self) -> Result<(), ParamError> {
        registry::validate(registry::SCENE, self)?;
        match (self.friction, self.high_fraction) {
            (Friction::Mixed, None) => {
                return Err(ParamError {
                    key: "scene.high_fraction",
                    message: "friction \"mixed\" needs the fraction of frictional membranes, a number in [0, 1]".into(),
                });
            }
            (Friction::High | Friction::Zero, Some(f)) => {
                return Err(ParamError {
                    key: "scene.high_fraction",
                    message: format!(
                        "{f} given, but it is only for friction \"mixed\" (friction is \"{}\"): leave it out",
                        self.friction
                    ),
                });
            }
            _ => {}
        }
        if self.friction != Friction::Mixed && self.mixed_rule != MixedRule::Both {
            return Err(ParamError {
                key: "scene.mixed_rule",
                message: format!(
                    "\"{}\" given, but it is only for friction \"mixed\" (friction is \"{}\"): leave it out",
                    self.mixed_rule, self.friction
                ),
            });
        }
        let points = (self.n_membranes as u64) * (self.n_points as u64);
        if points > SceneParams::MAX_POINTS {
            return Err(ParamError {
                key: "scene.n_points",
                message: format!(
                    "n_membranes * n_points = {points} points, at most 2^24 = {} (a few hundred bytes of state each)",
                    SceneParams::MAX_POINTS
                ),
            });
        }
        if self.box_size > SceneParams::MAX_BOX_OVER_R0 * self.r0 {
            return Err(ParamError {
                key: "scene.box",
                message: format!(
                    "box / r0 = {:e}, at most 1e6: positions far from the origin lose the digits that spring and contact forces are computed from",
                    self.box_size / self.r0
                ),
            });
        }
        Ok(())
    }

    /// Most mass points in a scene.
    pub const MAX_POINTS: u64 = 1 << 24;
    /// Largest box side in units of r0: f64 positions keep 1e-10 r0 of resolution up to it.
    pub const MAX_BOX_OVER_R0: Real = 1e6;

    /// l0 = 2 r0 sin(pi/n), the rest length of one spring.
    pub fn l0(&self) -> Real {
        2.0 * self.r0 * (PI / self.n_points as Real).sin()
    }
    /// eps, the spring constant.
    pub fn eps(&self) -> Real {
        self.eps_l0 / self.l0()
    }
    /// d_c, the contact range (a length).
    pub fn dc(&self) -> Real {
        self.contact_range * self.l0()
    }
    /// k_c, the contact stiffness.
    pub fn kc(&self) -> Real {
        self.contact_stiffness * self.eps()
    }
    /// k_w, the wall stiffness.
    pub fn kw(&self) -> Real {
        self.wall_stiffness * self.eps()
    }
    /// Which membranes are frictional: all for friction `high`, none for `zero`, and for
    /// `mixed` (rules `both` and `either`; none under `pairs`) exactly `round(high_fraction N)` of them, chosen uniformly by the scene's seed
    /// (a stream of its own, so the placement is the same whatever the fraction; a membrane
    /// frictional at fraction f is frictional at every larger fraction of the same seed).
    pub fn frictional_membranes(&self) -> Vec<bool> {
        let n = self.n_membranes;
        match self.friction {
            Friction::High => vec![true; n],
            Friction::Zero => vec![false; n],
            Friction::Mixed if self.mixed_rule == MixedRule::Pairs => vec![false; n],
            Friction::Mixed => {
                use rand::{RngExt, SeedableRng};
                let f = self.high_fraction.unwrap_or(0.0).clamp(0.0, 1.0);
                let k = ((f * n as Real).round() as usize).min(n);
                // a uniform random ranking of the membranes; the k first are frictional
                let mut rng = rand_pcg::Pcg64Mcg::seed_from_u64(self.seed ^ 0xF1C7_10A1_0000_0003);
                let mut order: Vec<usize> = (0..n).collect();
                for i in (1..n).rev() {
                    let j = rng.random_range(0..=i);
                    order.swap(i, j);
                }
                let mut flags = vec![false; n];
                for &m in &order[..k] {
                    flags[m] = true;
                }
                flags
            }
        }
    }
    /// Total number of points.
    pub fn n_total(&self) -> usize {
        self.n_membranes * self.n_points
    }
    /// The pressure P = 2 eps tan(pi/n) at and above which law `area` has no equilibrium
    /// (MODEL.md section 2), whatever the scene's law.
    pub fn burst_pressure(&self) -> Real {
        2.0 * self.eps() * (PI / self.n_points as Real).tan()
    }
    /// The P*l0 at and above which law `area` has no equilibrium; `None` under law `l0`.
    pub fn burst_p_l0(&self) -> Option<Real> {
        match self.pressure_law {
            PressureLaw::Area => Some(self.burst_pressure() * self.l0()),
            PressureLaw::L0 => None,
        }
    }
    /// The stiffest spring constant of the scene (springs, contacts, walls). It sets the MD
    /// step `dt_md = dt_frac sqrt(m / k_max)`: stiffer contacts or walls mean smaller steps.
    pub fn k_max(&self) -> Real {
        self.eps().max(self.kc()).max(self.kw())
    }
}

/// What a replica does after placement. Keys: [`registry::PROTOCOL`].
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ProtocolParams {
    /// Recorded pressures P*l0, non-decreasing (`protocol.p_l0`).
    pub schedule: Arc<[Real]>,
    /// Quasi-static or ramped (`protocol.mode`).
    pub mode: Mode,
    /// Ramp rate of P*l0 per unit time (`protocol.rate`).
    pub rate: Real,
    /// Relative box change dL/L of the compression protocol, or `None` (`protocol.compress`).
    pub compress: Option<Real>,
    /// Pure-shear strain g of the shear protocol, or `None` (`protocol.shear`).
    pub shear: Option<Real>,
    /// Mode `finite`: relaxer steps per pressure (`protocol.budget`); `None` for the other modes.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub budget: Option<u64>,
}

impl Default for ProtocolParams {
    fn default() -> Self {
        ProtocolParams {
            schedule: (0..=60).map(|k| k as Real).collect(),
            mode: Mode::Quasistatic,
            rate: 1.0,
            compress: None,
            shear: None,
            budget: None,
        }
    }
}

impl ProtocolParams {
    /// Checks every key's range and the combined limits; the error names the key.
    pub fn validate(&self) -> Result<(), ParamError> {
        registry::validate(registry::PROTOCOL, self)?;
        match (self.mode, self.budget) {
            (Mode::Finite, None) => Err(ParamError {
                key: "protocol.budget",
                message:
                    "mode \"finite\" needs the relaxer steps per pressure, an integer in [1, 1e12]"
                        .into(),
            }),
            (Mode::Quasistatic | Mode::Ramped, Some(b)) => Err(ParamError {
                key: "protocol.budget",
                message: format!(
                    "{b} given, but it is only for mode \"finite\" (mode is \"{}\"): leave it out, or set it to \"none\" in an axis",
                    self.mode
                ),
            }),
            _ => Ok(()),
        }
    }
}

/// Numerical parameters of relaxation (not physics: results must not depend on them beyond
/// `tol`). Keys: [`registry::RELAX`].
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct RelaxParams {
    /// Relaxer (`relax.method`).
    pub method: Method,
    /// Largest point force relative to the force scale at convergence (`relax.tol`).
    pub tol: Real,
    /// Step budget per relaxation (`relax.max_steps`).
    pub max_steps: u64,
    /// MD step in units of sqrt(m / k_max) (`relax.dt_frac`).
    pub dt_frac: Real,
    /// FIRE's largest step in units of the MD step (`relax.fire_dt_max`).
    pub fire_dt_max: Real,
    /// Damping rate in units of sqrt(k_max/m) (`relax.damping`).
    pub damping: Real,
    /// Verlet-list skin in units of d_c (`relax.skin`).
    pub skin: Real,
}

impl Default for RelaxParams {
    fn default() -> Self {
        RelaxParams {
            method: Method::Fire,
            tol: 1e-6,
            max_steps: 1_000_000,
            dt_frac: 0.1,
            fire_dt_max: 5.0,
            damping: 0.02,
            skin: 0.3,
        }
    }
}

impl RelaxParams {
    /// Checks every key's range; the error names the key.
    pub fn validate(&self) -> Result<(), ParamError> {
        registry::validate(registry::RELAX, self)
    }
}

/// What each replica of a sweep writes besides the `replicas` and `steps` tables.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct RecordParams {
    /// Per-membrane table (`record.membranes`).
    pub membranes: bool,
    /// Per-contact table (`record.contacts`).
    pub contacts: bool,
    /// Point positions every k-th record and at the last one; 0 for none
    /// (`record.snapshots_every`).
    pub snapshots_every: u32,
    /// Snapshots only for the first K seeds of each grid point, `None` for all
    /// (`record.snapshot_seeds`).
    pub snapshot_seeds: Option<u32>,
    /// The open-channel analysis of every record (`record.channels`).
    pub channels: bool,
    /// Probe diameter w of that analysis, in r0 (`record.channel_probe`).
    pub channel_probe: Real,
    /// Contacts below this fraction of the record's mean contact force count as open
    /// (`record.open_force`).
    pub open_force: Real,
    /// Fractions of the final wall force that define the onsets of each replica
    /// (`record.onset`).
    #[serde(default = "default_onset")]
    pub onset: Arc<[Real]>,
}

fn default_onset() -> Arc<[Real]> {
    vec![0.01, 0.1, 0.5].into()
}

impl Default for RecordParams {
    fn default() -> Self {
        RecordParams {
            membranes: true,
            contacts: true,
            snapshots_every: 0,
            snapshot_seeds: None,
            channels: false,
            channel_probe: 0.05,
            open_force: 0.05,
            onset: default_onset(),
        }
    }
}

impl RecordParams {
    /// Checks every key's range.
    pub fn validate(&self) -> Result<(), ParamError> {
        registry::validate(registry::RECORD, self)
    }
}

/// A whole replica's input: physics, protocol and numerics.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Scenario {
    /// Physics.
    pub scene: SceneParams,
    /// Protocol.
    pub protocol: ProtocolParams,
    /// Numerics.
    pub relax: RelaxParams,
}

impl Scenario {
    /// Checks every key and the combined limits.
    pub fn validate(&self) -> Result<(), ParamError> {
        self.scene.validate()?;
        self.protocol.validate()?;
        self.relax.validate()?;
        check_ramp(&self.scene, &self.protocol, &self.relax)
    }

    /// Most MD steps of one ramped replica.
    pub const MAX_RAMP_STEPS: Real = 1e12;
}

/// A ramp's MD steps stay below [`Scenario::MAX_RAMP_STEPS`] (the other keys already checked).
pub fn check_ramp(
    scene: &SceneParams,
    p: &ProtocolParams,
    relax: &RelaxParams,
) -> Result<(), ParamError> {
    if p.mode != Mode::Ramped {
        return Ok(());
    }
    let dt = relax.dt_frac * (scene.mass / scene.k_max()).sqrt();
    let (first, last) = (p.schedule[0], p.schedule[p.schedule.len() - 1]);
    let steps = (last - first) / (p.rate * dt);
    if steps <= Scenario::MAX_RAMP_STEPS {
        return Ok(());
    }
    Err(ParamError {
        key: "protocol.rate",
        message: format!(
            "a ramp over P*l0 {} to {} at rate {} takes {} MD steps of {}, at most 1e12: raise the rate or narrow the schedule",
            registry::fmt_real(first),
            registry::fmt_real(last),
            registry::fmt_real(p.rate),
            registry::fmt_real(steps),
            registry::fmt_real(dt)
        ),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn defaults_validate_and_derived_lengths() {
        let s = SceneParams::default();
        s.validate().unwrap();
        let l0 = 2.0 * (PI / 64.0).sin();
        assert!((s.l0() - l0).abs() < 1e-15);
        assert!((s.eps() * s.l0() - 1000.0).abs() < 1e-9);
        Scenario::default().validate().unwrap();
    }

    #[test]
    fn rejects_with_key_and_range() {
        let s = SceneParams {
            eps_l0: -3.0,
            ..Default::default()
        };
        let e = s.validate().unwrap_err();
        assert_eq!(e.key, "scene.eps_l0");
        assert_eq!(e.message, "must be a finite number in (0e0, 1e12], got -3");
        let s = SceneParams {
            n_points: 2,
            ..Default::default()
        };
        assert_eq!(
            s.validate().unwrap_err().to_string(),
            "'scene.n_points': must be an integer in [3, 65536], got 2"
        );
        let s = SceneParams {
            n_membranes: 1_000_000,
            n_points: 65_536,
            ..Default::default()
        };
        assert_eq!(
            s.validate().unwrap_err().to_string(),
            "'scene.n_points': n_membranes * n_points = 65536000000 points, at most 2^24 = 16777216 (a few hundred bytes of state each)"
        );
        let p = ProtocolParams {
            schedule: vec![0.0, 5.0, 3.0].into(),
            ..Default::default()
        };
        assert_eq!(
            p.validate().unwrap_err().to_string(),
            "'protocol.p_l0': pressures must be non-decreasing, got 3 after 5 (entry 2)"
        );
        let r = RelaxParams {
            max_steps: 0,
            ..Default::default()
        };
        assert_eq!(
            r.validate().unwrap_err().to_string(),
            "'relax.max_steps': must be an integer in [1, 1000000000000], got 0"
        );
    }

    /// Replica ids hash the serde form of the parameters: choice names must be the serde names.
    #[test]
    fn choice_names_are_their_serde_names() {
        fn check<T: Serialize + Copy + fmt::Display>(all: &[T]) {
            for v in all {
                assert_eq!(serde_json::to_value(v).unwrap(), v.to_string());
            }
        }
        check(Friction::ALL);
        check(PressureLaw::ALL);
        check(Mode::ALL);
        check(Method::ALL);
        assert_eq!(Friction::from_name("zero"), Some(Friction::Zero));
        assert_eq!(Friction::from_name("Zero"), None);
    }
}
