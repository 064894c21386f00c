//! The parameter registry: one declaration per input key.
//!
//! Each [`Key`] names a key of a section (`[scene]`, `[protocol]`, `[relax]`, `[record]`), its
//! [`Kind`] (type and allowed range or values), its unit, a one-line meaning, whether a sweep
//! may vary it, and the field of the typed parameters it sets. Everything that handles keys
//! reads this table:
//!
//! * input files and sweep axes parse and check values with [`Key::parse`] ([`crate::spec`],
//!   [`crate::sweep`]);
//! * [`validate`] checks typed parameters built in code, with the same messages;
//! * every data and aggregate table carries the keys with [`Key::column`] as typed columns
//!   ([`crate::io::schema`]);
//! * `softgrain keys` prints [`markdown_table`], which the README embeds (a test keeps the two
//!   equal).
//!
//! A key's default is read from the section struct's `Default`, never written here.

use super::{
    Friction, Method, MixedRule, Mode, ParamError, Placement, PressureLaw, ProtocolParams,
    RecordParams, RelaxParams, Scenario, SceneParams,
};
use crate::math::Real;
use std::fmt;
use std::sync::Arc;

/// A section of an input file.
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub enum Section {
    /// `[scene]`: physics.
    Scene,
    /// `[protocol]`: what happens after placement.
    Protocol,
    /// `[relax]`: numerics.
    Relax,
    /// `[record]` (sweeps only): what each replica writes.
    Record,
}

impl Section {
    /// The table name in files.
    pub fn name(self) -> &'static str {
        match self {
            Section::Scene => "scene",
            Section::Protocol => "protocol",
            Section::Relax => "relax",
            Section::Record => "record",
        }
    }
}

/// Type and allowed values of a key.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Kind {
    /// An integer in `[lo, hi]`.
    Int {
        /// Smallest allowed value.
        lo: i64,
        /// Largest allowed value.
        hi: i64,
    },
    /// An integer in `[lo, hi]`, or absent.
    OptInt {
        /// Smallest allowed value.
        lo: i64,
        /// Largest allowed value.
        hi: i64,
    },
    /// A finite number in `[lo, hi]`, or `(lo, hi]` when `open`.
    Real {
        /// Lower bound.
        lo: Real,
        /// Upper bound (included).
        hi: Real,
        /// The lower bound is excluded.
        open: bool,
    },
    /// A finite number as [`Kind::Real`], or absent.
    OptReal {
        /// Lower bound.
        lo: Real,
        /// Upper bound (included).
        hi: Real,
        /// The lower bound is excluded.
        open: bool,
    },
    /// One of these names.
    Choice(&'static [&'static str]),
    /// `true` or `false`.
    Bool,
    /// A pressure schedule: `{ start, stop, step }` or a list of numbers, non-decreasing, each
    /// in `[0, 1e9]`, 1 to 100000 entries.
    Schedule,
    /// A list of 1 to 16 increasing fractions, each in `(0, 1)`.
    Fractions,
}

/// A key's value (what [`Key::parse`] returns and [`Key::get`] reads).
#[derive(Clone, Debug, PartialEq)]
pub enum Value {
    /// [`Kind::Int`].
    Int(i64),
    /// [`Kind::OptInt`].
    OptInt(Option<i64>),
    /// [`Kind::Real`].
    Real(Real),
    /// [`Kind::OptReal`].
    OptReal(Option<Real>),
    /// [`Kind::Choice`].
    Choice(&'static str),
    /// [`Kind::Bool`].
    Bool(bool),
    /// [`Kind::Schedule`] and [`Kind::Fractions`].
    Schedule(Arc<[Real]>),
}

/// Numbers as people write them: `0.3`, `1000`, `1e-6`, `1e12`.
pub fn fmt_real(x: Real) -> String {
    if x != 0.0 && !(1e-3..1e6).contains(&x.abs()) {
        format!("{x:e}")
    } else {
        format!("{x}")
    }
}

impl fmt::Display for Value {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Value::Int(i) | Value::OptInt(Some(i)) => write!(f, "{i}"),
            Value::Real(x) | Value::OptReal(Some(x)) => f.write_str(&fmt_real(*x)),
            Value::OptInt(None) | Value::OptReal(None) => f.write_str("none"),
            Value::Choice(s) => write!(f, "\"{s}\""),
            Value::Bool(b) => write!(f, "{b}"),
            Value::Schedule(v) => f.write_str(&schedule_text(v)),
        }
    }
}

/// A schedule as its input form: `{ start, stop, step }` when it is one, else a list.
fn schedule_text(v: &[Real]) -> String {
    if v.len() >= 3 {
        let step = v[1] - v[0];
        let even = step > 0.0
            && v.iter()
                .enumerate()
                .all(|(i, p)| (p - (v[0] + step * i as Real)).abs() <= 1e-9 * step.abs());
        if even {
            return format!(
                "{{ start = {}, stop = {}, step = {} }}",
                fmt_real(v[0]),
                fmt_real(v[v.len() - 1]),
                fmt_real(step)
            );
        }
    }
    let items: Vec<String> = v.iter().map(|x| fmt_real(*x)).collect();
    format!("[{}]", items.join(", "))
}

/// Whether a sweep may vary a key.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Axis {
    /// Any sweep axis or zip group may list values of it.
    Yes,
    /// Not an axis, for this reason.
    No(&'static str),
}

/// One key: what it is, and how it maps onto the field of `T` it sets.
pub struct Key<T: 'static> {
    /// Its section.
    pub section: Section,
    /// The key in its table, which is also its axis and column name.
    pub name: &'static str,
    /// `section.name`, as error messages spell it.
    pub dotted: &'static str,
    /// Type and allowed values.
    pub kind: Kind,
    /// Unit (`r0` length, `F` force as E and P*l0, `l0`, `eps`, `1`, `count`, ...).
    pub unit: &'static str,
    /// One-line meaning, with the trade-off where there is one.
    pub doc: &'static str,
    /// Whether a sweep may vary it.
    pub axis: Axis,
    /// Written as a typed column into every table (a parameter of the replica).
    pub column: bool,
    get: fn(&T) -> Value,
    set: fn(&mut T, Value),
}

impl<T: 'static> fmt::Debug for Key<T> {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.debug_struct("Key").field("dotted", &self.dotted).finish()
    }
}

/// Conversion between a field type and [`Value`].
trait Field: Sized {
    fn to_value(&self) -> Value;
    fn from_value(v: Value) -> Option<Self>;
}

impl Field for Real {
    fn to_value(&self) -> Value {
        Value::Real(*self)
    }
    fn from_value(v: Value) -> Option<Self> {
        match v {
            Value::Real(x) => Some(x),
            _ => None,
        }
    }
}

impl Field for Option<Real> {
    fn to_value(&self) -> Value {
        Value::OptReal(*self)
    }
    fn from_value(v: Value) -> Option<Self> {
        match v {
            Value::OptReal(x) => Some(x),
            _ => None,
        }
    }
}

impl Field for bool {
    fn to_value(&self) -> Value {
        Value::Bool(*self)
    }
    fn from_value(v: Value) -> Option<Self> {
        match v {
            Value::Bool(b) => Some(b),
            _ => None,
        }
    }
}

impl Field for Arc<[Real]> {
    fn to_value(&self) -> Value {
        Value::Schedule(self.clone())
    }
    fn from_value(v: Value) -> Option<Self> {
        match v {
            Value::Schedule(s) => Some(s),
            _ => None,
        }
    }
}

macro_rules! int_field {
    ($($t:ty),*) => {$(
        impl Field for $t {
            fn to_value(&self) -> Value {
                Value::Int(i64::try_from(*self).unwrap_or(i64::MAX))
            }
            fn from_value(v: Value) -> Option<Self> {
                match v {
                    Value::Int(i) => <$t>::try_from(i).ok(),
                    _ => None,
                }
            }
        }
        impl Field for Option<$t> {
            fn to_value(&self) -> Value {
                Value::OptInt(self.map(|x| i64::try_from(x).unwrap_or(i64::MAX)))
            }
            fn from_value(v: Value) -> Option<Self> {
                match v {
                    Value::OptInt(None) => Some(None),
                    Value::OptInt(Some(i)) => <$t>::try_from(i).ok().map(Some),
                    _ => None,
                }
            }
        }
    )*};
}
int_field!(usize, u64, u32);

macro_rules! choice_field {
    ($($t:ty),*) => {$(
        impl Field for $t {
            fn to_value(&self) -> Value {
                Value::Choice(self.name())
            }
            fn from_value(v: Value) -> Option<Self> {
                match v {
                    Value::Choice(s) => <$t>::from_name(s),
                    _ => None,
                }
            }
        }
    )*};
}
choice_field!(Friction, MixedRule, PressureLaw, Mode, Method, Placement);

/// Declares one key of a section: `key!(Section, "name", field, kind, "unit", axis, column,
/// "doc")`.
macro_rules! key {
    ($sec:ident, $name:literal, $field:ident, $kind:expr, $unit:literal, $axis:expr, $col:expr, $doc:literal) => {
        Key {
            section: Section::$sec,
            name: $name,
            dotted: concat!(stringify_section!($sec), ".", $name),
            kind: $kind,
            unit: $unit,
            doc: $doc,
            axis: $axis,
            column: $col,
            get: |t| Field::to_value(&t.$field),
            set: |t, v| {
                t.$field = Field::from_value(v).expect("a value parsed for this key's kind")
            },
        }
    };
}

macro_rules! stringify_section {
    (Scene) => {
        "scene"
    };
    (Protocol) => {
        "protocol"
    };
    (Relax) => {
        "relax"
    };
    (Record) => {
        "record"
    };
}

const fn real(lo: Real, hi: Real) -> Kind {
    Kind::Real {
        lo,
        hi,
        open: false,
    }
}

const fn positive(hi: Real) -> Kind {
    Kind::Real {
        lo: 0.0,
        hi,
        open: true,
    }
}

const SEED_NOT_AXIS: Axis = Axis::No("use the top-level 'seeds' (a count or a list)");

/// The keys of `[scene]` (MODEL.md sections 1-4).
pub static SCENE: &[Key<SceneParams>] = &[
    key!(
        Scene,
        "n_membranes",
        n_membranes,
        Kind::Int {
            lo: 1,
            hi: 1_000_000
        },
        "count",
        Axis::Yes,
        true,
        "N, membranes in the box."
    ),
    key!(
        Scene,
        "n_points",
        n_points,
        Kind::Int { lo: 3, hi: 65_536 },
        "count",
        Axis::Yes,
        true,
        "n, mass points per membrane; resolves the contact geometry better at proportional cost."
    ),
    key!(
        Scene,
        "r0",
        r0,
        positive(1e6),
        "r0",
        Axis::Yes,
        true,
        "Radius of an unstretched membrane (the length unit)."
    ),
    key!(
        Scene,
        "eps_l0",
        eps_l0,
        positive(1e12),
        "F",
        Axis::Yes,
        true,
        "E = eps*l0, the spring stiffness as a force (the force unit of P*l0)."
    ),
    key!(
        Scene,
        "box",
        box_size,
        positive(1e9),
        "r0",
        Axis::Yes,
        true,
        "L, side of the square box [0, L]^2."
    ),
    key!(
        Scene,
        "friction",
        friction,
        Kind::Choice(Friction::NAMES),
        "category",
        Axis::Yes,
        true,
        "\"high\": points repel points, surfaces interlock (type I); \"zero\": points against the other polygon, surfaces slide (type II); \"mixed\": a fraction high_fraction of the membranes frictional."
    ),
    key!(
        Scene,
        "pressure_law",
        pressure_law,
        Kind::Choice(PressureLaw::NAMES),
        "category",
        Axis::Yes,
        true,
        "\"l0\": constant push P*l0/2 per spring end (the paper's eq. 1); \"area\": true hydrostatic pressure -P dA/dx."
    ),
    key!(
        Scene,
        "contact_range",
        contact_range,
        positive(100.0),
        "l0",
        Axis::Yes,
        true,
        "d_c in units of l0; below about half the stretched spring length membranes pass through each other (tangled)."
    ),
    key!(
        Scene,
        "contact_stiffness",
        contact_stiffness,
        positive(1e9),
        "eps",
        Axis::Yes,
        true,
        "k_c in units of eps; stiffer is closer to hard contacts, and sets a smaller MD step through k_max."
    ),
    key!(
        Scene,
        "wall_stiffness",
        wall_stiffness,
        positive(1e9),
        "eps",
        Axis::Yes,
        true,
        "k_w in units of eps; also bounds the MD step through k_max."
    ),
    key!(
        Scene,
        "mass",
        mass,
        positive(1e12),
        "m",
        Axis::Yes,
        true,
        "Mass of one point; only ramped dynamics depend on it."
    ),
    key!(
        Scene,
        "seed",
        seed,
        Kind::Int {
            lo: 0,
            hi: i64::MAX
        },
        "seed",
        SEED_NOT_AXIS,
        true,
        "Seed of the initial placement (a sweep derives it from its master seed)."
    ),
    key!(
        Scene,
        "placement",
        placement,
        Kind::Choice(Placement::NAMES),
        "category",
        Axis::Yes,
        true,
        "\"random\": random centres, then overlap removal (disordered at any density); \"lattice\": jittered lattice sites."
    ),
    key!(
        Scene,
        "high_fraction",
        high_fraction,
        Kind::OptReal {
            lo: 0.0,
            hi: 1.0,
            open: false
        },
        "1",
        Axis::Yes,
        true,
        "Friction \"mixed\" only (and needed there): fraction f of frictional membranes, round(f N) chosen by the seed (rule \"pairs\": of frictional membrane pairs)."
    ),
    key!(
        Scene,
        "mixed_rule",
        mixed_rule,
        Kind::Choice(MixedRule::NAMES),
        "category",
        Axis::Yes,
        true,
        "Friction \"mixed\" only: a contact is frictional when \"both\" membranes are (default), \"either\" is, or its pair is one of the seeded fraction (\"pairs\")."
    ),
];

/// The keys of `[protocol]` (MODEL.md section 5).
pub static PROTOCOL: &[Key<ProtocolParams>] = &[
    key!(
        Protocol,
        "p_l0",
        schedule,
        Kind::Schedule,
        "F",
        Axis::No("the schedule is part of [protocol]"),
        false,
        "Recorded pressures P*l0, non-decreasing."
    ),
    key!(
        Protocol,
        "mode",
        mode,
        Kind::Choice(Mode::NAMES),
        "category",
        Axis::Yes,
        true,
        "\"quasistatic\": relax at every pressure; \"ramped\": damped dynamics with P*l0 rising at `rate`; \"finite\": at most `budget` relaxer steps at every pressure."
    ),
    key!(
        Protocol,
        "budget",
        budget,
        Kind::OptInt {
            lo: 1,
            hi: 1_000_000_000_000
        },
        "count",
        Axis::Yes,
        true,
        "Finite only (and required there): relaxer steps per pressure; a relaxation they end is recorded as budget, not as a failure. In an axis, \"none\" for the other modes."
    ),
    key!(
        Protocol,
        "rate",
        rate,
        positive(1e9),
        "F/time",
        Axis::Yes,
        true,
        "Ramped only: P*l0 per unit time; slower is closer to quasi-static and proportionally dearer."
    ),
    key!(
        Protocol,
        "compress",
        compress,
        Kind::OptReal {
            lo: 0.0,
            hi: 0.2,
            open: true
        },
        "1",
        Axis::Yes,
        true,
        "dL/L of the compression protocol at the last pressure (K from L(1 -+ dL/L)); none: no compression."
    ),
    key!(
        Protocol,
        "shear",
        shear,
        Kind::OptReal {
            lo: 0.0,
            hi: 0.2,
            open: true
        },
        "1",
        Axis::Yes,
        true,
        "Strain g of the pure-shear protocol at the last pressure (box L(1 -+ g/2) x L/(1 -+ g/2), area kept; G from the deviatoric wall pressure); none: no shear."
    ),
];

/// The keys of `[relax]` (numerics: results must not depend on them beyond `tol`).
pub static RELAX: &[Key<RelaxParams>] = &[
    key!(
        Relax,
        "method",
        method,
        Kind::Choice(Method::NAMES),
        "category",
        Axis::Yes,
        true,
        "\"fire\" (FIRE 2.0) or \"damped\" (damped velocity Verlet, 13-31x more steps)."
    ),
    key!(
        Relax,
        "tol",
        tol,
        real(1e-15, 1.0),
        "1",
        Axis::Yes,
        true,
        "Largest point force at convergence, relative to max(P*l0, 1e-3 E); each decade costs 10-25% more steps."
    ),
    key!(
        Relax,
        "max_steps",
        max_steps,
        Kind::Int {
            lo: 1,
            hi: 1_000_000_000_000
        },
        "count",
        Axis::Yes,
        true,
        "Step budget per relaxation; a relaxation that runs out is recorded as max_steps."
    ),
    key!(
        Relax,
        "dt_frac",
        dt_frac,
        positive(1.0),
        "sqrt(m/k_max)",
        Axis::Yes,
        true,
        "MD step dt_md in units of sqrt(m / k_max); larger is faster and less stable."
    ),
    key!(
        Relax,
        "fire_dt_max",
        fire_dt_max,
        real(1.0, 20.0),
        "dt_md",
        Axis::Yes,
        true,
        "FIRE's largest step in MD steps; 10 folds stiff membranes."
    ),
    key!(
        Relax,
        "damping",
        damping,
        positive(10.0),
        "sqrt(k_max/m)",
        Axis::Yes,
        true,
        "Damping rate of `damped` and of ramped runs."
    ),
    key!(
        Relax,
        "skin",
        skin,
        positive(10.0),
        "d_c",
        Axis::Yes,
        true,
        "Verlet-list skin; larger means fewer rebuilds but more candidate pairs."
    ),
];

const NOT_AN_AXIS: Axis = Axis::No("what a sweep records is the same for every replica");

/// The keys of `[record]`.
pub static RECORD: &[Key<RecordParams>] = &[
    key!(
        Record,
        "membranes",
        membranes,
        Kind::Bool,
        "1",
        NOT_AN_AXIS,
        false,
        "Write the per-membrane table (areas, perimeters, centroids, contacts, F_a)."
    ),
    key!(
        Record,
        "contacts",
        contacts,
        Kind::Bool,
        "1",
        NOT_AN_AXIS,
        false,
        "Write the per-contact table (the force of every membrane pair in contact)."
    ),
    key!(
        Record,
        "snapshots_every",
        snapshots_every,
        Kind::Int {
            lo: 0,
            hi: 1_000_000
        },
        "count",
        NOT_AN_AXIS,
        false,
        "Point positions every k-th record and at the last one (0: none); render and movie need them."
    ),
    key!(
        Record,
        "snapshot_seeds",
        snapshot_seeds,
        Kind::OptInt {
            lo: 1,
            hi: 1_000_000
        },
        "count",
        NOT_AN_AXIS,
        false,
        "Snapshots only for the first K seeds of each grid point (none: all)."
    ),
    key!(
        Record,
        "channels",
        channels,
        Kind::Bool,
        "1",
        NOT_AN_AXIS,
        false,
        "Analyse the pore space for open channels at every record (steps columns pore_*, the channels table)."
    ),
    key!(
        Record,
        "channel_probe",
        channel_probe,
        positive(10.0),
        "r0",
        NOT_AN_AXIS,
        false,
        "Probe diameter w of the channel analysis (a solute's size): open where w fits between membranes thickened by d_c/2."
    ),
    key!(
        Record,
        "open_force",
        open_force,
        positive(1.0),
        "1",
        NOT_AN_AXIS,
        false,
        "Channel analysis: a contact carrying less than this fraction of the record's mean contact force counts as open (steps open_contact_fraction)."
    ),
    key!(
        Record,
        "onset",
        onset,
        Kind::Fractions,
        "1",
        NOT_AN_AXIS,
        false,
        "Fractions of the final wall force whose first crossing during inflation gives the onset P*l0 and Z of each replica (replicas onset_*, agg/onset)."
    ),
];

impl<T: 'static> Key<T> {
    /// The value of this key in `t`.
    pub fn get(&self, t: &T) -> Value {
        (self.get)(t)
    }

    /// Sets this key in `t` to a value checked by [`Key::check`] (or returned by
    /// [`Key::parse`]).
    pub fn set(&self, t: &mut T, v: Value) {
        (self.set)(t, v)
    }

    /// Parses a TOML value of this key and checks it; the error says what is allowed.
    pub fn parse(&self, v: &toml::Value) -> Result<Value, String> {
        let value = self.kind.parse(v)?;
        self.kind.check(&value)?;
        Ok(value)
    }

    /// Checks a value against the allowed range.
    pub fn check(&self, v: &Value) -> Result<(), String> {
        self.kind.check(v)
    }
}

impl Kind {
    fn parse(&self, v: &toml::Value) -> Result<Value, String> {
        let number = || {
            v.as_float()
                .or_else(|| v.as_integer().map(|i| i as Real))
                .ok_or_else(|| format!("must be a number, got {v}"))
        };
        let integer = || {
            v.as_integer()
                .ok_or_else(|| format!("must be an integer, got {v}"))
        };
        Ok(match self {
            Kind::Int { .. } => Value::Int(integer()?),
            Kind::OptInt { .. } if v.as_str() == Some("none") => Value::OptInt(None),
            Kind::OptReal { .. } if v.as_str() == Some("none") => Value::OptReal(None),
            Kind::OptInt { .. } => Value::OptInt(Some(integer()?)),
            Kind::Real { .. } => Value::Real(number()?),
            Kind::OptReal { .. } => Value::OptReal(Some(number()?)),
            Kind::Bool => Value::Bool(
                v.as_bool()
                    .ok_or_else(|| format!("must be true or false, got {v}"))?,
            ),
            Kind::Choice(names) => match v.as_str().and_then(|s| names.iter().find(|n| **n == s)) {
                Some(n) => Value::Choice(n),
                None => return Err(format!("must be one of {}, got {v}", quoted(names))),
            },
            Kind::Schedule => Value::Schedule(parse_schedule(v)?.into()),
            Kind::Fractions => match v {
                toml::Value::Array(_) => Value::Schedule(parse_schedule(v)?.into()),
                _ => return Err(format!("must be a list of fractions, got {v}")),
            },
        })
    }

    fn check(&self, v: &Value) -> Result<(), String> {
        match (self, v) {
            (Kind::Int { lo, hi }, Value::Int(x))
            | (Kind::OptInt { lo, hi }, Value::OptInt(Some(x))) => {
                if x < lo || x > hi {
                    return Err(format!("must be an integer in [{lo}, {hi}], got {x}"));
                }
            }
            (Kind::OptInt { .. }, Value::OptInt(None))
            | (Kind::OptReal { .. }, Value::OptReal(None)) => {}
            (Kind::Real { lo, hi, open }, Value::Real(x))
            | (Kind::OptReal { lo, hi, open }, Value::OptReal(Some(x))) => {
                let above = if *open { x > lo } else { x >= lo };
                if !(x.is_finite() && above && x <= hi) {
                    let lb = if *open { "(" } else { "[" };
                    return Err(format!(
                        "must be a finite number in {lb}{lo:e}, {hi:e}], got {}",
                        fmt_real(*x)
                    ));
                }
            }
            (Kind::Choice(names), Value::Choice(s)) => {
                if !names.contains(s) {
                    return Err(format!("must be one of {}, got \"{s}\"", quoted(names)));
                }
            }
            (Kind::Bool, Value::Bool(_)) => {}
            (Kind::Schedule, Value::Schedule(s)) => check_schedule(s)?,
            (Kind::Fractions, Value::Schedule(s)) => check_fractions(s)?,
            (kind, v) => return Err(format!("a {v:?} is not a value of kind {kind:?}")),
        }
        Ok(())
    }

    /// What the key accepts, for the key table.
    pub fn describe(&self) -> String {
        match self {
            Kind::Int { lo, hi } => format!("integer in [{lo}, {}]", big(*hi)),
            Kind::OptInt { lo, hi } => format!("integer in [{lo}, {}], optional", big(*hi)),
            Kind::Real { lo, hi, open } | Kind::OptReal { lo, hi, open } => {
                let lb = if *open { "(" } else { "[" };
                let opt = if matches!(self, Kind::OptReal { .. }) {
                    ", optional"
                } else {
                    ""
                };
                format!("number in {lb}{}, {}]{opt}", fmt_real(*lo), fmt_real(*hi))
            }
            Kind::Choice(names) => quoted(names).replace(", ", " \\| "),
            Kind::Bool => "true \\| false".into(),
            Kind::Fractions => {
                format!("a list of 1 to {MAX_FRACTIONS} increasing numbers in (0, 1)")
            }
            Kind::Schedule => format!(
                "{{ start, stop, step }} or a list, 1 to {MAX_PRESSURES} pressures in [0, 1e9]"
            ),
        }
    }
}

fn big(x: i64) -> String {
    if x == i64::MAX {
        "2^63-1".into()
    } else if x >= 1_000_000 && x % 10i64.pow(x.ilog10()) == 0 {
        format!("1e{}", x.ilog10())
    } else {
        x.to_string()
    }
}

fn quoted(names: &[&str]) -> String {
    names
        .iter()
        .map(|n| format!("\"{n}\""))
        .collect::<Vec<_>>()
        .join(", ")
}

/// Longest schedule accepted (every pressure is a relaxation and a record).
pub const MAX_PRESSURES: usize = 100_000;

fn parse_schedule(v: &toml::Value) -> Result<Vec<Real>, String> {
    let num = |x: &toml::Value| x.as_float().or_else(|| x.as_integer().map(|i| i as Real));
    match v {
        toml::Value::Array(a) => a
            .iter()
            .map(|x| num(x).ok_or_else(|| format!("list entries must be numbers, got {x}")))
            .collect(),
        toml::Value::Table(t) => {
            if let Some(k) = t
                .keys()
                .find(|k| !["start", "stop", "step"].contains(&k.as_str()))
            {
                return Err(format!(
                    "unknown key '{k}': a range has 'start', 'stop' and 'step'"
                ));
            }
            let get = |k: &str| {
                t.get(k)
                    .and_then(num)
                    .ok_or_else(|| format!("a range needs a number '{k}'"))
            };
            let (a, b, st) = (get("start")?, get("stop")?, get("step")?);
            if !(a.is_finite() && b.is_finite() && st.is_finite()) || st <= 0.0 || b < a {
                return Err(format!(
                    "range needs finite start <= stop and step > 0, got start = {a}, stop = {b}, step = {st}"
                ));
            }
            let k = ((b - a) / st * (1.0 + 1e-12)).floor();
            if k >= MAX_PRESSURES as Real {
                return Err(format!(
                    "range has {} pressures, at most {MAX_PRESSURES} allowed",
                    k + 1.0
                ));
            }
            Ok((0..=k as u64).map(|i| a + st * i as Real).collect())
        }
        other => Err(format!(
            "must be {{ start, stop, step }} or a list of numbers, got {other}"
        )),
    }
}

/// Most entries of a [`Kind::Fractions`] list.
pub const MAX_FRACTIONS: usize = 16;

/// Checks a list of fractions as [`Kind::Fractions`] does (1 to 16, increasing, in (0, 1)).
pub fn check_fractions(s: &[Real]) -> Result<(), String> {
    if s.is_empty() || s.len() > MAX_FRACTIONS {
        return Err(format!(
            "needs 1 to {MAX_FRACTIONS} fractions, got {}",
            s.len()
        ));
    }
    if let Some((k, f)) = s
        .iter()
        .enumerate()
        .find(|(_, f)| !(f.is_finite() && **f > 0.0 && **f < 1.0))
    {
        return Err(format!(
            "fractions must be numbers in (0, 1), got {} (entry {k})",
            fmt_real(*f)
        ));
    }
    if let Some(k) = s.windows(2).position(|w| w[1] <= w[0]) {
        return Err(format!(
            "fractions must be increasing, got {} after {} (entry {})",
            fmt_real(s[k + 1]),
            fmt_real(s[k]),
            k + 1
        ));
    }
    Ok(())
}

fn check_schedule(s: &[Real]) -> Result<(), String> {
    if s.is_empty() || s.len() > MAX_PRESSURES {
        return Err(format!(
            "needs 1 to {MAX_PRESSURES} pressures, got {}",
            s.len()
        ));
    }
    if let Some((k, p)) = s
        .iter()
        .enumerate()
        .find(|(_, p)| !(p.is_finite() && **p >= 0.0 && **p <= 1e9))
    {
        return Err(format!(
            "pressures must be finite numbers in [0e0, 1e9], got {} (entry {k})",
            fmt_real(*p)
        ));
    }
    for (k, w) in s.windows(2).enumerate() {
        if w[1] < w[0] {
            return Err(format!(
                "pressures must be non-decreasing, got {} after {} (entry {})",
                w[1],
                w[0],
                k + 1
            ));
        }
    }
    Ok(())
}

/// Checks every key of a section struct; the first failure names its key.
pub fn validate<T: 'static>(keys: &[Key<T>], t: &T) -> Result<(), ParamError> {
    for k in keys {
        k.check(&k.get(t)).map_err(|message| ParamError {
            key: k.dotted,
            message,
        })?;
    }
    Ok(())
}

/// A key of any section of a [`Scenario`].
#[derive(Clone, Copy, Debug)]
pub enum AnyKey {
    /// A `[scene]` key.
    Scene(&'static Key<SceneParams>),
    /// A `[protocol]` key.
    Protocol(&'static Key<ProtocolParams>),
    /// A `[relax]` key.
    Relax(&'static Key<RelaxParams>),
}

macro_rules! any {
    ($self:expr, $k:ident => $e:expr) => {
        match $self {
            AnyKey::Scene($k) => $e,
            AnyKey::Protocol($k) => $e,
            AnyKey::Relax($k) => $e,
        }
    };
}

impl AnyKey {
    /// The key's name in its table (its axis and column name).
    pub fn name(self) -> &'static str {
        any!(self, k => k.name)
    }
    /// `section.name`.
    pub fn dotted(self) -> &'static str {
        any!(self, k => k.dotted)
    }
    /// Type and allowed values.
    pub fn kind(self) -> Kind {
        any!(self, k => k.kind)
    }
    /// Unit.
    pub fn unit(self) -> &'static str {
        any!(self, k => k.unit)
    }
    /// Meaning.
    pub fn doc(self) -> &'static str {
        any!(self, k => k.doc)
    }
    /// Whether a sweep may vary it.
    pub fn axis(self) -> Axis {
        any!(self, k => k.axis)
    }
    /// Whether every table carries it as a column.
    pub fn column(self) -> bool {
        any!(self, k => k.column)
    }
    /// Its value in `s`.
    pub fn get(self, s: &Scenario) -> Value {
        self.get_in(&s.scene, &s.protocol, &s.relax)
    }
    /// Its value in the section structs of a scenario.
    pub fn get_in(
        self,
        scene: &SceneParams,
        protocol: &ProtocolParams,
        relax: &RelaxParams,
    ) -> Value {
        match self {
            AnyKey::Scene(k) => k.get(scene),
            AnyKey::Protocol(k) => k.get(protocol),
            AnyKey::Relax(k) => k.get(relax),
        }
    }
    /// Sets it in `s` (the value must come from [`AnyKey::parse`] or pass [`AnyKey::check`]).
    pub fn set(self, s: &mut Scenario, v: Value) {
        match self {
            AnyKey::Scene(k) => k.set(&mut s.scene, v),
            AnyKey::Protocol(k) => k.set(&mut s.protocol, v),
            AnyKey::Relax(k) => k.set(&mut s.relax, v),
        }
    }
    /// Parses and checks a TOML value.
    pub fn parse(self, v: &toml::Value) -> Result<Value, String> {
        any!(self, k => k.parse(v))
    }
}

/// Every key of a scenario, in section order.
pub fn all() -> impl Iterator<Item = AnyKey> {
    SCENE
        .iter()
        .map(AnyKey::Scene)
        .chain(PROTOCOL.iter().map(AnyKey::Protocol))
        .chain(RELAX.iter().map(AnyKey::Relax))
}

/// The scenario key with this bare name.
pub fn find(name: &str) -> Option<AnyKey> {
    all().find(|k| k.name() == name)
}

/// Names of the keys a sweep may vary.
pub fn axis_names() -> Vec<&'static str> {
    all()
        .filter(|k| k.axis() == Axis::Yes)
        .map(|k| k.name())
        .collect()
}

/// The keys every table carries as columns, in column order.
pub fn columns() -> impl Iterator<Item = AnyKey> {
    all().filter(|k| k.column())
}

fn markdown_rows<T: Default + 'static>(keys: &[Key<T>], out: &mut String) {
    let d = T::default();
    for k in keys {
        let axis = match k.axis {
            Axis::Yes => "yes",
            Axis::No(_) => "no",
        };
        out.push_str(&format!(
            "| `{}` | {} | `{}` | {} | {} | {} |\n",
            k.dotted,
            k.kind.describe(),
            k.get(&d),
            k.unit,
            axis,
            k.doc.replace('|', "\\|")
        ));
    }
}

/// The key table of the README (`softgrain keys`): every key with its allowed values, default,
/// unit, whether a sweep may vary it, and its meaning.
pub fn markdown_table() -> String {
    let mut s = String::from(
        "| key | allowed | default | unit | axis | meaning |\n|---|---|---|---|---|---|\n",
    );
    markdown_rows(SCENE, &mut s);
    markdown_rows(PROTOCOL, &mut s);
    markdown_rows(RELAX, &mut s);
    markdown_rows(RECORD, &mut s);
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_are_unique_and_dotted_names_match() {
        let mut names: Vec<&str> = all().map(|k| k.name()).collect();
        names.extend(RECORD.iter().map(|k| k.name));
        let n = names.len();
        names.sort_unstable();
        names.dedup();
        assert_eq!(names.len(), n, "a key name appears twice");
        for k in all() {
            let sec = match k {
                AnyKey::Scene(_) => "scene",
                AnyKey::Protocol(_) => "protocol",
                AnyKey::Relax(_) => "relax",
            };
            assert_eq!(k.dotted(), format!("{sec}.{}", k.name()));
        }
    }

    #[test]
    fn every_default_passes_its_own_check_and_round_trips() {
        let s = Scenario::default();
        for k in all() {
            let v = k.get(&s);
            k.kind()
                .check(&v)
                .unwrap_or_else(|e| panic!("{}: {e}", k.dotted()));
            let mut t = s.clone();
            k.set(&mut t, v.clone());
            assert_eq!(t, s, "{}", k.dotted());
        }
    }

    #[test]
    fn parse_checks_type_and_range() {
        let k = find("eps_l0").unwrap();
        assert_eq!(k.parse(&toml::Value::Integer(300)), Ok(Value::Real(300.0)));
        assert_eq!(
            k.parse(&toml::Value::Float(-3.0)).unwrap_err(),
            "must be a finite number in (0e0, 1e12], got -3"
        );
        assert_eq!(
            k.parse(&toml::Value::String("x".into())).unwrap_err(),
            "must be a number, got \"x\""
        );
        let f = find("friction").unwrap();
        assert_eq!(
            f.parse(&toml::Value::String("sticky".into())).unwrap_err(),
            "must be one of \"high\", \"zero\", \"mixed\", got \"sticky\""
        );
        let n = find("n_points").unwrap();
        assert_eq!(
            n.parse(&toml::Value::Float(3.5)).unwrap_err(),
            "must be an integer, got 3.5"
        );
        let c = find("compress").unwrap();
        assert_eq!(
            c.parse(&toml::Value::Float(0.01)),
            Ok(Value::OptReal(Some(0.01)))
        );
        let mut s = Scenario::default();
        c.set(&mut s, Value::OptReal(Some(0.01)));
        assert_eq!(s.protocol.compress, Some(0.01));
    }

    #[test]
    fn schedule_forms() {
        let k = find("p_l0").unwrap();
        let t: toml::Value = toml::from_str("v = { start = 0, stop = 1, step = 0.25 }").unwrap();
        assert_eq!(
            k.parse(&t["v"]),
            Ok(Value::Schedule(vec![0.0, 0.25, 0.5, 0.75, 1.0].into()))
        );
        assert_eq!(
            Value::Schedule(vec![0.0, 0.25, 0.5, 0.75, 1.0].into()).to_string(),
            "{ start = 0, stop = 1, step = 0.25 }"
        );
        assert_eq!(Value::Schedule(vec![0.0, 5.0].into()).to_string(), "[0, 5]");
        let t: toml::Value = toml::from_str("v = { start = 0, stop = 1e9, step = 1e-3 }").unwrap();
        assert!(k.parse(&t["v"]).unwrap_err().contains("at most 100000"));
        let t: toml::Value = toml::from_str("v = [0, nan]").unwrap();
        assert_eq!(
            k.parse(&t["v"]).unwrap_err(),
            "pressures must be finite numbers in [0e0, 1e9], got NaN (entry 1)"
        );
    }

    #[test]
    fn key_table_lists_every_key_with_its_default() {
        let t = markdown_table();
        for k in all() {
            assert!(
                t.contains(&format!("| `{}` |", k.dotted())),
                "{}",
                k.dotted()
            );
        }
        assert!(
            t.contains("| `scene.eps_l0` | number in (0, 1e12] | `1000` | F | yes |"),
            "{t}"
        );
        assert!(
            t.contains("| `relax.tol` | number in [1e-15, 1] | `1e-6` |"),
            "{t}"
        );
        assert!(
            t.contains("| `record.snapshot_seeds` | integer in [1, 1e6], optional | `none` |"),
            "{t}"
        );
    }
}
