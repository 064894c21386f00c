//! Validation and expansion of a sweep file into a [`Plan`].
//!
//! The grid is the Cartesian product of the `[axes]` (sorted by key) and the `[[zip]]` groups
//! (in file order, each one axis whose keys vary together), the last axis varying fastest, then
//! the seeds of each grid point. Every combination is validated with the same checks as a scene
//! file; an error names the file, line, key and allowed values of the value that caused it.

use super::seed::{derive_seed, sha256_hex};
use super::spec::{AxisSpec, SweepFile};
pub use crate::params::RecordParams;
use crate::params::registry::{self, AnyKey, Axis as KeyAxis, Section};
use crate::params::{Mode, ProtocolParams, RelaxParams, Scenario, SceneParams};
use crate::spec::{
    Positions, SceneFile, SpecError, apply_scenario, apply_section, parse_toml, scene_warnings,
};
use serde::{Deserialize, Serialize};
use std::ops::Range;
use std::path::Path;

/// One replica of the plan.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ReplicaJob {
    /// Position in the plan (its sort order).
    pub index: usize,
    /// Content id: hash of all parameters, the seed and the physics version (16 hex digits).
    pub id: String,
    /// Grid point index.
    pub point: usize,
    /// Which seed of its grid point (0, 1, ...).
    pub seed_index: u32,
    /// Physics.
    pub scene: SceneParams,
    /// Protocol.
    pub protocol: ProtocolParams,
    /// Numerics.
    pub relax: RelaxParams,
    /// The axis values of its grid point, `key = value`.
    pub axis_values: Vec<(String, String)>,
    /// Whether this replica records snapshots.
    pub snapshots: bool,
}

impl ReplicaJob {
    /// Its parameters as one scenario.
    pub fn scenario(&self) -> Scenario {
        Scenario {
            scene: self.scene.clone(),
            protocol: self.protocol.clone(),
            relax: self.relax.clone(),
        }
    }

    /// The value of a registry key for this replica.
    pub fn value(&self, k: AnyKey) -> registry::Value {
        k.get_in(&self.scene, &self.protocol, &self.relax)
    }
}

/// A summary of one axis (or zip group) for display.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct AxisSummary {
    /// Keys varied together (one for a plain axis).
    pub keys: Vec<String>,
    /// Number of values.
    pub len: usize,
    /// Values as text, one row per value.
    pub values: Vec<Vec<String>>,
}

/// A validated, expanded sweep.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Plan {
    /// Sweep name.
    pub name: String,
    /// Free text.
    pub description: String,
    /// Master seed.
    pub master_seed: u64,
    /// Seeds per grid point.
    pub seeds_per_point: usize,
    /// Axes.
    pub axes: Vec<AxisSummary>,
    /// Grid points.
    pub n_points: usize,
    /// What to record.
    pub record: RecordParams,
    /// Replicas in plan order.
    pub replicas: Vec<ReplicaJob>,
    /// Hash of the name, record settings and replica ids.
    pub hash: String,
    /// Physics warnings (stretch past the contact range, bursts).
    pub warnings: Vec<String>,
    /// The [`crate::PHYSICS_VERSION`] of the engine that expanded it (0 in plans written before
    /// plans carried it, version 5 and earlier).
    #[serde(default)]
    pub physics_version: u32,
}

fn value_text(v: &toml::Value) -> String {
    match v {
        toml::Value::String(s) => s.clone(),
        other => other.to_string(),
    }
}

/// One axis of the product: keys, their spans and their values (rows).
struct Axis {
    keys: Vec<AnyKey>,
    key_spans: Vec<Range<usize>>,
    rows: Vec<Vec<(toml::Value, Range<usize>)>>,
}

fn axis_from(
    pos: &Positions,
    group: &[(&String, &AxisSpec)],
    what: &str,
) -> Result<Axis, SpecError> {
    let mut keys = Vec::new();
    let mut key_spans = Vec::new();
    let mut len = None;
    for (k, v) in group {
        let key = match registry::find(k) {
            Some(key) if key.axis() == KeyAxis::Yes => key,
            Some(key) => {
                let KeyAxis::No(why) = key.axis() else {
                    unreachable!("matched above")
                };
                return Err(pos.invalid_span(
                    &v.span(),
                    &format!("{what}.{k}"),
                    format!("cannot be an axis: {why}"),
                ));
            }
            None => {
                return Err(pos.invalid_span(
                    &v.span(),
                    &format!("{what}.{k}"),
                    format!(
                        "unknown parameter '{k}'; axes can vary: {}",
                        registry::axis_names().join(", ")
                    ),
                ));
            }
        };
        if v.get_ref().is_empty() {
            return Err(pos.invalid_span(
                &v.span(),
                &format!("{what}.{k}"),
                "needs at least one value",
            ));
        }
        match len {
            None => len = Some(v.get_ref().len()),
            Some(l) if l != v.get_ref().len() => {
                return Err(pos.invalid_span(
                    &v.span(),
                    &format!("{what}.{k}"),
                    format!(
                        "zip group lists must have equal lengths: {l} and {}",
                        v.get_ref().len()
                    ),
                ));
            }
            _ => {}
        }
        keys.push(key);
        key_spans.push(v.span());
    }
    let len = len.unwrap_or(0);
    let rows = (0..len)
        .map(|i| {
            group
                .iter()
                .map(|(_, v)| (v.get_ref()[i].get_ref().clone(), v.get_ref()[i].span()))
                .collect()
        })
        .collect();
    Ok(Axis {
        keys,
        key_spans,
        rows,
    })
}

impl Plan {
    /// Parses, validates and expands sweep-file text: the top-level keys, the base scenario
    /// and record settings, the axes, then every grid point and seed.
    pub fn from_str(text: &str, path: &Path) -> Result<Plan, SpecError> {
        let raw: SweepFile = parse_toml(text, path)?;
        let mut pos = Positions::new(text, path);
        let name = sweep_name(&raw, &pos)?;
        let master_seed = master_seed(&raw, &pos)?;
        let seeds = Seeds::of(&raw, &pos)?;
        let scene_tables = SceneFile {
            scene: raw.scene.clone(),
            protocol: raw.protocol.clone(),
            relax: raw.relax.clone(),
        };
        let base = apply_scenario(&mut pos, &scene_tables, &Scenario::default())?;
        if raw.scene.contains_key("seed") {
            return Err(pos.invalid(
                "scene.seed",
                "a sweep derives scene seeds: use the top-level 'seed' (master) and 'seeds'",
            ));
        }
        let mut record = RecordParams::default();
        apply_section(
            &mut pos,
            Section::Record,
            registry::RECORD,
            &raw.record,
            &mut record,
            RecordParams::validate,
        )?;
        let axes = axes_of(&raw, &pos)?;
        let (n_points, total) = grid_size(&axes, seeds.per_point, &pos)?;
        let mut x = Expansion {
            text,
            path,
            pos: &pos,
            base: &base,
            record: &record,
            master_seed,
            seeds: &seeds,
            replicas: Vec::with_capacity(total),
            digest: None,
            total_records: 0,
            warnings: Vec::new(),
        };
        for point in 0..n_points {
            x.point(point, &axes)?;
        }
        let (replicas, warnings) = (x.replicas, x.warnings);
        let mut ids: Vec<&str> = replicas.iter().map(|j| j.id.as_str()).collect();
        ids.sort_unstable();
        if let Some(w) = ids.windows(2).find(|w| w[0] == w[1]) {
            return Err(pos.invalid("seeds", format!("two replicas have identical parameters and seed (id {}): repeated axis values or seeds?", w[0])));
        }
        let hash = {
            let ids: Vec<&str> = replicas.iter().map(|j| j.id.as_str()).collect();
            let doc = serde_json::json!({ "name": name, "record": record, "ids": ids });
            sha256_hex(doc.to_string().as_bytes())[..16].to_string()
        };
        Ok(Plan {
            name,
            description: raw.description.clone().unwrap_or_default(),
            master_seed,
            seeds_per_point: seeds.per_point,
            axes: axes.iter().map(Axis::summary).collect(),
            n_points,
            record,
            replicas,
            hash,
            warnings,
            physics_version: crate::PHYSICS_VERSION,
        })
    }

    /// Reads, parses, validates and expands a sweep file.
    pub fn from_file(path: &Path) -> Result<Plan, SpecError> {
        let text = std::fs::read_to_string(path).map_err(|source| SpecError::Read {
            path: path.to_path_buf(),
            source,
        })?;
        Self::from_str(&text, path)
    }

    /// The built-in demo sweep.
    pub fn demo() -> Plan {
        Self::from_str(super::DEMO_SWEEP, Path::new("sweeps/demo.toml"))
            .expect("the built-in demo sweep is valid")
    }

    /// Rough cost in point-steps (no simulation): quasi-static relaxations at
    /// [`STEPS_PER_RELAXATION`] each, ramps at their exact step count.
    pub fn estimated_point_steps(&self) -> f64 {
        self.replicas.iter().map(estimated_point_steps).sum()
    }

    /// The replicas of shard `i` of `n` (plan index modulo n).
    pub fn shard(&self, i: usize, n: usize) -> impl Iterator<Item = &ReplicaJob> {
        self.replicas.iter().filter(move |j| j.index % n == i)
    }
}

/// The sweep's `name`: 1-100 characters of [A-Za-z0-9_-] (it names a directory).
fn sweep_name(raw: &SweepFile, pos: &Positions) -> Result<String, SpecError> {
    let Some(n) = &raw.name else {
        return Err(pos.invalid("name", "a sweep needs a 'name' (it names results/<name>/)"));
    };
    let v = n.get_ref();
    if v.is_empty()
        || v.len() > 100
        || !v
            .chars()
            .all(|c| c.is_ascii_alphanumeric() || c == '-' || c == '_')
    {
        return Err(pos.invalid_span(
            &n.span(),
            "name",
            format!(
                "must be 1-100 characters of [A-Za-z0-9_-] (it names a directory), got \"{v}\""
            ),
        ));
    }
    Ok(v.clone())
}

/// The master `seed` (default 0).
fn master_seed(raw: &SweepFile, pos: &Positions) -> Result<u64, SpecError> {
    match &raw.seed {
        Some(s) if *s.get_ref() < 0 => Err(pos.invalid_span(
            &s.span(),
            "seed",
            format!("must be a non-negative integer, got {}", s.get_ref()),
        )),
        Some(s) => Ok(*s.get_ref() as u64),
        None => Ok(0),
    }
}

/// `seeds`: a count (seeds derived from the master seed and the grid point) or an explicit
/// list of scene seeds.
struct Seeds {
    explicit: Option<Vec<u64>>,
    per_point: usize,
}

impl Seeds {
    fn of(raw: &SweepFile, pos: &Positions) -> Result<Seeds, SpecError> {
        let Some(sv) = &raw.seeds else {
            return Ok(Seeds {
                explicit: None,
                per_point: 1,
            });
        };
        match sv.get_ref() {
            toml::Value::Integer(k) if (1..=1_000_000).contains(k) => Ok(Seeds {
                explicit: None,
                per_point: *k as usize,
            }),
            toml::Value::Array(a) if !a.is_empty() => {
                let mut v = Vec::new();
                for x in a {
                    match x.as_integer() {
                        Some(i) if i >= 0 => v.push(i as u64),
                        _ => {
                            return Err(pos.invalid_span(
                                &sv.span(),
                                "seeds",
                                format!("list entries must be non-negative integers, got {x}"),
                            ));
                        }
                    }
                }
                Ok(Seeds {
                    per_point: v.len(),
                    explicit: Some(v),
                })
            }
            other => Err(pos.invalid_span(
                &sv.span(),
                "seeds",
                format!(
                    "must be a count in [1, 1000000] or a non-empty list of integers, got {other}"
                ),
            )),
        }
    }

    /// The scene seed of seed index `k` at a grid point.
    fn seed(&self, master: u64, point_hash: &str, k: usize) -> u64 {
        match &self.explicit {
            Some(v) => v[k],
            None => derive_seed(master, point_hash, k as u64),
        }
    }
}

/// The axes: `[axes]` by sorted key, then the `[[zip]]` groups in order; no key in two.
fn axes_of(raw: &SweepFile, pos: &Positions) -> Result<Vec<Axis>, SpecError> {
    let mut axes: Vec<Axis> = Vec::new();
    for (k, v) in &raw.axes {
        axes.push(axis_from(pos, &[(k, v)], "axes")?);
    }
    for (gi, g) in raw.zip.iter().enumerate() {
        let group: Vec<(&String, &AxisSpec)> = g.iter().collect();
        if group.is_empty() {
            return Err(pos.invalid("zip", format!("zip group {} is empty", gi + 1)));
        }
        axes.push(axis_from(pos, &group, "zip")?);
    }
    let mut seen: Vec<&str> = Vec::new();
    for a in &axes {
        for (k, sp) in a.keys.iter().zip(&a.key_spans) {
            if seen.contains(&k.name()) {
                return Err(pos.invalid_span(
                    sp,
                    k.name(),
                    "appears in more than one axis or zip group",
                ));
            }
            seen.push(k.name());
        }
    }
    Ok(axes)
}

/// Grid points and replicas, refused above 1e7 replicas before anything is built.
fn grid_size(
    axes: &[Axis],
    per_point: usize,
    pos: &Positions,
) -> Result<(usize, usize), SpecError> {
    let n_points = axes
        .iter()
        .try_fold(1usize, |acc, a| acc.checked_mul(a.rows.len()))
        .filter(|&n| n <= 10_000_000);
    let total = n_points
        .and_then(|n| n.checked_mul(per_point))
        .filter(|&t| t <= 10_000_000);
    let (Some(n_points), Some(total)) = (n_points, total) else {
        let sizes: Vec<String> = axes.iter().map(|a| a.rows.len().to_string()).collect();
        return Err(pos.invalid(
            "axes",
            format!(
                "the grid has {} points x {per_point} seeds, more than the 1e7 replicas allowed",
                sizes.join(" x ")
            ),
        ));
    };
    Ok((n_points, total))
}

impl Axis {
    fn summary(&self) -> AxisSummary {
        AxisSummary {
            keys: self.keys.iter().map(|k| k.name().to_string()).collect(),
            len: self.rows.len(),
            values: self
                .rows
                .iter()
                .map(|row| row.iter().map(|(v, _)| value_text(v)).collect())
                .collect(),
        }
    }
}

/// The expansion of a plan's grid into replicas.
struct Expansion<'a> {
    text: &'a str,
    path: &'a Path,
    pos: &'a Positions<'a>,
    base: &'a Scenario,
    record: &'a RecordParams,
    master_seed: u64,
    seeds: &'a Seeds,
    replicas: Vec<ReplicaJob>,
    /// The last protocol and its digest (a schedule may hold 1e5 pressures: hashed once per
    /// distinct protocol, not once per replica).
    digest: Option<(ProtocolParams, String)>,
    total_records: u64,
    warnings: Vec<String>,
}

impl Expansion<'_> {
    /// The replicas of grid point `point` (mixed-radix digits over the axes, last fastest).
    fn point(&mut self, point: usize, axes: &[Axis]) -> Result<(), SpecError> {
        let mut digits = vec![0usize; axes.len()];
        let mut rem = point;
        for (d, a) in digits.iter_mut().zip(axes).rev() {
            *d = rem % a.rows.len();
            rem /= a.rows.len();
        }
        let mut sc = self.base.clone();
        let mut axis_values = Vec::new();
        let mut vpos = Positions::new(self.text, self.path);
        for (a, &d) in axes.iter().zip(&digits) {
            for (k, (v, sp)) in a.keys.iter().zip(&a.rows[d]) {
                let value = k
                    .parse(v)
                    .map_err(|m| self.pos.invalid_span(sp, k.dotted(), m))?;
                k.set(&mut sc, value);
                vpos.set_span(k.dotted(), sp.clone());
                axis_values.push((k.name().to_string(), value_text(v)));
            }
        }
        sc.validate().map_err(|e| vpos.from_param(e))?;
        let Scenario {
            scene: s,
            protocol: p,
            relax: r,
        } = sc;
        self.warn(&s, &p, &axis_values);
        if self.digest.as_ref().is_none_or(|(q, _)| *q != p) {
            self.digest = Some((p.clone(), protocol_digest(&p)));
        }
        let pd = self.digest.as_ref().expect("just set").1.clone();
        let point_hash = canonical_hash(&s, &pd, &r, None);
        for k in 0..self.seeds.per_point {
            let seed = self.seeds.seed(self.master_seed, &point_hash, k);
            let scene = SceneParams { seed, ..s.clone() };
            let id = canonical_hash(&scene, &pd, &r, Some(seed))[..16].to_string();
            let snapshots = self.record.snapshots_every > 0
                && self.record.snapshot_seeds.is_none_or(|m| (k as u32) < m);
            self.check_size(&scene, &p, snapshots, &vpos)?;
            self.replicas.push(ReplicaJob {
                index: self.replicas.len(),
                id,
                point,
                seed_index: k as u32,
                scene,
                protocol: p.clone(),
                relax: r.clone(),
                axis_values: axis_values.clone(),
                snapshots,
            });
        }
        Ok(())
    }

    /// The physics warnings of a grid point, once each, named by its axis values.
    fn warn(&mut self, s: &SceneParams, p: &ProtocolParams, axis_values: &[(String, String)]) {
        for w in scene_warnings(s, p) {
            let label = if axis_values.is_empty() {
                String::new()
            } else {
                format!(
                    " ({})",
                    axis_values
                        .iter()
                        .map(|(k, v)| format!("{k} = {v}"))
                        .collect::<Vec<_>>()
                        .join(", ")
                )
            };
            let w = format!("{w}{label}");
            if !self.warnings.contains(&w) {
                self.warnings.push(w);
            }
        }
    }

    /// Refuses a replica whose records do not fit its buffer, and a plan past the records
    /// limit.
    fn check_size(
        &mut self,
        scene: &SceneParams,
        p: &ProtocolParams,
        snapshots: bool,
        vpos: &Positions,
    ) -> Result<(), SpecError> {
        let bytes = buffered_bytes(scene, p, self.record, snapshots);
        if bytes > MAX_REPLICA_BUFFER {
            return Err(vpos.invalid(
                "protocol.p_l0",
                format!(
                    "a replica holds its records in memory until it is staged: {} records of {} membranes{} need about {:.1} GiB, at most {} GiB per replica; record fewer pressures, turn off record.contacts or record.membranes, or raise record.snapshots_every",
                    records_of(p),
                    scene.n_membranes,
                    if snapshots { " with snapshots" } else { "" },
                    bytes / GIB,
                    MAX_REPLICA_BUFFER / GIB
                ),
            ));
        }
        self.total_records += records_of(p) as u64;
        if self.total_records > MAX_PLAN_RECORDS {
            return Err(self.pos.invalid(
                "seeds",
                format!(
                    "the plan records more than 1e8 pressures in all (replicas x pressures; {} replicas of {} pressures so far): split it into several sweeps",
                    self.replicas.len() + 1,
                    records_of(p)
                ),
            ));
        }
        Ok(())
    }
}

/// Mean integration steps of one quasi-static relaxation, measured on the demo and bench scenes
/// (used only for cost estimates).
pub const STEPS_PER_RELAXATION: f64 = 2.0e4;

/// Rough cost of one replica in point-steps.
pub fn estimated_point_steps(j: &ReplicaJob) -> f64 {
    let pts = j.scene.n_total() as f64;
    let sch = &j.protocol.schedule;
    let relaxations = match j.protocol.mode {
        Mode::Quasistatic => sch.len() as f64,
        Mode::Ramped => {
            let dt = crate::relax::md_step(j.relax.dt_frac, j.scene.mass, j.scene.k_max());
            1.0 + (sch[sch.len() - 1] - sch[0]) / (j.protocol.rate * dt) / STEPS_PER_RELAXATION
        }
        Mode::Finite => {
            let b = j.protocol.budget.unwrap_or(1) as f64;
            1.0 + sch.len() as f64 * b.min(STEPS_PER_RELAXATION) / STEPS_PER_RELAXATION
        }
    };
    let moduli = 4.0
        * (u8::from(j.protocol.compress.is_some()) + u8::from(j.protocol.shear.is_some())) as f64;
    pts * STEPS_PER_RELAXATION * (relaxations + moduli)
}

/// Largest record buffer of one replica (bytes); see [`buffered_bytes`].
pub const MAX_REPLICA_BUFFER: f64 = 2.0 * GIB;
/// Most pressures a plan records in all (replicas x records per replica).
pub const MAX_PLAN_RECORDS: u64 = 100_000_000;
const GIB: f64 = (1u64 << 30) as f64;

/// Records one replica of this protocol emits (the schedule, four for the compression and four
/// for the shear).
pub fn records_of(p: &ProtocolParams) -> usize {
    p.schedule.len() + 4 * (usize::from(p.compress.is_some()) + usize::from(p.shear.is_some()))
}

/// Upper bound of the memory a replica's records take before it is staged: every record with
/// its membranes and contacts (a planar contact network has at most 3N pairs) and the point
/// positions of its snapshots.
pub fn buffered_bytes(
    s: &SceneParams,
    p: &ProtocolParams,
    record: &RecordParams,
    snapshots: bool,
) -> f64 {
    use crate::observables::{ContactObs, MembraneObs};
    let recs = records_of(p) as f64;
    let n = s.n_membranes as f64;
    let mut per = std::mem::size_of::<crate::protocol::StepRecord>() as f64;
    if record.membranes {
        per += n * std::mem::size_of::<MembraneObs>() as f64;
    }
    if record.contacts {
        per += 3.0 * n * std::mem::size_of::<ContactObs>() as f64;
    }
    let mut bytes = recs * per;
    if snapshots {
        let every = record.snapshots_every.max(1) as f64;
        let frames = (recs / every).ceil() + 1.0;
        bytes += frames * s.n_total() as f64 * std::mem::size_of::<crate::Vec2>() as f64;
    }
    bytes
}

/// Digest of a protocol's canonical form (part of every replica id).
pub fn protocol_digest(p: &ProtocolParams) -> String {
    sha256_hex(serde_json::to_string(p).expect("serialisable").as_bytes())
}

/// Canonical hash of a replica's parameters (seed excluded when `seed` is `None`);
/// `protocol` is [`protocol_digest`] of its protocol.
pub fn canonical_hash(
    s: &SceneParams,
    protocol: &str,
    r: &RelaxParams,
    seed: Option<u64>,
) -> String {
    let mut scene = serde_json::to_value(s).expect("serialisable");
    if seed.is_none() {
        scene.as_object_mut().expect("object").remove("seed");
    }
    let doc = serde_json::json!({
        "physics_version": crate::PHYSICS_VERSION,
        "scene": scene,
        "protocol_sha256": protocol,
        "relax": r,
    });
    sha256_hex(doc.to_string().as_bytes())
}
