//! Input files: the raw TOML of a scene (`[scene]`, `[protocol]`, `[relax]`), parsed with spans,
//! then checked key by key against the [parameter registry](crate::params::registry) into a
//! [`Scenario`].
//!
//! Parse, then validate, then run: every error names the file, the line and column, the key and
//! the allowed range, e.g. `sweeps/x.toml:7:10: 'scene.eps_l0': must be a finite number in
//! (0e0, 1e12], got -3`. Unknown keys are errors too (a typo must not silently fall back to a
//! default). The sweep layer reuses these tables as its base and axes.

use crate::math::Real;
pub use crate::params::Scenario;
use crate::params::registry::{self, Key, Section};
use crate::params::{ParamError, ProtocolParams, SceneParams};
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
    #[error("{}: '{key}': {message}", at(path, *line, *col))]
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

/// A raw section table: key -> value with its position.
pub type Table = BTreeMap<String, Spanned<toml::Value>>;

/// A whole scene file.
#[derive(Clone, Debug, Default, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SceneFile {
    /// `[scene]`.
    #[serde(default)]
    pub scene: Table,
    /// `[protocol]`.
    #[serde(default)]
    pub protocol: Table,
    /// `[relax]`.
    #[serde(default)]
    pub relax: Table,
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
}

/// Applies one raw section table over `target`: unknown keys are errors, then every key of the
/// section that the table sets is parsed and checked ([`Key::parse`]), in registry order, and
/// finally the whole section is validated (limits that combine keys).
pub fn apply_section<T: 'static>(
    pos: &mut Positions,
    section: Section,
    keys: &'static [Key<T>],
    table: &Table,
    target: &mut T,
    validate: impl Fn(&T) -> Result<(), ParamError>,
) -> Result<(), SpecError> {
    let name = section.name();
    if let Some((k, v)) = table
        .iter()
        .find(|(k, _)| !keys.iter().any(|key| key.name == k.as_str()))
    {
        let known: Vec<&str> = keys.iter().map(|key| key.name).collect();
        return Err(pos.invalid_span(
            &v.span(),
            &format!("{name}.{k}"),
            format!("unknown key; [{name}] has {}", known.join(", ")),
        ));
    }
    for key in keys {
        if let Some(v) = table.get(key.name) {
            pos.set_span(key.dotted, v.span());
            let value = key
                .parse(v.get_ref())
                .map_err(|m| pos.invalid_span(&v.span(), key.dotted, m))?;
            key.set(target, value);
        }
    }
    validate(target).map_err(|e| pos.from_param(e))
}

/// Applies the three raw tables of a scene file over `base`.
pub fn apply_scenario(
    pos: &mut Positions,
    raw: &SceneFile,
    base: &Scenario,
) -> Result<Scenario, SpecError> {
    let mut s = base.clone();
    apply_section(
        pos,
        Section::Scene,
        registry::SCENE,
        &raw.scene,
        &mut s.scene,
        // each key's range here; the limits that combine keys once a sweep point's scene is
        // complete (its axes may set the keys they combine)
        |sc: &SceneParams| registry::validate(registry::SCENE, sc),
    )?;
    apply_section(
        pos,
        Section::Protocol,
        registry::PROTOCOL,
        &raw.protocol,
        &mut s.protocol,
        // ranges only, as for the scene (an axis may set the mode or the budget)
        |p: &ProtocolParams| registry::validate(registry::PROTOCOL, p),
    )?;
    apply_section(
        pos,
        Section::Relax,
        registry::RELAX,
        &raw.relax,
        &mut s.relax,
        crate::params::RelaxParams::validate,
    )?;
    Ok(s)
}

/// `path:line:col`, or `path` alone for a key the file does not set (line 0).
fn at(path: &Path, line: usize, col: usize) -> String {
    if line == 0 {
        path.display().to_string()
    } else {
        format!("{}:{line}:{col}", path.display())
    }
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
        let s = apply_scenario(&mut pos, &raw, &Scenario::default())?;
        // the limits that combine keys
        s.validate().map_err(|e| pos.from_param(e))?;
        Ok(s)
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
    if let Some(pb) = scene.burst_p_l0()
        && pmax >= pb
    {
        w.push(format!("law 'area' bursts at P*l0 = {pb:.4}; the schedule reaches {pmax}: the run will stop as burst"));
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
    fn full_scene_file_parses() {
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
            "x.toml:2:12: 'scene.friction': must be one of \"high\", \"zero\", \"mixed\", got \"sticky\""
        );
        let e = parse("[protocol]\np_l0 = [0, 5, 3]\n").unwrap_err();
        assert!(
            e.to_string()
                .starts_with("x.toml:2:8: 'protocol.p_l0': pressures must be non-decreasing"),
            "{e}"
        );
        let e = parse("[scene]\nepsl0 = 3\n").unwrap_err();
        assert!(
            e.to_string().starts_with(
                "x.toml:2:9: 'scene.epsl0': unknown key; [scene] has n_membranes, n_points,"
            ),
            "{e}"
        );
        let e = parse("[scene]\nn_points = 2.5\n").unwrap_err();
        assert_eq!(
            e.to_string(),
            "x.toml:2:12: 'scene.n_points': must be an integer, got 2.5"
        );
        let e = parse("[bogus]\n").unwrap_err();
        assert!(e.to_string().contains("unknown field `bogus`"), "{e}");
        let e = parse("[scene]\nn_points = 2\n").unwrap_err();
        assert_eq!(
            e.to_string(),
            "x.toml:2:12: 'scene.n_points': must be an integer in [3, 65536], got 2"
        );
    }
}
