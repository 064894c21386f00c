//! Input files: the raw TOML of a scene (`[scene]`, `[protocol]`, `[relax]`), parsed with spans,
//! then validated into [`SceneParams`], [`ProtocolParams`] and [`RelaxParams`].
//!
//! Parse, then validate, then run: every error names the file, the line and column, the key and
//! the allowed range, e.g. `sweeps/x.toml:7:10: 'scene.eps_l0': must be a finite number in
//! (0e0, 1e12], got -3`. Unknown keys are errors too (a typo must not silently fall back to a
//! default). The sweep layer reuses these tables as its base and axes.

use crate::math::Real;
use crate::model::{Friction, ParamError, PressureLaw, SceneParams};
use crate::protocol::{Mode, ProtocolParams};
use crate::relax::{Method, RelaxParams};
use serde::Deserialize;
use std::collections::BTreeMap;
use std::ops::Range;
use std::path::{Path, PathBuf};
use toml::Spanned;

/// An input file that cannot be used.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum SpecError {
    /// The file cannot be read.
    #[error("{}: cannot read: {source}", path.display())]
    Read {
        /// File.
        path: PathBuf,
        /// Cause.
        source: std::io::Error,
    },
    /// Not valid TOML, or a key or type that does not belong.
    #[error("{}: {message}", path.display())]
    Parse {
        /// File.
        path: PathBuf,
        /// The parser's message (with line and column).
        message: String,
    },
    /// A value outside its allowed range.
    #[error("{}:{line}:{col}: '{key}': {message}", path.display())]
    Invalid {
        /// File.
        path: PathBuf,
        /// 1-based line (0 when the key has no position, e.g. a default).
        line: usize,
        /// 1-based column.
        col: usize,
        /// Dotted key.
        key: String,
        /// What is allowed and what was given.
        message: String,
    },
}

/// Raw `[scene]` table.
#[derive(Clone, Debug, Default, Deserialize)]
#[serde(deny_unknown_fields)]
#[allow(missing_docs)] // field meanings are documented on SceneParams
pub struct SceneSpec {
    pub n_membranes: Option<Spanned<i64>>,
    pub n_points: Option<Spanned<i64>>,
    pub r0: Option<Spanned<Real>>,
    pub eps_l0: Option<Spanned<Real>>,
    #[serde(rename = "box")]
    pub box_size: Option<Spanned<Real>>,
    pub friction: Option<Spanned<String>>,
    pub pressure_law: Option<Spanned<String>>,
    pub contact_range: Option<Spanned<Real>>,
    pub contact_stiffness: Option<Spanned<Real>>,
    pub wall_stiffness: Option<Spanned<Real>>,
    pub mass: Option<Spanned<Real>>,
    pub seed: Option<Spanned<i64>>,
}

/// Raw `[protocol]` table.
#[derive(Clone, Debug, Default, Deserialize)]
#[serde(deny_unknown_fields)]
#[allow(missing_docs)] // documented on ProtocolParams
pub struct ProtocolSpec {
    /// `{ start, stop, step }` or a list of numbers.
    pub p_l0: Option<Spanned<toml::Value>>,
    pub mode: Option<Spanned<String>>,
    pub rate: Option<Spanned<Real>>,
    pub compress: Option<Spanned<Real>>,
}

/// Raw `[relax]` table.
#[derive(Clone, Debug, Default, Deserialize)]
#[serde(deny_unknown_fields)]
#[allow(missing_docs)] // documented on RelaxParams
pub struct RelaxSpec {
    pub method: Option<Spanned<String>>,
    pub tol: Option<Spanned<Real>>,
    pub max_steps: Option<Spanned<i64>>,
    pub dt_frac: Option<Spanned<Real>>,
    pub fire_dt_max: Option<Spanned<Real>>,
    pub damping: Option<Spanned<Real>>,
    pub skin: Option<Spanned<Real>>,
}

/// A whole scene file.
#[derive(Clone, Debug, Default, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SceneFile {
    /// `[scene]`.
    #[serde(default)]
    pub scene: SceneSpec,
    /// `[protocol]`.
    #[serde(default)]
    pub protocol: ProtocolSpec,
    /// `[relax]`.
    #[serde(default)]
    pub relax: RelaxSpec,
}

/// A validated scene file.
#[derive(Clone, Debug, PartialEq)]
pub struct Scenario {
    /// Physics.
    pub scene: SceneParams,
    /// Protocol.
    pub protocol: ProtocolParams,
    /// Numerics.
    pub relax: RelaxParams,
}

/// Maps byte offsets to (line, column) and collects key spans during conversion.
pub struct Positions<'a> {
    text: &'a str,
    path: &'a Path,
    spans: BTreeMap<&'static str, Range<usize>>,
}

impl<'a> Positions<'a> {
    /// Positions for `text` read from `path`.
    pub fn new(text: &'a str, path: &'a Path) -> Self {
        Positions {
            text,
            path,
            spans: BTreeMap::new(),
        }
    }

    fn line_col(&self, offset: usize) -> (usize, usize) {
        let before = &self.text[..offset.min(self.text.len())];
        let line = before.matches('\n').count() + 1;
        let col = before.len() - before.rfind('\n').map(|i| i + 1).unwrap_or(0) + 1;
        (line, col)
    }

    /// An `Invalid` error at the span of `key` (or without a position).
    pub fn invalid(&self, key: &str, message: impl Into<String>) -> SpecError {
        let (line, col) = self
            .spans
            .get(key)
            .map(|s| self.line_col(s.start))
            .unwrap_or((0, 0));
        SpecError::Invalid {
            path: self.path.to_path_buf(),
            line,
            col,
            key: key.to_string(),
            message: message.into(),
        }
    }

    /// An `Invalid` error at an explicit byte span.
    pub fn invalid_span(
        &self,
        span: &Range<usize>,
        key: &str,
        message: impl Into<String>,
    ) -> SpecError {
        let (line, col) = self.line_col(span.start);
        SpecError::Invalid {
            path: self.path.to_path_buf(),
            line,
            col,
            key: key.to_string(),
            message: message.into(),
        }
    }

    /// Records (or overrides) the span of `key`, e.g. when an axis value replaces a base value.
    pub fn set_span(&mut self, key: &'static str, span: Range<usize>) {
        self.spans.insert(key, span);
    }

    /// Converts a [`ParamError`] from validation, attaching the position of its key.
    pub fn from_param(&self, e: ParamError) -> SpecError {
        self.invalid(e.key, e.message)
    }

    fn take<T: Clone>(&mut self, key: &'static str, v: &Option<Spanned<T>>) -> Option<T> {
        v.as_ref().map(|s| {
            self.spans.insert(key, s.span());
            s.get_ref().clone()
        })
    }

    fn take_count(
        &mut self,
        key: &'static str,
        v: &Option<Spanned<i64>>,
        lo: i64,
        hi: i64,
    ) -> Result<Option<i64>, SpecError> {
        match self.take(key, v) {
            Some(x) if x < lo || x > hi => {
                Err(self.invalid(key, format!("must be an integer in [{lo}, {hi}], got {x}")))
            }
            other => Ok(other),
        }
    }

    fn take_choice<T: Copy>(
        &mut self,
        key: &'static str,
        v: &Option<Spanned<String>>,
        choices: &[(&str, T)],
    ) -> Result<Option<T>, SpecError> {
        let Some(s) = self.take(key, v) else {
            return Ok(None);
        };
        match choices.iter().find(|(name, _)| *name == s) {
            Some((_, t)) => Ok(Some(*t)),
            None => {
                let names: Vec<String> = choices.iter().map(|(n, _)| format!("\"{n}\"")).collect();
                Err(self.invalid(
                    key,
                    format!("must be one of {}, got \"{s}\"", names.join(", ")),
                ))
            }
        }
    }
}

/// Applies a raw `[scene]` table over `base`.
pub fn apply_scene(
    pos: &mut Positions,
    spec: &SceneSpec,
    base: &SceneParams,
) -> Result<SceneParams, SpecError> {
    let mut s = base.clone();
    if let Some(v) = pos.take_count("scene.n_membranes", &spec.n_membranes, 1, 1_000_000)? {
        s.n_membranes = v as usize;
    }
    if let Some(v) = pos.take_count("scene.n_points", &spec.n_points, 3, 65_536)? {
        s.n_points = v as usize;
    }
    if let Some(v) = pos.take_count("scene.seed", &spec.seed, 0, i64::MAX)? {
        s.seed = v as u64;
    }
    macro_rules! real {
        ($key:literal, $field:ident, $dst:ident) => {
            if let Some(v) = pos.take($key, &spec.$field) {
                s.$dst = v;
            }
        };
    }
    real!("scene.r0", r0, r0);
    real!("scene.eps_l0", eps_l0, eps_l0);
    real!("scene.box", box_size, box_size);
    real!("scene.contact_range", contact_range, contact_range);
    real!(
        "scene.contact_stiffness",
        contact_stiffness,
        contact_stiffness
    );
    real!("scene.wall_stiffness", wall_stiffness, wall_stiffness);
    real!("scene.mass", mass, mass);
    if let Some(f) = pos.take_choice(
        "scene.friction",
        &spec.friction,
        &[("high", Friction::High), ("zero", Friction::Zero)],
    )? {
        s.friction = f;
    }
    if let Some(l) = pos.take_choice(
        "scene.pressure_law",
        &spec.pressure_law,
        &[("l0", PressureLaw::L0), ("area", PressureLaw::Area)],
    )? {
        s.pressure_law = l;
    }
    s.validate().map_err(|e| pos.from_param(e))?;
    Ok(s)
}

/// The schedule of `p_l0 = { start, stop, step }` or `p_l0 = [ ... ]`.
fn schedule(pos: &Positions, v: &toml::Value) -> Result<Vec<Real>, SpecError> {
    let key = "protocol.p_l0";
    let num = |x: &toml::Value| x.as_float().or_else(|| x.as_integer().map(|i| i as Real));
    match v {
        toml::Value::Array(a) => a
            .iter()
            .map(|x| {
                num(x).ok_or_else(|| {
                    pos.invalid(key, format!("list entries must be numbers, got {x}"))
                })
            })
            .collect(),
        toml::Value::Table(t) => {
            for k in t.keys() {
                if !["start", "stop", "step"].contains(&k.as_str()) {
                    return Err(pos.invalid(
                        key,
                        format!("unknown key '{k}': a range has 'start', 'stop' and 'step'"),
                    ));
                }
            }
            let get = |k: &str| {
                t.get(k)
                    .and_then(num)
                    .ok_or_else(|| pos.invalid(key, format!("a range needs a number '{k}'")))
            };
            let (a, b, st) = (get("start")?, get("stop")?, get("step")?);
            if !(a.is_finite() && b.is_finite() && st.is_finite()) || st <= 0.0 || b < a {
                return Err(pos.invalid(key, format!("range needs finite start <= stop and step > 0, got start = {a}, stop = {b}, step = {st}")));
            }
            let k = ((b - a) / st * (1.0 + 1e-12)).floor() as u64;
            if k > 10_000_000 {
                return Err(
                    pos.invalid(key, format!("range has {k} pressures, at most 1e7 allowed"))
                );
            }
            Ok((0..=k).map(|i| a + st * i as Real).collect())
        }
        other => Err(pos.invalid(
            key,
            format!("must be {{ start, stop, step }} or a list of numbers, got {other}"),
        )),
    }
}

/// Applies a raw `[protocol]` table over `base`.
pub fn apply_protocol(
    pos: &mut Positions,
    spec: &ProtocolSpec,
    base: &ProtocolParams,
) -> Result<ProtocolParams, SpecError> {
    let mut p = base.clone();
    if let Some(v) = pos.take("protocol.p_l0", &spec.p_l0) {
        p.schedule = schedule(pos, &v)?;
    }
    if let Some(m) = pos.take_choice(
        "protocol.mode",
        &spec.mode,
        &[("quasistatic", Mode::Quasistatic), ("ramped", Mode::Ramped)],
    )? {
        p.mode = m;
    }
    if let Some(v) = pos.take("protocol.rate", &spec.rate) {
        p.rate = v;
    }
    if let Some(v) = pos.take("protocol.compress", &spec.compress) {
        p.compress = Some(v);
    }
    p.validate().map_err(|e| pos.from_param(e))?;
    Ok(p)
}

/// Applies a raw `[relax]` table over `base`.
pub fn apply_relax(
    pos: &mut Positions,
    spec: &RelaxSpec,
    base: &RelaxParams,
) -> Result<RelaxParams, SpecError> {
    let mut r = base.clone();
    if let Some(m) = pos.take_choice(
        "relax.method",
        &spec.method,
        &[("fire", Method::Fire), ("damped", Method::Damped)],
    )? {
        r.method = m;
    }
    if let Some(v) = pos.take_count("relax.max_steps", &spec.max_steps, 1, 1_000_000_000_000)? {
        r.max_steps = v as u64;
    }
    macro_rules! real {
        ($key:literal, $field:ident) => {
            if let Some(v) = pos.take($key, &spec.$field) {
                r.$field = v;
            }
        };
    }
    real!("relax.tol", tol);
    real!("relax.dt_frac", dt_frac);
    real!("relax.fire_dt_max", fire_dt_max);
    real!("relax.damping", damping);
    real!("relax.skin", skin);
    r.validate().map_err(|e| pos.from_param(e))?;
    Ok(r)
}

/// Parses TOML text into `T`, mapping errors to [`SpecError::Parse`].
pub fn parse_toml<T: for<'de> Deserialize<'de>>(text: &str, path: &Path) -> Result<T, SpecError> {
    toml::from_str(text).map_err(|e| SpecError::Parse {
        path: path.to_path_buf(),
        message: e.to_string().trim_end().to_string(),
    })
}

impl Scenario {
    /// Parses and validates scene-file text.
    pub fn from_str(text: &str, path: &Path) -> Result<Scenario, SpecError> {
        let raw: SceneFile = parse_toml(text, path)?;
        let mut pos = Positions::new(text, path);
        let scene = apply_scene(&mut pos, &raw.scene, &SceneParams::default())?;
        let protocol = apply_protocol(&mut pos, &raw.protocol, &ProtocolParams::default())?;
        let relax = apply_relax(&mut pos, &raw.relax, &RelaxParams::default())?;
        Ok(Scenario {
            scene,
            protocol,
            relax,
        })
    }

    /// Reads, parses and validates a scene file.
    pub fn from_file(path: &Path) -> Result<Scenario, SpecError> {
        let text = std::fs::read_to_string(path).map_err(|source| SpecError::Read {
            path: path.to_path_buf(),
            source,
        })?;
        Self::from_str(&text, path)
    }

    /// Physics warnings a plan should show before running (not errors: the run may still be
    /// what the user wants).
    pub fn warnings(&self) -> Vec<String> {
        scene_warnings(&self.scene, &self.protocol)
    }
}

/// Warnings from the isolated-membrane prediction: springs stretched past twice the contact
/// range let `high`-friction membranes pass through each other (MODEL.md section 3), and law
/// `area` bursts at 2 eps tan(pi/n).
pub fn scene_warnings(scene: &SceneParams, protocol: &ProtocolParams) -> Vec<String> {
    let mut w = Vec::new();
    let pmax = protocol.schedule.iter().cloned().fold(0.0, Real::max);
    if let Some(pb) = scene.burst_p_l0() {
        if pmax >= pb {
            w.push(format!("law 'area' bursts at P*l0 = {pb:.4}; the schedule reaches {pmax}: the run will stop as burst"));
        }
    }
    if let Some(re) = crate::theory::equilibrium_radius(scene, pmax) {
        let stretch = re / scene.r0;
        if stretch > 2.0 * scene.contact_range {
            w.push(format!(
                "at P*l0 = {pmax} an isolated membrane stretches its springs to {stretch:.2} l0, beyond twice the contact range ({:.2} l0): points may pass through other membranes (tangled)",
                2.0 * scene.contact_range
            ));
        }
    }
    w
}

#[cfg(test)]
mod tests {
    use super::*;

    fn parse(t: &str) -> Result<Scenario, SpecError> {
        Scenario::from_str(t, Path::new("x.toml"))
    }

    #[test]
    fn issue_example_parses() {
        let s = parse(
            "[scene]\nn_membranes = 50\nn_points = 64\nr0 = 1.0\neps_l0 = 1000.0\nbox = 18.0\nfriction = \"high\"\npressure_law = \"l0\"\ncontact_range = 1.0\ncontact_stiffness = 10.0\nwall_stiffness = 10.0\nseed = 1\n[protocol]\np_l0 = { start = 0.0, stop = 60.0, step = 1.0 }\n[relax]\nmethod = \"fire\"\ntol = 1e-6\nmax_steps = 1000000\n",
        )
        .unwrap();
        assert_eq!(s.protocol.schedule.len(), 61);
        assert_eq!(s.protocol.schedule[60].to_bits(), 60.0f64.to_bits());
        assert_eq!(s.scene, SceneParams::default());
    }

    #[test]
    fn errors_name_key_range_and_position() {
        let e = parse("[scene]\neps_l0 = -3.0\n").unwrap_err();
        assert_eq!(
            e.to_string(),
            "x.toml:2:10: 'scene.eps_l0': must be a finite number in (0e0, 1e12], got -3"
        );
        let e = parse("[scene]\nfriction = \"sticky\"\n").unwrap_err();
        assert_eq!(
            e.to_string(),
            "x.toml:2:12: 'scene.friction': must be one of \"high\", \"zero\", got \"sticky\""
        );
        let e = parse("[protocol]\np_l0 = [0, 5, 3]\n").unwrap_err();
        assert!(
            e.to_string()
                .starts_with("x.toml:2:8: 'protocol.p_l0': pressures must be non-decreasing"),
            "{e}"
        );
        let e = parse("[scene]\nepsl0 = 3\n").unwrap_err();
        assert!(e.to_string().contains("unknown field `epsl0`"), "{e}");
        let e = parse("[scene]\nn_points = 2\n").unwrap_err();
        assert_eq!(
            e.to_string(),
            "x.toml:2:12: 'scene.n_points': must be an integer in [3, 65536], got 2"
        );
    }
}
