//! What is measured at every recorded step (MODEL.md section 6).
//!
//! [`observe`] reads a relaxed state and its force field and returns an [`Observation`]: wall
//! forces (total and per wall), the net inflation force, areas, perimeters, porosity, contacts
//! between membranes with their force vectors and split along/across the centroid line, Z, and
//! energies where they exist. It allocates (once per recorded step, not per integration step).

use crate::forces::{ForceField, inflation_net_force};
use crate::math::{Real, Vec2, polygon_area, polygon_centroid, polygon_perimeter};
use crate::model::{Packing, PressureLaw, SceneParams};
use crate::theory;
use serde::Serialize;

/// One membrane at one step.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct MembraneObs {
    /// Membrane index.
    pub membrane: u32,
    /// Shoelace area a_i.
    pub area: Real,
    /// Perimeter.
    pub perimeter: Real,
    /// Reduced area N a_i / L^2.
    pub reduced_area: Real,
    /// Area centroid.
    pub cx: Real,
    /// Area centroid.
    pub cy: Real,
    /// Membranes it touches.
    pub n_contacts: u32,
    /// Walls it touches (0-4).
    pub n_wall_contacts: u32,
    /// Its surface is frictional (friction `high`: all; `zero`: none; `mixed`: the seeded
    /// fraction under rules `both` and `either`; `None` under rule `pairs`, whose law belongs to
    /// the pair).
    pub frictional: Option<bool>,
    /// Predicted mean contact force F_a = |f(P, r_i)| / Z, r_i = sqrt(a_i / pi) (None when Z = 0).
    pub f_a: Option<Real>,
}

/// One pair of membranes in contact at one step: the force membrane `j` exerts on membrane `i`.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct ContactObs {
    /// First membrane (i < j).
    pub i: u32,
    /// Second membrane.
    pub j: u32,
    /// Force of j on i, x.
    pub fx: Real,
    /// Force of j on i, y.
    pub fy: Real,
    /// |F|.
    pub f: Real,
    /// Component along the centroid line from i to j, positive when compressive (pushes i away).
    pub f_normal: Real,
    /// Component across the centroid line (signed, `n x F`).
    pub f_tangential: Real,
    /// Active contact terms (point pairs for `high`, point-polygon terms for `zero`).
    pub terms: u32,
    /// The contact used law `high` (friction `high`, or `mixed` by its rule), else law `zero`.
    pub high: bool,
}

/// Everything measured on one state.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Observation {
    /// Total normal wall force F_w.
    pub f_wall: Real,
    /// Force on the wall x = 0.
    pub f_wall_left: Real,
    /// Force on the wall x = L.
    pub f_wall_right: Real,
    /// Force on the wall y = 0.
    pub f_wall_bottom: Real,
    /// Force on the wall y = L.
    pub f_wall_top: Real,
    /// Wall pressure p_w = F_w / (4 L).
    pub p_wall: Real,
    /// Net inflation force over all membranes, x (zero under law `area`).
    pub f_inflation_net_x: Real,
    /// Net inflation force over all membranes, y.
    pub f_inflation_net_y: Real,
    /// Area fraction tau = sum a_i / L^2.
    pub area_fraction: Real,
    /// Porosity 1 - tau.
    pub porosity: Real,
    /// Mean membrane-membrane contacts per membrane.
    pub z: Real,
    /// Mean wall contacts per membrane.
    pub z_wall: Real,
    /// Number of contacting membrane pairs.
    pub n_contacts: u32,
    /// Mean contact force magnitude (0 without contacts).
    pub f_contact_mean: Real,
    /// Mean membrane area.
    pub area_mean: Real,
    /// Largest point force.
    pub residual: Real,
    /// Total energy (law `area` only: law `l0` has none).
    pub energy: Option<Real>,
    /// Springs + contacts + walls energy (both laws).
    pub energy_elastic: Real,
    /// Longest spring over its rest length.
    pub stretch_max: Real,
    /// Per membrane.
    pub membranes: Vec<MembraneObs>,
    /// Per contacting pair.
    pub contacts: Vec<ContactObs>,
}

/// Measures a state whose forces (`pack.force`) are current for `ff`.
pub fn observe(
    scene: &SceneParams,
    pack: &Packing,
    ff: &mut ForceField,
    p_l0: Real,
) -> Observation {
    let nm = pack.n_membranes;
    let (lx, ly) = pack.sides();
    let box_area = lx * ly;
    let walls = ff.walls;
    let net = inflation_net_force(&ff.params, &pack.pos);
    let mut membranes: Vec<MembraneObs> = Vec::with_capacity(nm);
    let mut centroids = Vec::with_capacity(nm);
    let h = 0.5 * ff.params.dc;
    for k in 0..nm {
        let ring = pack.membrane(k);
        let a = polygon_area(ring);
        let c = polygon_centroid(ring);
        centroids.push(c);
        let mut touch = [false; 4];
        for p in ring {
            touch[0] |= p.x < h;
            touch[1] |= p.x > lx - h;
            touch[2] |= p.y < h;
            touch[3] |= p.y > ly - h;
        }
        membranes.push(MembraneObs {
            membrane: k as u32,
            area: a,
            perimeter: polygon_perimeter(ring),
            reduced_area: nm as Real * a / box_area,
            cx: c.x,
            cy: c.y,
            n_contacts: 0,
            n_wall_contacts: touch.iter().filter(|&&t| t).count() as u32,
            frictional: None,
            f_a: None,
        });
    }
    for (k, m) in membranes.iter_mut().enumerate() {
        m.frictional = ff.membrane_is_frictional(k);
    }
    let mut contacts = Vec::new();
    for ((i, j), pf) in ff.pair_forces(&pack.pos) {
        let d = centroids[j as usize] - centroids[i as usize];
        let dn = d.norm();
        let nhat = if dn > 0.0 {
            d * (1.0 / dn)
        } else {
            Vec2::new(1.0, 0.0)
        };
        membranes[i as usize].n_contacts += 1;
        membranes[j as usize].n_contacts += 1;
        contacts.push(ContactObs {
            i,
            j,
            fx: pf.force.x,
            fy: pf.force.y,
            f: pf.force.norm(),
            f_normal: -pf.force.dot(nhat),
            f_tangential: nhat.cross(pf.force),
            terms: pf.terms,
            high: ff.pair_is_high(i as usize, j as usize),
        });
    }
    let z = 2.0 * contacts.len() as Real / nm as Real;
    for m in &mut membranes {
        let r_i = (m.area.max(0.0) / std::f64::consts::PI).sqrt();
        m.f_a = theory::mean_contact_force(scene, p_l0, r_i, z);
    }
    let total_area: Real = membranes.iter().map(|m| m.area).sum();
    let tau = total_area / box_area;
    let f_mean = if contacts.is_empty() {
        0.0
    } else {
        contacts.iter().map(|c| c.f).sum::<Real>() / contacts.len() as Real
    };
    let e = ff.energy(&pack.pos);
    let stretch_max = max_spring(pack) / ff.params.l0;
    Observation {
        f_wall: walls.total(),
        f_wall_left: walls.left,
        f_wall_right: walls.right,
        f_wall_bottom: walls.bottom,
        f_wall_top: walls.top,
        p_wall: walls.total() / (2.0 * (lx + ly)),
        f_inflation_net_x: net.x,
        f_inflation_net_y: net.y,
        area_fraction: tau,
        porosity: 1.0 - tau,
        z,
        z_wall: membranes
            .iter()
            .map(|m| m.n_wall_contacts as Real)
            .sum::<Real>()
            / nm as Real,
        n_contacts: contacts.len() as u32,
        f_contact_mean: f_mean,
        area_mean: total_area / nm as Real,
        residual: crate::relax::max_force(&pack.force),
        energy: match scene.pressure_law {
            PressureLaw::Area => Some(e.total()),
            PressureLaw::L0 => None,
        },
        energy_elastic: e.springs + e.contacts + e.walls,
        stretch_max,
        membranes,
        contacts,
    }
}

/// The contact laws, as named in the contacts table: index 0 for law `high`, 1 for `zero`.
pub const LAWS: &[&str] = &["high", "zero"];

fn max_spring(pack: &Packing) -> Real {
    let n = pack.n_points;
    let mut m: Real = 0.0;
    for ring in pack.pos.chunks_exact(n) {
        for s in 0..n {
            m = m.max((ring[(s + 1) % n] - ring[s]).norm());
        }
    }
    m
}

/// Where the wall force of an inflation first reaches a fraction of its final value.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Onset {
    /// P*l0 at the crossing.
    pub p_l0: Real,
    /// Z at the crossing.
    pub z: Real,
}

/// The onset of wall force: along `curve`, the (P*l0, F_w, Z) of consecutive inflation
/// records, the first point where F_w reaches `fraction` of its value at the last record,
/// interpolated linearly in F_w between the two records that bracket the crossing (the first
/// record itself when it is already there). `None` when the last wall force is not positive.
pub fn wall_force_onset(curve: &[(Real, Real, Real)], fraction: Real) -> Option<Onset> {
    let &(_, f_end, _) = curve.last()?;
    if !(f_end > 0.0) {
        return None;
    }
    let target = fraction * f_end;
    let k = curve.iter().position(|&(_, f, _)| f >= target)?;
    let (p1, f1, z1) = curve[k];
    if k == 0 {
        return Some(Onset { p_l0: p1, z: z1 });
    }
    let (p0, f0, z0) = curve[k - 1];
    // f0 < target <= f1
    let t = (target - f0) / (f1 - f0);
    Some(Onset {
        p_l0: p0 + t * (p1 - p0),
        z: z0 + t * (z1 - z0),
    })
}

/// [`wall_force_onset`] at each of `fractions`, in order, each with its fraction.
pub fn wall_force_onsets(
    curve: &[(Real, Real, Real)],
    fractions: &[Real],
) -> Vec<(Real, Option<Onset>)> {
    fractions
        .iter()
        .map(|&f| (f, wall_force_onset(curve, f)))
        .collect()
}

#[cfg(test)]
mod onset_tests {
    use super::*;

    #[test]
    fn onset_interpolates_between_the_bracketing_records() {
        // F_w = 0, 0, 2, 10 at P = 0, 1, 2, 3 and Z = 1, 2, 3, 4
        let c = [
            (0.0, 0.0, 1.0),
            (1.0, 0.0, 2.0),
            (2.0, 2.0, 3.0),
            (3.0, 10.0, 4.0),
        ];
        // 10% of 10 = 1: halfway from P = 1 to 2
        let o = wall_force_onset(&c, 0.1).unwrap();
        assert!(
            (o.p_l0 - 1.5).abs() < 1e-12 && (o.z - 2.5).abs() < 1e-12,
            "{o:?}"
        );
        // 20% = 2: exactly the third record
        let o = wall_force_onset(&c, 0.2).unwrap();
        assert_eq!((o.p_l0, o.z), (2.0, 3.0));
        // 60% = 6: halfway from P = 2 to 3
        let o = wall_force_onset(&c, 0.6).unwrap();
        assert!(
            (o.p_l0 - 2.5).abs() < 1e-12 && (o.z - 3.5).abs() < 1e-12,
            "{o:?}"
        );
        // a later dip does not matter: the first crossing counts
        let c2 = [(0.0, 5.0, 1.0), (1.0, 0.0, 2.0), (2.0, 10.0, 3.0)];
        assert_eq!(
            wall_force_onset(&c2, 0.1),
            Some(Onset { p_l0: 0.0, z: 1.0 })
        );
        assert_eq!(
            wall_force_onset(&[(0.0, 0.0, 0.0), (1.0, 0.0, 1.0)], 0.1),
            None
        );
        assert_eq!(wall_force_onset(&[], 0.1), None);
    }
}
