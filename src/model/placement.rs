//! Seeded, non-overlapping initial placement of unstretched circular membranes.
//!
//! Random sequential addition (RSA) first: centres uniform in the box, accepted when no contact
//! and no wall force is active. RSA jams near 55% area fraction, so when it fails after a bounded
//! number of attempts the placement falls back to a jittered lattice (hexagonal, then square)
//! whose sites are chosen and jittered with the same generator. A box too small for both is a
//! [`PlacementError`], after bounded effort, never an endless loop.

use super::{Packing, SceneParams};
use crate::math::{Real, Vec2};
use rand::{RngExt, SeedableRng};
use rand_pcg::Pcg64Mcg;
use std::f64::consts::PI;

/// Why no placement was found.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum PlacementError {
    /// The box cannot hold the membranes without overlap.
    #[error(
        "box too small: {n} membranes of radius {r0} with contact range {dc:.4} do not fit without \
         overlap in a box of side {box_size} (a lattice holds at most {max_fit}); enlarge 'scene.box' \
         or reduce 'scene.n_membranes'"
    )]
    BoxTooSmall {
        /// Membranes requested.
        n: usize,
        /// Their radius.
        r0: Real,
        /// Contact range d_c.
        dc: Real,
        /// Box side.
        box_size: Real,
        /// The most a lattice holds.
        max_fit: usize,
    },
}

/// The generator of the initial placement: a pure function of the scene seed.
pub fn placement_rng(seed: u64) -> Pcg64Mcg {
    // Mix in a stream tag so that other generators seeded with the same number differ.
    Pcg64Mcg::seed_from_u64(seed ^ 0x5EED_9A1A_CE00_0001)
}

/// Places `scene.n_membranes` unstretched membranes; see the module docs.
pub fn place(scene: &SceneParams) -> Result<Packing, PlacementError> {
    let mut rng = placement_rng(scene.seed);
    let mut centres = centres(scene, &mut rng)?;
    // Membranes that are neighbours in space become neighbours in memory (Morton order of their
    // cells): contact loops then touch nearby cache lines, which keeps the cost per point flat
    // as N grows.
    let cell = 2.0 * scene.r0 + scene.dc();
    centres.sort_by_key(|c| morton((c.x / cell) as u32, (c.y / cell) as u32));
    let n = scene.n_points;
    let mut pos = Vec::with_capacity(scene.n_total());
    for c in centres {
        let phase = rng.random::<f64>() * 2.0 * PI / n as Real;
        for s in 0..n {
            let th = phase + 2.0 * PI * s as Real / n as Real;
            pos.push(c + Vec2::new(th.cos(), th.sin()) * scene.r0);
        }
    }
    Ok(Packing::from_positions(n, scene.box_size, pos))
}

/// Reorders the membranes of `pack` along the Morton (Z-order) curve of their centroids on a
/// grid of side `cell` (positions, velocities and forces together), as [`place`] does: use it
/// on packings built by other means (tiled, read from files) so that contact loops touch nearby
/// memory.
pub fn sort_membranes_morton(pack: &mut Packing, cell: Real) {
    let n = pack.n_points;
    let lo = pack
        .pos
        .iter()
        .fold(Vec2::new(Real::INFINITY, Real::INFINITY), |m, p| {
            Vec2::new(m.x.min(p.x), m.y.min(p.y))
        });
    let mut order: Vec<(u64, usize)> = pack
        .pos
        .chunks_exact(n)
        .enumerate()
        .map(|(k, ring)| {
            let c = crate::math::polygon_centroid(ring) - lo;
            let q = |v: Real| (v / cell).clamp(0.0, u32::MAX as Real) as u32;
            (morton(q(c.x), q(c.y)), k)
        })
        .collect();
    order.sort_unstable();
    let permute = |v: &Vec<Vec2>| -> Vec<Vec2> {
        order
            .iter()
            .flat_map(|&(_, k)| v[k * n..(k + 1) * n].iter().copied())
            .collect()
    };
    pack.pos = permute(&pack.pos);
    pack.vel = permute(&pack.vel);
    pack.force = permute(&pack.force);
}

/// Interleaves the bits of x and y (Z-order curve).
fn morton(x: u32, y: u32) -> u64 {
    fn spread(v: u32) -> u64 {
        let mut v = v as u64 & 0xFFFF_FFFF;
        v = (v | (v << 16)) & 0x0000_FFFF_0000_FFFF;
        v = (v | (v << 8)) & 0x00FF_00FF_00FF_00FF;
        v = (v | (v << 4)) & 0x0F0F_0F0F_0F0F_0F0F;
        v = (v | (v << 2)) & 0x3333_3333_3333_3333;
        v = (v | (v << 1)) & 0x5555_5555_5555_5555;
        v
    }
    spread(x) | (spread(y) << 1)
}

fn centres(scene: &SceneParams, rng: &mut Pcg64Mcg) -> Result<Vec<Vec2>, PlacementError> {
    let l = scene.box_size;
    let dc = scene.dc();
    // The points lie on the circle, so centre-to-centre distance 2 r0 + d_c keeps every
    // point pair at least d_c apart, and margin r0 + d_c/2 keeps points out of wall range.
    let min_sep = 2.0 * scene.r0 + dc;
    let margin = scene.r0 + 0.5 * dc;
    let span = l - 2.0 * margin;
    let too_small = |max_fit| PlacementError::BoxTooSmall {
        n: scene.n_membranes,
        r0: scene.r0,
        dc,
        box_size: l,
        max_fit,
    };
    if span < 0.0 {
        return Err(too_small(0));
    }
    if let Some(c) = rsa(scene.n_membranes, margin, span, min_sep, rng) {
        return Ok(c);
    }
    let (sites, jitter) = lattice(margin, span, min_sep);
    if sites.len() < scene.n_membranes {
        return Err(too_small(sites.len()));
    }
    // Choose N of the sites (partial Fisher-Yates), then jitter each inside its free disc.
    let mut sites = sites;
    for i in 0..scene.n_membranes {
        let j = i + (rng.random::<f64>() * (sites.len() - i) as f64) as usize;
        let last = sites.len() - 1;
        sites.swap(i, j.min(last));
    }
    sites.truncate(scene.n_membranes);
    let lo = margin;
    let hi = margin + span;
    for s in &mut sites {
        let a = rng.random::<f64>() * 2.0 * PI;
        let r = jitter * rng.random::<f64>().sqrt();
        s.x = (s.x + r * a.cos()).clamp(lo, hi);
        s.y = (s.y + r * a.sin()).clamp(lo, hi);
    }
    Ok(sites)
}

/// Random sequential addition with a grid for the overlap test; `None` after a bounded effort.
fn rsa(n: usize, margin: Real, span: Real, min_sep: Real, rng: &mut Pcg64Mcg) -> Option<Vec<Vec2>> {
    let cell = min_sep;
    let nc = ((span / cell).ceil() as usize).max(1);
    let mut grid: Vec<Vec<u32>> = vec![Vec::new(); nc * nc];
    let mut out: Vec<Vec2> = Vec::with_capacity(n);
    let max_attempts = 2000 * n + 10_000;
    let mut attempts = 0;
    let idx = |v: Real| ((v / cell) as usize).min(nc - 1);
    while out.len() < n {
        attempts += 1;
        if attempts > max_attempts {
            return None;
        }
        let p = Vec2::new(rng.random::<f64>() * span, rng.random::<f64>() * span);
        let (cx, cy) = (idx(p.x), idx(p.y));
        let mut ok = true;
        'scan: for gx in cx.saturating_sub(1)..=(cx + 1).min(nc - 1) {
            for gy in cy.saturating_sub(1)..=(cy + 1).min(nc - 1) {
                for &k in &grid[gx * nc + gy] {
                    if (out[k as usize] - p).norm2() < min_sep * min_sep {
                        ok = false;
                        break 'scan;
                    }
                }
            }
        }
        if ok {
            grid[cx * nc + cy].push(out.len() as u32);
            out.push(p);
        }
    }
    Some(
        out.into_iter()
            .map(|p| p + Vec2::new(margin, margin))
            .collect(),
    )
}

/// The denser of a hexagonal and a square lattice filling the span; returns sites and the jitter
/// radius that keeps every pair at least `min_sep` apart.
fn lattice(margin: Real, span: Real, min_sep: Real) -> (Vec<Vec2>, Real) {
    let fit = |step: Real| (span / step).floor() as usize + 1;
    // Square lattice.
    let k = fit(min_sep);
    let sq_step = if k > 1 { span / (k - 1) as Real } else { 0.0 };
    let mut square = Vec::new();
    for i in 0..k {
        for j in 0..k {
            square.push(Vec2::new(
                margin + i as Real * sq_step,
                margin + j as Real * sq_step,
            ));
        }
    }
    let sq_jitter = if k > 1 {
        0.5 * (sq_step - min_sep).max(0.0)
    } else {
        0.0
    };
    // Hexagonal lattice: rows min_sep*sqrt(3)/2 apart, odd rows shifted by half a step.
    let mut hex = Vec::new();
    let rows = fit(min_sep * 3f64.sqrt() / 2.0);
    let cols = fit(min_sep);
    let hex_jitter = if rows > 1 && cols > 1 && span > 0.0 {
        let dy = span / (rows - 1) as Real;
        let dx = (span - 0.5 * min_sep) / (cols - 1).max(1) as Real;
        let dx = dx.max(min_sep);
        for r in 0..rows {
            let shift = if r % 2 == 1 { 0.5 * dx } else { 0.0 };
            for c in 0..cols {
                let x = shift + c as Real * dx;
                if x <= span + 1e-12 {
                    hex.push(Vec2::new(margin + x, margin + r as Real * dy));
                }
            }
        }
        let nearest = dx.min((0.25 * dx * dx + dy * dy).sqrt());
        0.5 * (nearest - min_sep).max(0.0)
    } else {
        0.0
    };
    if hex.len() > square.len() {
        (hex, hex_jitter * 0.999)
    } else {
        (square, sq_jitter * 0.999)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn min_gap(p: &Packing, scene: &SceneParams) -> Real {
        let mut m = Real::INFINITY;
        for a in 0..p.n_membranes {
            for b in a + 1..p.n_membranes {
                for x in p.membrane(a) {
                    for y in p.membrane(b) {
                        m = m.min((*x - *y).norm());
                    }
                }
            }
        }
        let _ = scene;
        m
    }

    #[test]
    fn dense_scene_falls_back_to_lattice_without_overlap() {
        let scene = SceneParams {
            n_points: 32,
            contact_range: 2.0,
            ..Default::default()
        };
        // exclusion discs cover 69% of the box: beyond RSA jamming, so the lattice is used
        let p = place(&scene).unwrap();
        assert_eq!(p.len(), 50 * 32);
        assert!(min_gap(&p, &scene) >= scene.dc() * (1.0 - 1e-9));
        for x in &p.pos {
            assert!(
                x.x >= scene.dc() / 2.0 - 1e-12 && x.x <= scene.box_size - scene.dc() / 2.0 + 1e-12
            );
            assert!(
                x.y >= scene.dc() / 2.0 - 1e-12 && x.y <= scene.box_size - scene.dc() / 2.0 + 1e-12
            );
        }
    }

    #[test]
    fn same_seed_same_placement_other_seed_differs() {
        let scene = SceneParams {
            n_membranes: 10,
            n_points: 8,
            ..Default::default()
        };
        let a = place(&scene).unwrap();
        let b = place(&scene).unwrap();
        assert!(
            a.pos
                .iter()
                .zip(&b.pos)
                .all(|(p, q)| p.x.to_bits() == q.x.to_bits() && p.y.to_bits() == q.y.to_bits())
        );
        let c = place(&SceneParams { seed: 2, ..scene }).unwrap();
        assert!(
            a.pos
                .iter()
                .zip(&c.pos)
                .any(|(p, q)| p.x.to_bits() != q.x.to_bits())
        );
    }

    #[test]
    fn too_small_box_is_an_error() {
        let scene = SceneParams {
            n_membranes: 100,
            box_size: 10.0,
            ..Default::default()
        };
        let e = place(&scene).unwrap_err();
        assert!(
            e.to_string().starts_with("box too small: 100 membranes"),
            "{e}"
        );
        let scene = SceneParams {
            n_membranes: 1,
            box_size: 1.5,
            ..Default::default()
        };
        assert!(matches!(
            place(&scene),
            Err(PlacementError::BoxTooSmall { max_fit: 0, .. })
        ));
    }
}
