//! The standard plots of an aggregated dataset (`softgrain plot <DIR>`), read from `agg/`, and
//! the paper's figure types, one module per figure family:
//!
//! * [`curves`]: F_w, porosity and Z against P*l0 in three panels with the theory lines, every
//!   grid point (both frictions) on one figure; `curves_f_wall`, `curves_porosity`, `curves_z`,
//!   `curves_f_contact` one quantity each. F_w is compared per wall: the measured F_w / 4
//!   against the square arrangement's force on one wall, F_sq.
//! * [`forces`]: `pf_<point>`, P(f/<f>) on log-linear axes per pressure bin with the fitted exp
//!   and halfnorm tails, the fitted parameters and the verdict beside the plot; `ccdf_<point>`;
//!   `pf_z`: P(f/<f>) at several Z, one panel per grid point, with their fits.
//! * [`areas`]: `area_distribution`, reduced areas at a chosen pressure (default: the highest)
//!   with the Gaussian fit.
//! * [`moduli`]: `bulk_modulus` (K against E with the prediction E/(2 r0)) and `shear_modulus`
//!   (G/K).
//! * [`channels`]: `open_channels` and `frustration` where the sweep recorded the channel
//!   analysis.
//! * [`onset`]: the onset of wall force against the relaxation budget (mode finite).
//!
//! Every table is read through the typed columns that [`crate::table!`] declares
//! ([`AggFile`]); a grid point's label and parameters come from the dataset's plan ([`Grid`]),
//! its label from the keys the sweep varies. Axes carry units: F is the force unit (that of
//! E = eps*l0 and of P*l0), r0 the length unit.

mod areas;
mod channels;
mod curves;
mod forces;
mod moduli;
mod onset;

use super::PlotError;
use super::figure::Output;
use crate::io::agg_schema::AggTable;
use crate::io::read::AggFile;
use crate::params::registry::{self, AnyKey};
use crate::sweep::{Plan, ReplicaJob};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

/// Options of [`plot_dataset`].
#[derive(Clone, Debug, Default)]
pub struct PlotOptions {
    /// Files, size and DPI.
    pub output: Output,
    /// Where to write (default: `<DIR>/plots`).
    pub out_dir: Option<PathBuf>,
    /// The pressure of the area distribution (the nearest aggregated one; default: each grid
    /// point's highest).
    pub area_p_l0: Option<f64>,
}

/// Makes every plot into `<dir>/plots/` (or `opts.out_dir`); returns the files written.
pub fn plot_dataset(dir: &Path, opts: &PlotOptions) -> Result<Vec<PathBuf>, PlotError> {
    crate::io::dataset::require_agg(dir)?;
    let out = opts.out_dir.clone().unwrap_or_else(|| dir.join("plots"));
    std::fs::create_dir_all(&out).map_err(|source| crate::io::IoError::Write {
        path: out.clone(),
        source,
    })?;
    let grid = Grid::of_plan(&crate::io::dataset::load_plan(dir)?);
    let o = &opts.output;
    let mut files = curves::plots(dir, &grid, &out, o)?;
    files.extend(channels::plots(dir, &grid, &out, o)?);
    files.extend(forces::plots(dir, &grid, &out, o)?);
    files.extend(areas::plot(dir, &grid, opts.area_p_l0, &out, o)?);
    files.extend(moduli::plots(dir, &grid, &out, o)?);
    files.extend(onset::plot(dir, &grid, &out, o)?);
    Ok(files)
}

/// An aggregate table that the plots need.
fn required(dir: &Path, table: AggTable) -> Result<AggFile, PlotError> {
    AggFile::open(dir, table)?.ok_or_else(|| {
        PlotError::Missing(format!(
            "{} is missing: run `softgrain aggregate {}` first",
            table.path(dir).display(),
            dir.display()
        ))
    })
}

/// A nullable column as plot values (null: NaN, which no plot draws).
fn nan(v: &[Option<f64>]) -> Vec<f64> {
    v.iter().map(|x| x.unwrap_or(f64::NAN)).collect()
}

/// A count column as plot values.
fn counts<T: Copy + Into<f64>>(v: &[T]) -> Vec<f64> {
    v.iter().map(|&x| x.into()).collect()
}

/// One grid point as the plots name it.
#[derive(Clone, Debug)]
struct GridPoint {
    /// Its index in the plan.
    id: usize,
    /// The values of the keys the sweep varies (`high E=300`), or the friction, E and N of a
    /// sweep of one point.
    label: String,
    /// Its label without the keys that no prediction depends on (friction, its mixture, the
    /// protocol and the relaxer): which theory line is whose.
    theory_key: String,
    /// Its label without the protocol and relaxer keys (budget, mode, steps): the points of the
    /// same physics that an onset plot joins.
    family: String,
    /// Its first replica (every parameter but the seed).
    job: ReplicaJob,
    /// Replicas run.
    planned: usize,
}

/// The grid points of a dataset's plan, in point order.
struct Grid {
    points: Vec<GridPoint>,
}

/// A key's value as a label word: choices bare (`high`), numbers as `E=300`.
fn label_word(key: &str, value: &str) -> (bool, String) {
    let short = match key {
        "eps_l0" => "E",
        "n_membranes" => "N",
        "high_fraction" => "f",
        other => other.rsplit('.').next().unwrap_or(other),
    };
    let value = value
        .parse::<f64>()
        .map_or_else(|_| value.to_string(), |x| x.to_string());
    let bare = matches!(key, "friction" | "mixed_rule");
    (
        bare,
        if bare {
            value
        } else {
            format!("{short}={value}")
        },
    )
}

impl Grid {
    fn of_plan(plan: &Plan) -> Grid {
        let mut first: BTreeMap<usize, (&ReplicaJob, usize)> = BTreeMap::new();
        for j in &plan.replicas {
            first.entry(j.point).or_insert((j, 0)).1 += 1;
        }
        let mut points: Vec<GridPoint> = first
            .into_values()
            .map(|(job, planned)| {
                // (word, applies to a prediction, a scene key)
                let mut words: Vec<(String, bool, bool)> = Vec::new();
                let mut n_bare = 0;
                let axes: Vec<(String, String)> = if job.axis_values.is_empty() {
                    vec![
                        ("friction".into(), job.scene.friction.name().into()),
                        ("eps_l0".into(), job.scene.eps_l0.to_string()),
                        ("n_membranes".into(), job.scene.n_membranes.to_string()),
                    ]
                } else {
                    job.axis_values.clone()
                };
                for (k, v) in &axes {
                    let (bare, word) = label_word(k, v);
                    let key = registry::find(k);
                    let theory = !bare
                        && k != "high_fraction"
                        && key.is_none_or(|key| matches!(key, AnyKey::Scene(_)));
                    let scene = key.is_none_or(|key| matches!(key, AnyKey::Scene(_)));
                    if bare {
                        // the friction and its mixture lead the label
                        words.insert(n_bare, (word, false, true));
                        n_bare += 1;
                    } else {
                        words.push((word, theory, scene));
                    }
                }
                let join = |keep: &dyn Fn(&(String, bool, bool)) -> bool| {
                    words
                        .iter()
                        .filter(|w| keep(w))
                        .map(|w| w.0.as_str())
                        .collect::<Vec<_>>()
                        .join(" ")
                };
                GridPoint {
                    id: job.point,
                    label: join(&|_| true),
                    theory_key: join(&|w| w.1),
                    family: join(&|w| w.2),
                    job: job.clone(),
                    planned,
                }
            })
            .collect();
        // points whose axis values read alike are told apart by their index
        let all: Vec<String> = points.iter().map(|p| p.label.clone()).collect();
        for p in &mut points {
            if all.iter().filter(|l| **l == p.label).count() > 1 {
                p.label.push_str(&format!(" (point {})", p.id));
            }
        }
        Grid { points }
    }

    /// The point of an index (`None`: not in the plan).
    fn get(&self, id: usize) -> Option<&GridPoint> {
        self.points
            .binary_search_by_key(&id, |p| p.id)
            .ok()
            .map(|i| &self.points[i])
    }

    /// Replicas run at a point.
    fn planned(&self, id: usize) -> usize {
        self.get(id).map_or(0, |p| p.planned)
    }
}

const P_AXIS: &str = "P*l0 (F)";

/// A note on the replica counts behind a plot's means: `what: n` when every mean has the same
/// count, `what: lo to hi` otherwise.
fn count_note(what: &str, n: &[f64]) -> String {
    let (lo, hi) = n
        .iter()
        .filter(|v| v.is_finite())
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), &v| {
            (a.min(v), b.max(v))
        });
    if !lo.is_finite() {
        format!("{what}: none")
    } else if lo.to_bits() == hi.to_bits() {
        format!("{what}: {lo}")
    } else {
        format!("{what}: {lo} to {hi}")
    }
}
