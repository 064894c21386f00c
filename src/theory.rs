//! Free-energy predictions of MODEL.md section 7 (the paper's analytic side), with the paper's
//! approximate forms and, where possible, the exact discrete forms beside them. Closed forms
//! only: nothing here simulates or reads data.
//!
//! Notation: `E = eps*l0`, n points per membrane, `P` the pressure, `l` the pressure length
//! (`l0` under law `l0`, the current spring length `2 r sin(pi/n)` under law `area`).

use crate::math::Real;
use crate::params::{PressureLaw, SceneParams};
use std::f64::consts::PI;

/// Pressure P at which law `area` has no equilibrium: `2 eps tan(pi/n)`.
pub fn burst_pressure(scene: &SceneParams) -> Real {
    scene.burst_pressure()
}

/// Exact equilibrium circumradius of an isolated regular n-gon at pressure force `p_l0` (MODEL.md
/// section 2); `None` when law `area` has no equilibrium (burst).
///
/// ```
/// use softgrain::{SceneParams, theory::equilibrium_radius};
/// let s = SceneParams { n_points: 64, eps_l0: 1000.0, ..Default::default() };
/// let r = equilibrium_radius(&s, 60.0).unwrap();
/// assert!((r - (1.0 + 60.0 / (2000.0 * (std::f64::consts::PI / 64.0).tan()))).abs() < 1e-12);
/// ```
pub fn equilibrium_radius(scene: &SceneParams, p_l0: Real) -> Option<Real> {
    let n = scene.n_points as Real;
    let (r0, e) = (scene.r0, scene.eps_l0);
    let p = p_l0 / scene.l0();
    match scene.pressure_law {
        PressureLaw::L0 => Some(r0 + p_l0 * r0 / (2.0 * e * (PI / n).tan())),
        PressureLaw::Area => {
            if p >= burst_pressure(scene) {
                return None;
            }
            let x = p * (PI / n).cos() / (2.0 * scene.eps() * (PI / n).sin());
            Some(r0 / (1.0 - x))
        }
    }
}

/// The paper's large-n form `r_e = r0 + P l r0 / (2 eps l0 sin(pi/n))` with `l = l0`.
pub fn equilibrium_radius_paper(scene: &SceneParams, p_l0: Real) -> Real {
    let n = scene.n_points as Real;
    scene.r0 + p_l0 * scene.r0 / (2.0 * scene.eps_l0 * (PI / n).sin())
}

/// Pressure length `l` of a circular membrane of radius `r` (MODEL.md section 7).
pub fn pressure_length(scene: &SceneParams, r: Real) -> Real {
    match scene.pressure_law {
        PressureLaw::L0 => scene.l0(),
        PressureLaw::Area => 2.0 * r * (PI / scene.n_points as Real).sin(),
    }
}

/// Free energy `F(r) = n P l (r0 - r) + n E r0 sin(pi/n) ((r - r0)/r0)^2` (paper).
pub fn free_energy(scene: &SceneParams, p_l0: Real, r: Real) -> Real {
    let n = scene.n_points as Real;
    let p = p_l0 / scene.l0();
    let l = pressure_length(scene, r);
    let x = (r - scene.r0) / scene.r0;
    n * p * l * (scene.r0 - r) + n * scene.eps_l0 * scene.r0 * (PI / n).sin() * x * x
}

/// Net radial force on an isolated membrane of radius `r`:
/// `f(P, r) = 2 n E sin(pi/n) (r - r0)/r0 - n P l` (paper; zero at its equilibrium).
pub fn isolated_force(scene: &SceneParams, p_l0: Real, r: Real) -> Real {
    let n = scene.n_points as Real;
    let p = p_l0 / scene.l0();
    let l = pressure_length(scene, r);
    2.0 * n * scene.eps_l0 * (PI / n).sin() * (r - scene.r0) / scene.r0 - n * p * l
}

/// Exact discrete net radial force of a regular n-gon of circumradius `r`: the sum over points
/// of the outward radial force, `n (P lambda cos(pi/n) - 2 eps (l - l0) sin(pi/n))` with
/// `l = 2 r sin(pi/n)` (negative: the membrane pulls inward).
pub fn isolated_force_exact(scene: &SceneParams, p_l0: Real, r: Real) -> Real {
    let n = scene.n_points as Real;
    let p = p_l0 / scene.l0();
    let l = 2.0 * r * (PI / n).sin();
    let lambda = match scene.pressure_law {
        PressureLaw::L0 => scene.l0(),
        PressureLaw::Area => l,
    };
    n * (p * lambda * (PI / n).cos() - 2.0 * scene.eps() * (l - scene.l0()) * (PI / n).sin())
}

/// Dilute space filling before contacts, the paper's circle form: `tau_d = N pi r_e^2 / L^2`
/// (with the exact r_e; `None` at burst).
pub fn tau_dilute_paper(scene: &SceneParams, p_l0: Real) -> Option<Real> {
    let r = equilibrium_radius(scene, p_l0)?;
    Some(scene.n_membranes as Real * PI * r * r / (scene.box_size * scene.box_size))
}

/// Area of a regular n-gon of circumradius `r`: `(n/2) r^2 sin(2 pi / n)`.
pub fn ngon_area(n: usize, r: Real) -> Real {
    0.5 * n as Real * r * r * (2.0 * PI / n as Real).sin()
}

/// Dilute space filling before contacts, exact for regular n-gons of circumradius r_e:
/// `tau_d = N (n/2) r_e^2 sin(2 pi / n) / L^2` (`None` at burst). The measured dilute area
/// fraction equals it to the relaxation tolerance.
///
/// ```
/// use softgrain::{SceneParams, theory::{tau_dilute_exact, tau_dilute_paper}};
/// let s = SceneParams { n_points: 64, ..Default::default() };
/// let (e, p) = (tau_dilute_exact(&s, 10.0).unwrap(), tau_dilute_paper(&s, 10.0).unwrap());
/// let ratio = 32.0 * (2.0 * std::f64::consts::PI / 64.0).sin() / std::f64::consts::PI;
/// assert!((e / p - ratio).abs() < 1e-12);
/// ```
pub fn tau_dilute_exact(scene: &SceneParams, p_l0: Real) -> Option<Real> {
    let r = equilibrium_radius(scene, p_l0)?;
    Some(
        scene.n_membranes as Real * ngon_area(scene.n_points, r)
            / (scene.box_size * scene.box_size),
    )
}

/// The paper's pressure force `P_tau l` at which the dilute porosity (circle form) reaches zero,
/// law `l0`: `P_tau l r0 = 2 E sin(pi/n) (L / sqrt(N pi) - r0)`.
pub fn p_tau_paper(scene: &SceneParams) -> Real {
    let n = scene.n_points as Real;
    let big_n = scene.n_membranes as Real;
    2.0 * scene.eps_l0 * (PI / n).sin() * (scene.box_size / (big_n * PI).sqrt() - scene.r0)
        / scene.r0
}

/// The exact P*l0 at which N isolated regular n-gons at their exact r_e fill the box
/// (`N (n/2) r_e^2 sin(2 pi/n) = L^2`), law `l0`: inverts the exact r_e.
pub fn p_tau_exact(scene: &SceneParams) -> Real {
    let n = scene.n_points as Real;
    let r_fill =
        scene.box_size / (scene.n_membranes as Real * ngon_area(scene.n_points, 1.0)).sqrt();
    (r_fill - scene.r0) * 2.0 * scene.eps_l0 * (PI / n).tan() / scene.r0
}

/// Predicted mean contact force on a membrane of effective radius `r_i = sqrt(a_i/pi)`:
/// `F_a = |f(P, r_i)| / Z`. `None` when Z = 0.
pub fn mean_contact_force(scene: &SceneParams, p_l0: Real, r_i: Real, z: Real) -> Option<Real> {
    if z > 0.0 {
        Some(isolated_force(scene, p_l0, r_i).abs() / z)
    } else {
        None
    }
}

/// Number of wall points of a dense square arrangement, `n_w = sqrt(N n) (1 - P_q l / (P l))`
/// (0 below `P_q`).
pub fn wall_points_square(scene: &SceneParams, p_l0: Real, p_q_l0: Real) -> Real {
    if p_l0 <= p_q_l0 || p_l0 <= 0.0 {
        return 0.0;
    }
    ((scene.n_membranes * scene.n_points) as Real).sqrt() * (1.0 - p_q_l0 / p_l0)
}

/// The paper's wall force of a dense square arrangement on one wall, `F_sq = P l n_w` (law `l0`:
/// `P l = P*l0`); compare with the force on one wall, not with the sum over the four.
pub fn wall_force_square(scene: &SceneParams, p_l0: Real, p_q_l0: Real) -> Real {
    p_l0 * wall_points_square(scene, p_l0, p_q_l0)
}

/// P*l0 at which a square arrangement of N isolated membranes first touches the walls: the exact
/// r_e equals `L / (2 sqrt(N))` (law `l0`).
pub fn p_q_exact(scene: &SceneParams) -> Real {
    let n = scene.n_points as Real;
    let r_touch = scene.box_size / (2.0 * (scene.n_membranes as Real).sqrt());
    (r_touch - scene.r0) * 2.0 * scene.eps_l0 * (PI / n).tan() / scene.r0
}

/// Bulk modulus prediction `K = E / (2 r0)`.
pub fn bulk_modulus(scene: &SceneParams) -> Real {
    scene.eps_l0 / (2.0 * scene.r0)
}

/// The free energy's shear modulus (MODEL.md section 7): zero. The free energy depends on the
/// membranes' areas alone, and an area-preserving (pure) shear of a packing whose membranes
/// follow the box changes none of them.
pub fn shear_modulus(_scene: &SceneParams) -> Real {
    0.0
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn exact_force_vanishes_at_exact_radius_both_laws() {
        for law in [PressureLaw::L0, PressureLaw::Area] {
            for n in [8, 64, 256] {
                let s = SceneParams {
                    n_points: n,
                    pressure_law: law,
                    ..Default::default()
                };
                let r = equilibrium_radius(&s, 10.0).unwrap();
                let f = isolated_force_exact(&s, 10.0, r);
                assert!(f.abs() < 1e-9 * s.eps_l0, "{law} n={n}: {f}");
            }
        }
    }

    #[test]
    fn paper_form_approaches_exact_at_large_n() {
        let s = SceneParams {
            n_points: 1024,
            ..Default::default()
        };
        let a = equilibrium_radius(&s, 30.0).unwrap();
        let b = equilibrium_radius_paper(&s, 30.0);
        assert!(((a - b) / a).abs() < 1e-5);
        // the paper's F(r) is stationary at its own r_e (law l0)
        let h = 1e-6;
        let d = (free_energy(&s, 30.0, b + h) - free_energy(&s, 30.0, b - h)) / (2.0 * h);
        assert!(d.abs() < 1e-5 * s.eps_l0, "{d}");
    }

    #[test]
    fn fill_pressures_invert_the_exact_radius() {
        for n in [8, 16, 64] {
            let s = SceneParams {
                n_points: n,
                n_membranes: 9,
                box_size: 30.0,
                ..Default::default()
            };
            let t = tau_dilute_exact(&s, p_tau_exact(&s)).unwrap();
            assert!((t - 1.0).abs() < 1e-12, "n={n}: {t}");
            let r = equilibrium_radius(&s, p_q_exact(&s)).unwrap();
            assert!((r - s.box_size / 6.0).abs() < 1e-12, "n={n}: {r}");
            // the n-gon area against its limits: below the circle, above the inscribed circle
            let a = ngon_area(n, 1.0);
            let inner = PI * (PI / n as Real).cos().powi(2);
            assert!(a < PI && a > inner, "n={n}: {a}");
        }
        assert!((ngon_area(4, 1.0) - 2.0).abs() < 1e-15);
        assert!((ngon_area(6, 1.0) - 1.5 * 3f64.sqrt()).abs() < 1e-15);
    }

    #[test]
    fn burst_boundary() {
        let s = SceneParams {
            pressure_law: PressureLaw::Area,
            ..Default::default()
        };
        let pb = burst_pressure(&s) * s.l0();
        assert!(equilibrium_radius(&s, 0.99 * pb).is_some());
        assert!(equilibrium_radius(&s, pb).is_none());
    }
}
