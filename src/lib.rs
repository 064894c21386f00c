//! # softgrain
//!
//! Deterministic ensembles of 2D soft-grain packings: N inflated membranes (closed spring-mass
//! rings of n points) squeezed in a walled square box, after J. A. Åström and M. Karttunen,
//! *Cell aggregation: Packing soft grains*, Phys. Rev. E 73, 062301 (2006),
//! doi:10.1103/PhysRevE.73.062301. The model is specified in [`doc::model`] (`src/doc/MODEL.md`)
//! and the tail-fit method in [`doc::fits`] (`src/doc/FITS.md`), both shipped in the crate.
//!
//! ## Module map, by layer
//!
//! Lowest first. A module uses only modules of the rows above its own (`tests/layers.rs`
//! checks every `crate::` path of the source against this list), so there are no import
//! circles and the physics core knows nothing of files, sweeps or the command line.
//!
//! <!-- layers -->
//! 1. [`math`]: `Real`, `Vec2`, polygon helpers; the units convention.
//! 1. [`progress`]: progress bars and log lines on stderr.
//! 1. [`tails`]: the truncated tail models of a force distribution (pure statistics).
//! 1. [`params`]: the validated parameters ([`SceneParams`], [`Scenario`], ...), the
//!    [parameter registry](params::registry) that declares every input key once, and
//!    [`PHYSICS_VERSION`] (re-exported here).
//! 1. [`theory`]: the free-energy predictions, paper forms and exact discrete forms.
//! 1. [`forces`]: springs, both pressure laws, contacts of both friction types and their mixed
//!    laws, walls; the Verlet list with a skin built from a cell list.
//! 1. [`model`]: [`Packing`] (SoA state), seeded placement.
//! 1. [`topology`]: tangle detection (point inside another membrane, self-crossing).
//! 1. [`channels`]: the open channels of the pore space.
//! 1. [`relax`]: FIRE 2.0 and damped Verlet; [`StopReason`] as data.
//! 1. [`observables`]: wall forces, areas, porosity, contacts, Z, energies.
//! 1. [`protocol`]: inflation (quasi-static, finite or ramped), compression and shear;
//!    [`run_replica`] (phases: state, inflate, moduli, record).
//! 1. [`spec`]: TOML input with positions.
//! 1. [`sweep`]: sweep files, the plan of replicas, ids and seeds.
//! 1. [`io`]: the dataset: tables, schema, the crash-safe store, readers.
//! 1. [`runner`]: a plan into a dataset, replicas in parallel (phases: select, schedule,
//!    execute; one replica; compact).
//! 1. [`aggregate`]: P(f) histograms, tail fits, curves, moduli, areas (`agg/`); `fit`.
//! 1. [`plot`]: figures and pictures of a dataset.
//! 1. [`accuracy`]: the relaxers' accuracy against their cost.
//! 1. [`report`]: the morning report, `report.html` (its tail-fit sections, its HTML).
//! 1. [`results`]: aggregate, plots and report after a run, resumably.
//! 1. [`cli`]: the command line (`main.rs` only calls it).
//! <!-- /layers -->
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
pub mod tails;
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

pub use params::PHYSICS_VERSION;
