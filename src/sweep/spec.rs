//! The raw sweep file.
//!
//! ```toml
//! name = "demo"            # sweep name: results go to results/<name>/
//! seed = 2026              # master seed
//! seeds = 3                # replicas per grid point (derived seeds), or a list of scene seeds
//! description = "..."
//! [scene]                  # base scene, protocol and relaxation: as in a scene file
//! [protocol]
//! [relax]
//! [axes]                   # Cartesian product over any parameter
//! friction = ["high", "zero"]
//! eps_l0 = [300.0, 1000.0]
//! [[zip]]                  # keys varied together: one more axis of the product
//! contact_range = [1.0, 2.0]
//! box = [18.0, 19.0]
//! [record]
//! membranes = true         # per-membrane table (default true)
//! contacts = true          # per-contact table (default true)
//! snapshots_every = 0      # point positions every k-th record and the last (0: none)
//! snapshot_seeds = 1       # ... only for the first K seeds of each grid point (default: all)
//! ```

use crate::spec::Table;
use serde::Deserialize;
use std::collections::BTreeMap;
use toml::Spanned;

/// An axis: a list of values of one key.
pub type AxisSpec = Spanned<Vec<Spanned<toml::Value>>>;

/// A whole sweep file.
#[derive(Clone, Debug, Default, Deserialize)]
#[serde(deny_unknown_fields)]
#[allow(
    missing_docs,
    reason = "the keys are documented in the module docs and the README"
)]
pub struct SweepFile {
    pub name: Option<Spanned<String>>,
    pub description: Option<String>,
    pub seed: Option<Spanned<i64>>,
    pub seeds: Option<Spanned<toml::Value>>,
    #[serde(default)]
    pub scene: Table,
    #[serde(default)]
    pub protocol: Table,
    #[serde(default)]
    pub relax: Table,
    #[serde(default)]
    pub axes: BTreeMap<String, AxisSpec>,
    #[serde(default)]
    pub zip: Vec<BTreeMap<String, AxisSpec>>,
    #[serde(default)]
    pub record: Table,
}
