//! Helpers shared by the integration tests.
#![allow(
    dead_code,
    reason = "each test file uses a different part of these helpers"
)]

use rand::{RngExt, SeedableRng};
use rand_pcg::Pcg64Mcg;
use softgrain::{Real, Vec2};

/// A regular n-gon of circumradius r around c, counter-clockwise, starting at `phase`.
pub fn ring(c: Vec2, r: Real, n: usize, phase: Real) -> Vec<Vec2> {
    (0..n)
        .map(|s| {
            let t = phase + 2.0 * std::f64::consts::PI * s as Real / n as Real;
            c + Vec2::new(t.cos(), t.sin()) * r
        })
        .collect()
}

/// A ring with each point jittered radially and tangentially by up to `amp` (stays simple for
/// small amp).
pub fn wobbly_ring(c: Vec2, r: Real, n: usize, amp: Real, rng: &mut Pcg64Mcg) -> Vec<Vec2> {
    let mut pts = ring(c, r, n, rng.random::<f64>());
    for p in &mut pts {
        p.x += amp * (2.0 * rng.random::<f64>() - 1.0);
        p.y += amp * (2.0 * rng.random::<f64>() - 1.0);
    }
    pts
}

pub fn rng(seed: u64) -> Pcg64Mcg {
    Pcg64Mcg::seed_from_u64(seed)
}

pub fn bits(v: Real) -> u64 {
    v.to_bits()
}
