//! # softgrain
//!
//! Deterministic ensembles of 2D soft-grain packings: N inflated membranes (closed spring-mass
//! rings of n points) squeezed in a walled square box, after J. A. Åström and M. Karttunen,
//! *Cell aggregation: Packing soft grains*, Phys. Rev. E 73, 062301 (2006),
//! doi:10.1103/PhysRevE.73.062301. The model is specified in [`doc::model`] (`src/doc/MODEL.md`)
//! and the tail-fit method in [`doc::fits`] (`src/doc/FITS.md`), both shipped in the crate.
//!
//! ## Module map (physics core first; nothing in it knows about files or the CLI)
//!
//! * [`math`]: `Real`, `Vec2`, polygon helpers; the units convention.
//! * [`params`]: the validated parameters ([`SceneParams`], [`Scenario`], ...) and the
//!   [parameter registry](params::registry) that declares every input key once.
//! * [`model`]: [`Packing`] (SoA state), seeded placement.
//! * [`forces`]: springs, both pressure laws, contacts of both friction types, walls; the Verlet
//!   list with a skin built from a cell list.
//! * [`relax`]: FIRE 2.0 and damped Verlet; [`StopReason`] as data.
//! * [`topology`]: tangle detection (point inside another membrane, self-crossing).
//! * [`observables`]: wall forces, areas, porosity, contacts, Z, energies.
//! * [`protocol`]: inflation (quasi-static or ramped) and compression; [`run_replica`].
//! * [`theory`]: the free-energy predictions, paper forms and exact discrete forms.
//!
//! Above the core: [`spec`] (TOML input with positions), [`runner`] (a sweep into a dataset),
//! [`aggregate`], [`plot`], [`report`], [`results`] (all three after a run) and [`cli`].
//!
//! ## Units
//! Reduced units: `r0` sets the length unit and the point mass `m` the mass unit; forces are in
//! the units of `E = eps*l0` and `P*l0`.
#![warn(missing_docs)]
#![deny(clippy::float_cmp)]
#![allow(
    clippy::neg_cmp_op_on_partial_ord,
    reason = "NaN must fail range checks and comparisons: `!(x > 0.0)` is true for NaN, `x <= 0.0` is not"
)]

pub mod accuracy;
pub mod aggregate;
pub mod channels;
pub mod cli;
pub mod forces;

/// The notes the code and README cite, as rustdoc pages (`cargo doc --open`).
pub mod doc {
    #[doc = include_str!("doc/MODEL.md")]
    pub mod model {}
    #[doc = include_str!("doc/FITS.md")]
    pub mod fits {}
}
pub mod io;
pub mod math;
pub mod model;
pub mod observables;
pub mod params;
pub mod plot;
pub mod progress;
pub mod protocol;
pub mod relax;
pub mod report;
pub mod results;
pub mod runner;
pub mod spec;
pub mod sweep;
pub mod theory;
pub mod topology;

pub use forces::{ForceField, ForceParams};
pub use math::{Real, Vec2};
pub use model::Packing;
pub use params::{Friction, PressureLaw, Scenario, SceneParams};
pub use protocol::{
    Mode, ProtocolParams, ReplicaSummary, SimError, Stage, StepRecord, run_replica,
};
pub use relax::{Method, RelaxParams, StopReason};
pub use spec::SpecError;

/// Version of the physics: bump by hand whenever results of a replica would change.
pub const PHYSICS_VERSION: u32 = 9;
