//! Which contact law each pair of membranes uses under friction `mixed` (MODEL.md section 3).
//!
//! Friction `high` and `zero` are two surface models: beads that interlock, and smooth
//! polygons. A frustrated packing mixes them. The law of a contact is fixed per pair of
//! membranes for the whole run, so the forces stay the gradient of one energy (a law that
//! changed with the state would not be conservative):
//!
//! * rule `both` (default): a seeded fraction of the membranes is frictional, and a contact is
//!   frictional when both of its membranes are. Interlocking needs corrugation on both
//!   surfaces (beads on a smooth polygon slide: that is the zero law's point-against-polygon
//!   term), and cell-cell adhesion molecules such as cadherins bind their own kind on the
//!   other cell, so adhesion needs both cells to express them. A membrane fraction f gives
//!   about f^2 of the contacts frictional.
//! * rule `either`: frictional when either membrane is (one sticky surface suffices, as for a
//!   cell that adheres to any neighbour); about 1 - (1 - f)^2 of the contacts.
//! * rule `pairs`: each pair of membranes is frictional with probability f, independently (a
//!   fraction of frustrated *contacts*, whatever the membranes), from a hash of the seed and
//!   the pair.

use crate::math::Real;
use crate::params::{MixedRule, SceneParams};

/// The law of every membrane pair under friction `mixed`.
#[derive(Clone, Debug, PartialEq)]
pub enum MixedLaws {
    /// Per-membrane flags: law `high` when both flags are set (`either: false`) or when one is
    /// (`either: true`). Missing flags count as not frictional.
    Membranes {
        /// Membrane k is frictional when `flags[k]`.
        flags: Vec<bool>,
        /// Rule `either` rather than `both`.
        either: bool,
    },
    /// Law `high` for the pairs whose hash of `(seed, a, b)` falls below `fraction`.
    Pairs {
        /// Fraction of frictional pairs.
        fraction: Real,
        /// Seed of the hash.
        seed: u64,
    },
}

impl Default for MixedLaws {
    fn default() -> Self {
        MixedLaws::Membranes {
            flags: Vec::new(),
            either: false,
        }
    }
}

impl MixedLaws {
    /// The law of every membrane pair of `scene` under friction `mixed` (by its `mixed_rule`).
    pub fn of_scene(scene: &SceneParams) -> MixedLaws {
        match scene.mixed_rule {
            MixedRule::Both | MixedRule::Either => MixedLaws::Membranes {
                flags: scene.frictional_membranes(),
                either: scene.mixed_rule == MixedRule::Either,
            },
            MixedRule::Pairs => MixedLaws::Pairs {
                fraction: scene.high_fraction.unwrap_or(0.0),
                seed: scene.seed ^ 0xF1C7_10A1_0000_0005,
            },
        }
    }

    /// True when the contact of membranes `a` and `b` uses law `high`.
    #[inline]
    pub fn high(&self, a: usize, b: usize) -> bool {
        match self {
            MixedLaws::Membranes { flags, either } => {
                let f = |k: usize| flags.get(k).copied().unwrap_or(false);
                if *either { f(a) || f(b) } else { f(a) && f(b) }
            }
            MixedLaws::Pairs { fraction, seed } => pair_uniform(*seed, a, b) < *fraction,
        }
    }

    /// The membrane's own flag (`None` under rule `pairs`: the law belongs to the pair, not to
    /// either membrane).
    pub fn membrane(&self, k: usize) -> Option<bool> {
        match self {
            MixedLaws::Membranes { flags, .. } => Some(flags.get(k).copied().unwrap_or(false)),
            MixedLaws::Pairs { .. } => None,
        }
    }
}

/// A uniform number in [0, 1) from the seed and the unordered pair `{a, b}` (SplitMix64
/// finaliser over the three words).
pub fn pair_uniform(seed: u64, a: usize, b: usize) -> Real {
    let (lo, hi) = (a.min(b) as u64, a.max(b) as u64);
    let mut h = seed ^ 0x9E37_79B9_7F4A_7C15;
    for w in [lo, hi] {
        h = mix(h ^ w.wrapping_mul(0xBF58_476D_1CE4_E5B9));
    }
    (h >> 11) as Real * (1.0 / (1u64 << 53) as Real)
}

fn mix(mut z: u64) -> u64 {
    z = z.wrapping_add(0x9E37_79B9_7F4A_7C15);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}
