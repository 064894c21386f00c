//! The contact passes over the Verlet list's candidate pairs: friction `high` in blocks of
//! pairs (a selection pass keeps the pairs in range, a vectorised pass computes their force
//! factors, a last pass adds the forces in pair order), friction `zero` in blocks the same way
//! (three terms per pair).

use super::ForceParams;
use super::terms::{RingIndex, segment_separation};
use crate::math::{Real, Vec2, rsqrt};

/// Pairs per block of the contact pass (its scratch stays in L1).
pub(super) const CONTACT_BLOCK: usize = 256;

/// Per-block scratch of the contact pass: the pairs in range and their separations.
#[derive(Clone, Debug)]
pub(super) struct ContactScratch {
    pub(super) idx: [u32; CONTACT_BLOCK],
    pub(super) dx: [Real; CONTACT_BLOCK],
    pub(super) dy: [Real; CONTACT_BLOCK],
    pub(super) r2: [Real; CONTACT_BLOCK],
    /// Friction `zero`'s scratch.
    pub(super) zero: Box<ZeroScratch>,
}

impl Default for ContactScratch {
    fn default() -> Self {
        ContactScratch {
            idx: [0; CONTACT_BLOCK],
            dx: [0.0; CONTACT_BLOCK],
            dy: [0.0; CONTACT_BLOCK],
            r2: [1.0; CONTACT_BLOCK],
            zero: Box::default(),
        }
    }
}

/// Friction `high`: central point-point repulsion over the candidate pairs. Per block of pairs:
/// a branch-free pass keeps the pairs in range (about half of the candidates, in no predictable
/// pattern), a vectorised pass computes their force factors, and a last pass adds the forces in
/// pair order. Same operations, in the same order, as the plain loop over pairs.
#[inline(always)]
pub(super) fn contacts_high(
    fp: &ForceParams,
    pairs: &[(u32, u32)],
    pos: &[Vec2],
    force: &mut [Vec2],
    cs: &mut ContactScratch,
) {
    contacts_high_with(fp, pairs, pos, force, cs, select_high)
}

/// [`contacts_high`] given the selection pass: `select(block, pos, dc^2, cs)` stores the pairs
/// of `block` in range (index in the block, separation, `r^2`) at the front of `cs`, in block
/// order, and returns how many there are.
#[inline(always)]
pub(super) fn contacts_high_with(
    fp: &ForceParams,
    pairs: &[(u32, u32)],
    pos: &[Vec2],
    force: &mut [Vec2],
    cs: &mut ContactScratch,
    select: impl Fn(&[(u32, u32)], &[Vec2], Real, &mut ContactScratch) -> usize,
) {
    let (dc, kc) = (fp.dc, fp.kc);
    for block in pairs.chunks(CONTACT_BLOCK) {
        let m = select(block, pos, dc * dc, cs);
        // force factor kc (dc - r) / r = kc (dc / r - 1), stored over r2 (as in `point_term`)
        for r2 in &mut cs.r2[..m] {
            *r2 = kc * (dc * rsqrt(*r2) - 1.0);
        }
        for j in 0..m {
            let (a, b) = block[cs.idx[j] as usize];
            let f = Vec2::new(cs.dx[j], cs.dy[j]) * cs.r2[j];
            force[a as usize] += f;
            force[b as usize] -= f;
        }
    }
}

/// The selection pass of [`contacts_high`], branch-free (see [`contacts_high_with`]).
#[inline(always)]
pub(super) fn select_high(
    block: &[(u32, u32)],
    pos: &[Vec2],
    dc2: Real,
    cs: &mut ContactScratch,
) -> usize {
    select_high_from(block, 0, 0, pos, dc2, cs)
}

/// [`select_high`] of `block[from..]`, with `m` pairs already selected; returns the new count.
#[inline(always)]
pub(super) fn select_high_from(
    block: &[(u32, u32)],
    from: usize,
    mut m: usize,
    pos: &[Vec2],
    dc2: Real,
    cs: &mut ContactScratch,
) -> usize {
    for (k, &(a, b)) in block.iter().enumerate().skip(from) {
        let d = pos[a as usize] - pos[b as usize];
        let r2 = d.norm2();
        cs.idx[m] = k as u32;
        cs.dx[m] = d.x;
        cs.dy[m] = d.y;
        cs.r2[m] = r2;
        m += usize::from(r2 < dc2 && r2 > 0.0);
    }
    m
}

/// Pairs per block of friction `zero`'s contact pass (its arrays stay in L1).
pub(super) const ZERO_BLOCK: usize = 128;

/// Per-block scratch of friction `zero`'s contact pass: for each pair with a term in range,
/// its index in the block, which of its three terms are in range (bit 1: point `a` against
/// segment `[b, b+1]`, 2: `b` against `[a, a+1]`, 4: `a` against `b`), and each term's
/// separation, `r^2` (then its force factor) and lever parameter.
#[derive(Clone, Debug)]
pub(super) struct ZeroScratch {
    pub(super) idx: [u32; ZERO_BLOCK],
    pub(super) terms: [u8; ZERO_BLOCK],
    pub(super) dx: [[Real; ZERO_BLOCK]; 3],
    pub(super) dy: [[Real; ZERO_BLOCK]; 3],
    pub(super) r2: [[Real; ZERO_BLOCK]; 3],
    pub(super) t: [[Real; ZERO_BLOCK]; 2],
}

impl Default for ZeroScratch {
    fn default() -> Self {
        ZeroScratch {
            idx: [0; ZERO_BLOCK],
            terms: [0; ZERO_BLOCK],
            dx: [[0.0; ZERO_BLOCK]; 3],
            dy: [[0.0; ZERO_BLOCK]; 3],
            r2: [[1.0; ZERO_BLOCK]; 3],
            t: [[0.0; ZERO_BLOCK]; 2],
        }
    }
}

/// The selection pass of friction `zero`: every term of every pair of `block` computed without
/// branching on the range, the pairs with a term in range stored at the front of `zs` (block
/// order); returns how many there are.
#[inline(always)]
pub(super) fn select_zero(
    block: &[(u32, u32)],
    ri: RingIndex,
    pos: &[Vec2],
    dc2: Real,
    zs: &mut ZeroScratch,
) -> usize {
    select_zero_from(block, 0, 0, ri, pos, dc2, zs)
}

/// [`select_zero`] of `block[from..]`, with `m` pairs already selected; returns the new count.
#[inline(always)]
pub(super) fn select_zero_from(
    block: &[(u32, u32)],
    from: usize,
    mut m: usize,
    ri: RingIndex,
    pos: &[Vec2],
    dc2: Real,
    zs: &mut ZeroScratch,
) -> usize {
    let inr = |r2: Real| r2 < dc2 && r2 > 0.0;
    for (k, &(a, b)) in block.iter().enumerate().skip(from) {
        let (a, b) = (a as usize, b as usize);
        let (na, nb) = (ri.next(a), ri.next(b));
        let (pa, pb) = (pos[a], pos[b]);
        let (d1, t1) = segment_separation(pa, pb, pos[nb]);
        let (d2, t2) = segment_separation(pb, pa, pos[na]);
        let d3 = pa - pb;
        let (r1, r2, r3) = (d1.norm2(), d2.norm2(), d3.norm2());
        let terms = u8::from(inr(r1)) | (u8::from(inr(r2)) << 1) | (u8::from(inr(r3)) << 2);
        zs.idx[m] = k as u32;
        zs.terms[m] = terms;
        for (i, (d, r)) in [(d1, r1), (d2, r2), (d3, r3)].into_iter().enumerate() {
            zs.dx[i][m] = d.x;
            zs.dy[i][m] = d.y;
            zs.r2[i][m] = r;
        }
        zs.t[0][m] = t1;
        zs.t[1][m] = t2;
        m += usize::from(terms != 0);
    }
    m
}

/// Friction `zero`: each point against the other membrane's polygon, both ways (MODEL.md
/// section 3: segment terms minus the doubled point term).
#[inline(always)]
pub(super) fn contacts_zero(
    fp: &ForceParams,
    pairs: &[(u32, u32)],
    pos: &[Vec2],
    force: &mut [Vec2],
    zs: &mut ZeroScratch,
) {
    contacts_zero_with(fp, pairs, pos, force, zs, select_zero)
}

/// [`contacts_zero`] given the selection pass. Per block of pairs: the selection (every term
/// computed without branching, the pairs with a term in range kept), a vectorised pass of
/// force factors, and a last pass that adds the forces of the terms in range in pair order.
/// The same operations, in the same order, as the plain loop over pairs
/// ([`contacts_zero_reference`]), so the same bits.
#[inline(always)]
pub(super) fn contacts_zero_with(
    fp: &ForceParams,
    pairs: &[(u32, u32)],
    pos: &[Vec2],
    force: &mut [Vec2],
    zs: &mut ZeroScratch,
    select: impl Fn(&[(u32, u32)], RingIndex, &[Vec2], Real, &mut ZeroScratch) -> usize,
) {
    let (dc, kc) = (fp.dc, fp.kc);
    let ri = RingIndex::new(fp.n_points);
    for block in pairs.chunks(ZERO_BLOCK) {
        let m = select(block, ri, pos, dc * dc, zs);
        // force factors kc (dc / r - 1), as in `segment_term` and `point_term` (every term of
        // the pairs kept; those out of range are not used)
        for r2 in &mut zs.r2 {
            for r2 in &mut r2[..m] {
                *r2 = kc * (dc * rsqrt(*r2) - 1.0);
            }
        }
        for j in 0..m {
            let (a, b) = block[zs.idx[j] as usize];
            let (a, b) = (a as usize, b as usize);
            let terms = zs.terms[j];
            let f = |i: usize| Vec2::new(zs.dx[i][j], zs.dy[i][j]) * zs.r2[i][j];
            if terms & 1 != 0 {
                let (f, t, nb) = (f(0), zs.t[0][j], ri.next(b));
                force[a] += f;
                force[b] -= f * (1.0 - t);
                force[nb] -= f * t;
            }
            if terms & 2 != 0 {
                let (f, t, na) = (f(1), zs.t[1][j], ri.next(a));
                force[b] += f;
                force[a] -= f * (1.0 - t);
                force[na] -= f * t;
            }
            if terms & 4 != 0 {
                let f = f(2);
                force[a] -= f * 2.0;
                force[b] += f * 2.0;
            }
        }
    }
}

/// Friction `zero` pair by pair: the definition that [`contacts_zero`] computes in blocks
/// (tests compare the two bit for bit).
#[cfg(test)]
pub(super) fn contacts_zero_reference(
    fp: &ForceParams,
    pairs: &[(u32, u32)],
    pos: &[Vec2],
    force: &mut [Vec2],
) {
    use super::terms::{point_term, segment_term};
    let (dc, kc) = (fp.dc, fp.kc);
    let ri = RingIndex::new(fp.n_points);
    for &(a, b) in pairs {
        let (a, b) = (a as usize, b as usize);
        let (na, nb) = (ri.next(a), ri.next(b));
        if let Some((f, t, _)) = segment_term(pos[a], pos[b], pos[nb], dc, kc) {
            force[a] += f;
            force[b] -= f * (1.0 - t);
            force[nb] -= f * t;
        }
        if let Some((f, t, _)) = segment_term(pos[b], pos[a], pos[na], dc, kc) {
            force[b] += f;
            force[a] -= f * (1.0 - t);
            force[na] -= f * t;
        }
        if let Some((f, _)) = point_term(pos[a], pos[b], dc, kc) {
            force[a] -= f * 2.0;
            force[b] += f * 2.0;
        }
    }
}
