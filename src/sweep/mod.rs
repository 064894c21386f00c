//! Sweeps: a sweep file expands to a [`Plan`] of replicas.
//!
//! * [`spec`]: the raw TOML (base `[scene]`, `[protocol]`, `[relax]`, `[axes]`, `[[zip]]`, seeds,
//!   `[record]`), parsed with positions.
//! * [`plan`]: validation and expansion into a sorted list of [`ReplicaJob`]s with content ids.
//! * [`seed`]: replica seeds and ids as pure functions of canonical parameters.
//!
//! A plan is data: expanding one never simulates, and never touches a dataset directory.

pub mod plan;
pub mod seed;
pub mod spec;

pub use plan::{Plan, RecordParams, ReplicaJob};
pub use spec::SweepFile;

/// The built-in default sweep (`softgrain run` with no file).
pub const DEMO_SWEEP: &str = include_str!("../../sweeps/demo.toml");
