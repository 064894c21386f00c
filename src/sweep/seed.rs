//! Replica ids and seeds: pure functions of canonical parameters (SHA-256), portable across
//! platforms, thread counts and shard splits.
//!
//! * The *grid point hash* covers the scene, protocol and relaxation parameters except the seed.
//! * A derived replica seed is `H(master seed, grid point hash, k)` for the k-th seed of a point,
//!   so adding axis values to a sweep never reshuffles the seeds of points that were already there.
//! * The *replica id* covers all parameters including the seed and [`crate::PHYSICS_VERSION`]:
//!   equal ids mean equal physics, so finished replicas are reused across runs and sweeps.

use sha2::{Digest, Sha256};

/// SHA-256 of `bytes` as lowercase hex.
pub fn sha256_hex(bytes: &[u8]) -> String {
    let d = Sha256::digest(bytes);
    d.iter().map(|b| format!("{b:02x}")).collect()
}

/// Derived seed of the `k`-th replica of a grid point.
pub fn derive_seed(master: u64, point_hash: &str, k: u64) -> u64 {
    let mut h = Sha256::new();
    h.update(b"softgrain-seed-v1");
    h.update(master.to_le_bytes());
    h.update(point_hash.as_bytes());
    h.update(k.to_le_bytes());
    let d = h.finalize();
    // Keep it within i64 so that every client (pandas, Polars, DuckDB) reads it exactly.
    u64::from_le_bytes(d[..8].try_into().expect("8 bytes")) >> 1
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn derived_seeds_are_stable_and_distinct() {
        // Pinned values (computed independently: SHA-256 of the tag, the little-endian master
        // seed, the point hash and the little-endian index; the first 8 bytes, little-endian,
        // shifted right by one). A change here changes every derived seed and every replica id.
        assert_eq!(derive_seed(1, "abc", 0), 4624844145695805181);
        assert_eq!(derive_seed(1, "abc", 1), 8385911250239261705);
        assert_eq!(derive_seed(2026, "0123abcd", 3), 3631866024553976627);
        assert_ne!(derive_seed(1, "abc", 0), derive_seed(1, "abc", 1));
        assert_ne!(derive_seed(1, "abc", 0), derive_seed(2, "abc", 0));
        assert_eq!(
            sha256_hex(b"abc"),
            "ba7816bf8f01cfea414140de5dae2223b00361a396177a9cb410ff61f20015ad"
        );
    }
}
