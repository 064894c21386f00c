//! Seeded, non-overlapping initial placement of unstretched circular membranes.
//!
//! An ensemble of packings is an ensemble of random starts (frictional packings remember their
//! start), so the default placement is disordered at every density a placement can reach:
//!
//! * **`random`** (default): N centres uniform in the box, then overlap removal: FIRE minimises a
//!   soft-disc energy `sum (s - d)^2 / 2` over the pairs closer than `s` (discs of diameter `s`,
//!   a hair above the exclusion diameter `2 r0 + d_c`), with the centres held inside the box
//!   margin, until no pair is closer than the exclusion diameter. From a uniform start this
//!   keeps no lattice memory: the centres' orientational order is that of a disordered packing.
//!   Several attempts (each from new random centres) before giving up; an error names the
//!   densest hexagonal-lattice count as a bound.
//! * **`lattice`** (only when asked): N sites of the denser of a hexagonal and a square lattice,
//!   chosen at random and jittered inside their free discs.
//!
//! Memory is O(N) whatever the box (the cell list is a sorted list, not a grid), and every
//! quantity is computed in units of the exclusion diameter, so any `r0` and `box` in their
//! documented ranges work.
//!
//! ## References
//! * D. J. Durian, *Foam mechanics at the bubble scale*, PRL 75, 4780 (1995) (soft-disc
//!   overlap energies); C. S. O'Hern et al., PRE 68, 011306 (2003) (disordered soft-disc packings
//!   by energy minimisation from random starts).

use super::{Packing, SceneParams};
use crate::math::{Real, Vec2};
use crate::params::Placement;
use rand::{RngExt, SeedableRng};
use rand_pcg::Pcg64Mcg;
use std::f64::consts::PI;

/// Why no placement was found.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum PlacementError {
    /// The box cannot hold the membranes without overlap.
    #[error(
        "box too small: {n} membranes of radius {r0} with contact range {dc:.4} need centres at least {excl:.4} apart; no overlap-free {how} placement found in a box of side {box_size} (a hexagonal lattice holds at most {max_fit}, the box side for {n} on that lattice is {min_box:.4}); enlarge 'scene.box' or reduce 'scene.n_membranes'"
    )]
    BoxTooSmall {
        /// Membranes requested.
        n: usize,
        /// Their radius.
        r0: Real,
        /// Contact range d_c.
        dc: Real,
        /// Exclusion diameter `2 r0 + d_c`.
        excl: Real,
        /// Box side.
        box_size: Real,
        /// `random` or `lattice`.
        how: &'static str,
        /// The most a hexagonal lattice holds in this box.
        max_fit: u64,
        /// The smallest box whose hexagonal lattice holds N.
        min_box: Real,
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
    let q = |v: Real| (v / cell).clamp(0.0, u32::MAX as Real) as u32;
    centres.sort_by_key(|c| morton(q(c.x), q(c.y)));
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

/// Relative margin of the soft discs above the exclusion diameter: relaxation stops once no pair
/// is closer than the exclusion diameter itself, which the margin reaches in finite time.
const SOFT_MARGIN: Real = 1e-3;

/// Relative safety of the exclusion test against rounding when scaling back.
const EXACT_MARGIN: Real = 1e-9;

/// Attempts of the random placement, each from new random centres.
const ATTEMPTS: usize = 6;

/// FIRE iterations per attempt.
const MAX_ITERATIONS: usize = 20_000;

/// The most a hexagonal lattice of spacing 1 holds in a square of side `span + 1` (centres in
/// `[0, span]`), and the lattice's rows and columns.
fn hex_capacity(span: Real) -> (u64, u64, u64) {
    if !(span >= 0.0) {
        return (0, 0, 0);
    }
    let rows = (span / (3f64.sqrt() / 2.0)).floor().min(4e9) as u64 + 1;
    let cols = span.floor().min(4e9) as u64 + 1;
    // odd rows are shifted by half a spacing: they hold one fewer when the shift does not fit
    let odd_cols = if span - (cols - 1) as Real >= 0.5 {
        cols
    } else {
        cols.saturating_sub(1)
    };
    let cap = rows.div_ceil(2).saturating_mul(cols) + (rows / 2).saturating_mul(odd_cols);
    (cap, rows, cols)
}

fn centres(scene: &SceneParams, rng: &mut Pcg64Mcg) -> Result<Vec<Vec2>, PlacementError> {
    let dc = scene.dc();
    // The points lie on the circle, so centre-to-centre distance 2 r0 + d_c keeps every point
    // pair at least d_c apart, and margin r0 + d_c/2 keeps points out of wall range.
    let excl = 2.0 * scene.r0 + dc;
    let margin = 0.5 * excl;
    let n = scene.n_membranes;
    // everything in units of the exclusion diameter
    let span = (scene.box_size - excl) / excl;
    let (max_fit, _, _) = hex_capacity(span);
    let error = |how| {
        // the smallest box whose hexagonal lattice holds n (a bound, not a proof)
        let mut lo = 0.0f64;
        let mut hi = (n as Real).sqrt() * 2.0 + 2.0;
        for _ in 0..100 {
            let mid = 0.5 * (lo + hi);
            if hex_capacity(mid).0 >= n as u64 {
                hi = mid;
            } else {
                lo = mid;
            }
        }
        PlacementError::BoxTooSmall {
            n,
            r0: scene.r0,
            dc,
            excl,
            box_size: scene.box_size,
            how,
            max_fit,
            min_box: (hi + 1.0) * excl,
        }
    };
    let unit = match scene.placement {
        Placement::Random => {
            if !(span >= 0.0) {
                return Err(error("random"));
            }
            random_unit_centres(n, span, rng).ok_or_else(|| error("random"))?
        }
        Placement::Lattice => {
            if max_fit < n as u64 {
                return Err(error("lattice"));
            }
            lattice_unit_centres(n, span, rng)
        }
    };
    Ok(unit
        .into_iter()
        .map(|p| Vec2::new(margin + p.x * excl, margin + p.y * excl))
        .collect())
}

/// `n` centres in `[0, span]^2`, every pair at least `1 + EXACT_MARGIN` apart (`None`: no
/// attempt got there).
fn random_unit_centres(n: usize, span: Real, rng: &mut Pcg64Mcg) -> Option<Vec<Vec2>> {
    // far beyond the densest packing of discs no attempt can succeed
    if n as Real * PI / 4.0 > 0.9069 * (span + 1.0) * (span + 1.0) {
        return None;
    }
    for _ in 0..ATTEMPTS {
        let start: Vec<Vec2> = (0..n)
            .map(|_| Vec2::new(rng.random::<f64>() * span, rng.random::<f64>() * span))
            .collect();
        if let Some(c) = relax_discs(start, span) {
            return Some(c);
        }
    }
    None
}

/// Candidate pairs closer than `reach`: a cell list kept as a sorted list (memory O(N) for any
/// box).
fn pairs_within(x: &[Vec2], reach: Real) -> Vec<(u32, u32)> {
    let cell = |p: Vec2| {
        let c = |v: Real| (v / reach).floor().clamp(-1e15, 1e15) as i64;
        (c(p.y), c(p.x))
    };
    let mut keyed: Vec<((i64, i64), u32)> = x
        .iter()
        .enumerate()
        .map(|(i, p)| (cell(*p), i as u32))
        .collect();
    keyed.sort_unstable();
    let r2 = reach * reach;
    let mut out = Vec::new();
    for &((cy, cx), i) in &keyed {
        // this row (each pair once: from its lower index) and the row above (from below)
        for dy in 0..=1i64 {
            let lo = keyed.partition_point(|e| e.0 < (cy + dy, cx - 1));
            let hi = keyed.partition_point(|e| e.0 <= (cy + dy, cx + 1));
            for &(_, j) in &keyed[lo..hi] {
                if (dy == 0 && j <= i) || (x[i as usize] - x[j as usize]).norm2() >= r2 {
                    continue;
                }
                out.push((i.min(j), i.max(j)));
            }
        }
    }
    out.sort_unstable();
    out.dedup();
    out
}

/// Removes the overlaps of unit discs (diameter `1 + SOFT_MARGIN`) by FIRE on a harmonic
/// overlap energy, the centres held in `[0, span]^2`; `Some` once every pair is at least
/// `1 + EXACT_MARGIN` apart.
fn relax_discs(mut x: Vec<Vec2>, span: Real) -> Option<Vec<Vec2>> {
    let n = x.len();
    let s = 1.0 + SOFT_MARGIN;
    let skin = 0.3;
    let mut v = vec![Vec2::ZERO; n];
    let mut f = vec![Vec2::ZERO; n];
    let (dt_max, mut dt): (Real, Real) = (0.2, 0.05);
    let mut alpha = 0.1;
    let mut n_pos = 0usize;
    let mut pairs = pairs_within(&x, s + skin);
    let mut ref_x = x.clone();
    let clamp = |p: &mut Vec2, v: &mut Vec2| {
        if p.x < 0.0 || p.x > span {
            p.x = p.x.clamp(0.0, span);
            v.x = 0.0;
        }
        if p.y < 0.0 || p.y > span {
            p.y = p.y.clamp(0.0, span);
            v.y = 0.0;
        }
    };
    for _ in 0..MAX_ITERATIONS {
        // forces, and whether every pair is already apart
        for fi in f.iter_mut() {
            *fi = Vec2::ZERO;
        }
        let mut worst: Real = Real::INFINITY;
        for &(i, j) in &pairs {
            let (i, j) = (i as usize, j as usize);
            let d = x[i] - x[j];
            let r = d.norm();
            worst = worst.min(r);
            if r < s {
                let push = if r > 0.0 {
                    d * ((s - r) / r)
                } else {
                    Vec2::new(s, 0.0)
                };
                f[i] += push;
                f[j] -= push;
            }
        }
        if worst >= 1.0 + EXACT_MARGIN {
            return Some(x);
        }
        // FIRE (Bitzek et al. 2006) on unit masses
        let p: Real = f.iter().zip(&v).map(|(a, b)| a.dot(*b)).sum();
        let fnorm = f.iter().map(|a| a.norm2()).sum::<Real>().sqrt();
        let vnorm = v.iter().map(|a| a.norm2()).sum::<Real>().sqrt();
        if p > 0.0 {
            for (vi, fi) in v.iter_mut().zip(&f) {
                if fnorm > 0.0 {
                    *vi = *vi * (1.0 - alpha) + *fi * (alpha * vnorm / fnorm);
                }
            }
            n_pos += 1;
            if n_pos > 5 {
                dt = (dt * 1.1).min(dt_max);
                alpha *= 0.99;
            }
        } else {
            n_pos = 0;
            dt *= 0.5;
            alpha = 0.1;
            for vi in v.iter_mut() {
                *vi = Vec2::ZERO;
            }
        }
        let mut moved: Real = 0.0;
        for i in 0..n {
            v[i] += f[i] * dt;
            x[i] += v[i] * dt;
            clamp(&mut x[i], &mut v[i]);
            moved = moved.max((x[i] - ref_x[i]).norm());
        }
        if 2.0 * moved > skin {
            pairs = pairs_within(&x, s + skin);
            ref_x.clone_from(&x);
        }
        if !x.iter().all(|p| p.is_finite()) {
            return None;
        }
    }
    None
}

/// `n` distinct sites of the denser of the hexagonal and square lattices of spacing at least 1
/// in `[0, span]^2` (stretched to fill it), chosen at random without listing every site of a
/// large box, and jittered inside their free discs.
fn lattice_unit_centres(n: usize, span: Real, rng: &mut Pcg64Mcg) -> Vec<Vec2> {
    let (hex, rows, cols) = hex_capacity(span);
    let k = span.floor().min(4e9) as u64 + 1;
    let square = k.saturating_mul(k);
    let dy = 3f64.sqrt() / 2.0;
    let odd_cols = if rows > 1 {
        (hex - rows.div_ceil(2) * cols) / (rows / 2)
    } else {
        0
    };
    let use_hex = hex > square;
    let total = if use_hex { hex } else { square };
    // Floyd's algorithm: n distinct indices in [0, total), O(n) memory
    let mut chosen = std::collections::BTreeSet::new();
    for j in total - n as u64..total {
        let t = ((rng.random::<f64>() * (j + 1) as f64) as u64).min(j);
        if !chosen.insert(t) {
            chosen.insert(j);
        }
    }
    let mut idx: Vec<u64> = chosen.into_iter().collect();
    for i in (1..idx.len()).rev() {
        let j = ((rng.random::<f64>() * (i + 1) as f64) as usize).min(i);
        idx.swap(i, j);
    }
    // the lattice stretched uniformly to fill the span: spacing g >= 1, jitter (g - 1) / 2
    let stretch = |w: Real, h: Real| {
        let g = [w, h]
            .iter()
            .filter(|x| **x > 0.0)
            .map(|x| span / x)
            .fold(Real::INFINITY, Real::min);
        if g.is_finite() { g.max(1.0) } else { 1.0 }
    };
    let (g, site): (Real, Box<dyn Fn(u64) -> Vec2>) = if use_hex {
        let shifted = odd_cols == cols && rows > 1;
        let w = (cols - 1) as Real + if shifted { 0.5 } else { 0.0 };
        let per_pair = cols + odd_cols;
        (
            stretch(w, (rows - 1) as Real * dy),
            Box::new(move |i: u64| {
                let (pair, rest) = (i / per_pair, i % per_pair);
                let (r, c) = if rest < cols {
                    (2 * pair, rest)
                } else {
                    (2 * pair + 1, rest - cols)
                };
                Vec2::new(
                    c as Real + if r % 2 == 1 { 0.5 } else { 0.0 },
                    r as Real * dy,
                )
            }),
        )
    } else {
        (
            stretch((k - 1) as Real, (k - 1) as Real),
            Box::new(move |i: u64| Vec2::new((i % k) as Real, (i / k) as Real)),
        )
    };
    let jitter = 0.5 * (g - 1.0) * 0.999;
    idx.into_iter()
        .map(|i| {
            let p = site(i) * g;
            let a = rng.random::<f64>() * 2.0 * PI;
            let r = jitter * rng.random::<f64>().sqrt();
            Vec2::new(
                (p.x + r * a.cos()).clamp(0.0, span),
                (p.y + r * a.sin()).clamp(0.0, span),
            )
        })
        .collect()
}

/// The global hexatic order `|<psi_6>|` of a set of centres: the mean over centres of
/// `(1/k) sum_j exp(6 i theta_ij)` over the neighbours closer than `reach`, then its modulus
/// (about 0.2 or less for disordered packings of tens of discs, near 1 for a lattice).
pub fn hexatic_order(centres: &[Vec2], reach: Real) -> Real {
    let pairs = pairs_within(centres, reach);
    let mut sum = vec![(0.0, 0.0, 0usize); centres.len()];
    for &(i, j) in &pairs {
        let d = centres[j as usize] - centres[i as usize];
        let th = d.y.atan2(d.x);
        for (k, sign) in [(i as usize, 0.0), (j as usize, PI)] {
            let t = 6.0 * (th + sign);
            sum[k].0 += t.cos();
            sum[k].1 += t.sin();
            sum[k].2 += 1;
        }
    }
    let (mut re, mut im, mut m) = (0.0, 0.0, 0usize);
    for (c, s, k) in sum {
        if k > 0 {
            re += c / k as Real;
            im += s / k as Real;
            m += 1;
        }
    }
    if m == 0 {
        return 0.0;
    }
    (re * re + im * im).sqrt() / m as Real
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::math::polygon_centroid;

    fn min_gap(p: &Packing) -> Real {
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
        m
    }

    fn check_overlap_free(p: &Packing, scene: &SceneParams) {
        assert!(min_gap(p) >= scene.dc() * (1.0 - 1e-9), "{}", min_gap(p));
        let h = scene.dc() / 2.0;
        for x in &p.pos {
            for c in [x.x, x.y] {
                assert!(
                    c >= h * (1.0 - 1e-9) && c <= scene.box_size - h * (1.0 - 1e-9),
                    "{c}"
                );
            }
        }
    }

    fn centroids(p: &Packing) -> Vec<Vec2> {
        (0..p.n_membranes)
            .map(|k| polygon_centroid(p.membrane(k)))
            .collect()
    }

    #[test]
    fn dense_default_scene_places_at_random_not_on_a_lattice() {
        // N = 50, L = 18, n = 64, d_c = l0: beyond random sequential addition's jamming
        let scene = SceneParams::default();
        let lattice = SceneParams {
            placement: Placement::Lattice,
            ..scene.clone()
        };
        let excl = 2.0 * scene.r0 + scene.dc();
        let (mut psi_r, mut psi_l) = (0.0, 0.0);
        let seeds = 8;
        for seed in 1..=seeds {
            let p = place(&SceneParams {
                seed,
                ..scene.clone()
            })
            .unwrap();
            check_overlap_free(&p, &scene);
            psi_r += hexatic_order(&centroids(&p), 1.4 * excl);
            let q = place(&SceneParams {
                seed,
                ..lattice.clone()
            })
            .unwrap();
            check_overlap_free(&q, &lattice);
            psi_l += hexatic_order(&centroids(&q), 1.4 * excl);
        }
        let (psi_r, psi_l) = (psi_r / seeds as Real, psi_l / seeds as Real);
        assert!(psi_r < 0.3, "random placements have hexatic order {psi_r}");
        assert!(
            psi_l > 0.45,
            "lattice placements have hexatic order {psi_l}"
        );
    }

    /// Bond angles mod 60 degrees (in [0, 1) of the period) of all centre pairs closer than
    /// `reach`, and each centre's nearest-neighbour distance.
    fn pair_statistics(c: &[Vec2], reach: Real) -> (Vec<Real>, Vec<Real>) {
        let mut angles = Vec::new();
        let mut nearest = vec![Real::INFINITY; c.len()];
        for (i, j) in pairs_within(c, reach) {
            let d = c[j as usize] - c[i as usize];
            let t = d.y.atan2(d.x).rem_euclid(PI / 3.0) / (PI / 3.0);
            angles.push(t);
            nearest[i as usize] = nearest[i as usize].min(d.norm());
            nearest[j as usize] = nearest[j as usize].min(d.norm());
        }
        (
            angles,
            nearest.into_iter().filter(|d| d.is_finite()).collect(),
        )
    }

    /// Kolmogorov distance of a sample from the uniform distribution on [0, 1).
    fn ks_uniform(mut v: Vec<Real>) -> Real {
        v.sort_by(Real::total_cmp);
        let n = v.len() as Real;
        v.iter()
            .enumerate()
            .map(|(k, x)| (x - k as Real / n).abs().max(((k + 1) as Real / n) - x))
            .fold(0.0, Real::max)
    }

    #[test]
    fn pair_statistics_of_random_starts_are_isotropic_and_broad() {
        // pooled over seeds: bond orientations of neighbouring centres are uniform (no lattice
        // direction) and nearest-neighbour distances spread (no lattice spacing)
        let scene = SceneParams::default();
        let excl = 2.0 * scene.r0 + scene.dc();
        let stats = |placement: Placement| {
            let (mut a, mut d) = (Vec::new(), Vec::new());
            for seed in 1..=16 {
                let p = place(&SceneParams {
                    seed,
                    placement,
                    ..scene.clone()
                })
                .unwrap();
                let (x, y) = pair_statistics(&centroids(&p), 1.4 * excl);
                a.extend(x);
                d.extend(y);
            }
            let mean = d.iter().sum::<Real>() / d.len() as Real;
            let sd = (d.iter().map(|x| (x - mean).powi(2)).sum::<Real>() / d.len() as Real).sqrt();
            (a.len(), ks_uniform(a), sd / mean)
        };
        let (n, ks_r, cv_r) = stats(Placement::Random);
        let (_, ks_l, cv_l) = stats(Placement::Lattice);
        // about 1500 bonds (measured KS: random 0.026, lattice 0.49; spread 0.049 against 0.0026)
        assert!(n > 500, "{n} bonds");
        assert!(ks_r < 0.06, "random: bond angles KS {ks_r}");
        assert!(ks_l > 0.2, "lattice: bond angles KS {ks_l}");
        assert!(
            cv_r > 2.0 * cv_l,
            "nearest-neighbour spread: random {cv_r}, lattice {cv_l}"
        );
    }

    #[test]
    fn dense_small_systems_place() {
        // N = 7 in a box of 6.12 and 6.2 (d_c = l0): random placement with overlap removal
        for box_size in [6.12, 6.2] {
            for seed in 1..=5 {
                let scene = SceneParams {
                    n_membranes: 7,
                    box_size,
                    seed,
                    ..Default::default()
                };
                let p = place(&scene).unwrap_or_else(|e| panic!("box {box_size}: {e}"));
                check_overlap_free(&p, &scene);
            }
        }
    }

    #[test]
    fn same_seed_same_placement_other_seed_differs() {
        for placement in [Placement::Random, Placement::Lattice] {
            let scene = SceneParams {
                n_membranes: 10,
                n_points: 8,
                placement,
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
    }

    #[test]
    fn too_small_box_is_an_error_with_a_bound() {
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
        let PlacementError::BoxTooSmall {
            max_fit, min_box, ..
        } = e;
        assert!(max_fit < 100 && min_box > 10.0, "{max_fit} {min_box}");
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

    #[test]
    fn extreme_boxes_and_radii_place_in_bounded_memory() {
        for (r0, box_size, n) in [
            (1.0, 1e9, 3usize),
            (1e-300, 6.0, 2),
            (1e6, 1e9, 5),
            (1.0, 1e5, 1),
        ] {
            for placement in [Placement::Random, Placement::Lattice] {
                let scene = SceneParams {
                    n_membranes: n,
                    n_points: 8,
                    r0,
                    box_size,
                    placement,
                    ..Default::default()
                };
                let p = place(&scene).unwrap_or_else(|e| panic!("{r0} {box_size}: {e}"));
                assert_eq!(p.len(), n * 8);
                assert!(p.pos.iter().all(|q| q.is_finite()));
            }
        }
    }

    #[test]
    fn cell_list_finds_every_close_pair() {
        let mut rng = placement_rng(3);
        let x: Vec<Vec2> = (0..300)
            .map(|_| Vec2::new(rng.random::<f64>() * 10.0, rng.random::<f64>() * 10.0))
            .collect();
        let got = pairs_within(&x, 0.7);
        let mut want = Vec::new();
        for i in 0..x.len() {
            for j in i + 1..x.len() {
                if (x[i] - x[j]).norm2() < 0.49 {
                    want.push((i as u32, j as u32));
                }
            }
        }
        assert_eq!(got, want);
    }
}
