//! The contact passes over the Verlet list: friction `high` over its candidate pairs, friction
//! `zero` over its candidate terms, both in blocks (a selection pass keeps the pairs or terms in
//! range, a vectorised pass computes their force factors, a last pass adds the forces in list
//! order).

use super::ForceParams;
use super::terms::segment_separation;
use crate::math::{Real, Vec2, rsqrt};

/// Pairs per block of the contact pass (its scratch stays in L1).
pub(super) const CONTACT_BLOCK: usize = 256;

/// Per-block scratch of the contact pass: the pairs or terms in range (index in the block),
/// their separations, `r^2` (then the force factor) and, for segment terms, the lever
/// parameter.
#[derive(Clone, Debug)]
pub(super) struct ContactScratch {
    pub(super) idx: [u32; CONTACT_BLOCK],
    pub(super) dx: [Real; CONTACT_BLOCK],
    pub(super) dy: [Real; CONTACT_BLOCK],
    pub(super) r2: [Real; CONTACT_BLOCK],
    pub(super) t: [Real; CONTACT_BLOCK],
}

impl Default for ContactScratch {
    fn default() -> Self {
        ContactScratch {
            idx: [0; CONTACT_BLOCK],
            dx: [0.0; CONTACT_BLOCK],
            dy: [0.0; CONTACT_BLOCK],
            r2: [1.0; CONTACT_BLOCK],
            t: [0.0; CONTACT_BLOCK],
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

/// Friction `zero`'s selection pass: every term of `block` (`[p, s, q]`: point `p` against
/// segment `[s, q]`, or against point `s` when `q = s`) computed without branching on the range,
/// the terms in range stored at the front of `cs` (block order); returns how many there are.
/// A point term is the segment form on the zero-length segment `[s, s]`: `t = 0` and the
/// separation `p - (s + 0)`, the point-point separation.
#[inline(always)]
pub(super) fn select_zero(
    block: &[[u32; 3]],
    pos: &[Vec2],
    dc2: Real,
    cs: &mut ContactScratch,
) -> usize {
    select_zero_from(block, 0, 0, pos, dc2, cs)
}

/// [`select_zero`] of `block[from..]`, with `m` terms already selected; returns the new count.
#[inline(always)]
pub(super) fn select_zero_from(
    block: &[[u32; 3]],
    from: usize,
    mut m: usize,
    pos: &[Vec2],
    dc2: Real,
    cs: &mut ContactScratch,
) -> usize {
    for (k, &[p, s, q]) in block.iter().enumerate().skip(from) {
        let (d, t) = segment_separation(pos[p as usize], pos[s as usize], pos[q as usize]);
        let r2 = d.norm2();
        cs.idx[m] = k as u32;
        cs.dx[m] = d.x;
        cs.dy[m] = d.y;
        cs.r2[m] = r2;
        cs.t[m] = t;
        m += usize::from(r2 < dc2 && r2 > 0.0);
    }
    m
}

/// Friction `zero`: each point against the other membrane's polygon, both ways (MODEL.md
/// section 3: segment terms minus the doubled point term), over the list's terms.
#[inline(always)]
pub(super) fn contacts_zero(
    fp: &ForceParams,
    terms: &[[u32; 3]],
    pos: &[Vec2],
    force: &mut [Vec2],
    cs: &mut ContactScratch,
) {
    contacts_zero_with(fp, terms, pos, force, cs, select_zero)
}

/// [`contacts_zero`] given the selection pass. Per block of terms: the selection, a vectorised
/// pass of force factors, and a last pass that adds the forces of the terms in range in list
/// order. The same operations, in the same order, as the plain loop over the terms
/// ([`contacts_zero_reference`]), so the same bits.
#[inline(always)]
pub(super) fn contacts_zero_with(
    fp: &ForceParams,
    terms: &[[u32; 3]],
    pos: &[Vec2],
    force: &mut [Vec2],
    cs: &mut ContactScratch,
    select: impl Fn(&[[u32; 3]], &[Vec2], Real, &mut ContactScratch) -> usize,
) {
    let (dc, kc) = (fp.dc, fp.kc);
    for block in terms.chunks(CONTACT_BLOCK) {
        let m = select(block, pos, dc * dc, cs);
        // force factors kc (dc / r - 1), as in `segment_term` and `point_term`
        for r2 in &mut cs.r2[..m] {
            *r2 = kc * (dc * rsqrt(*r2) - 1.0);
        }
        for j in 0..m {
            let [p, s, q] = block[cs.idx[j] as usize];
            let (p, s, q) = (p as usize, s as usize, q as usize);
            let f = Vec2::new(cs.dx[j], cs.dy[j]) * cs.r2[j];
            if q == s {
                force[p] -= f * 2.0;
                force[s] += f * 2.0;
            } else {
                let t = cs.t[j];
                force[p] += f;
                force[s] -= f * (1.0 - t);
                force[q] -= f * t;
            }
        }
    }
}

/// Friction `zero` term by term: the definition that [`contacts_zero`] computes in blocks
/// (tests compare the two bit for bit).
#[cfg(test)]
pub(super) fn contacts_zero_reference(
    fp: &ForceParams,
    terms: &[[u32; 3]],
    pos: &[Vec2],
    force: &mut [Vec2],
) {
    use super::terms::{point_term, segment_term};
    let (dc, kc) = (fp.dc, fp.kc);
    for &[p, s, q] in terms {
        let (p, s, q) = (p as usize, s as usize, q as usize);
        if q == s {
            if let Some((f, _)) = point_term(pos[p], pos[s], dc, kc) {
                force[p] -= f * 2.0;
                force[s] += f * 2.0;
            }
        } else if let Some((f, t, _)) = segment_term(pos[p], pos[s], pos[q], dc, kc) {
            force[p] += f;
            force[s] -= f * (1.0 - t);
            force[q] -= f * t;
        }
    }
}

/// Friction `zero` pair by pair, every pair's three terms: the form the terms of a list
/// reproduce (tests compare the two bit for bit).
#[cfg(test)]
pub(super) fn contacts_zero_pairs_reference(
    fp: &ForceParams,
    pairs: &[(u32, u32)],
    pos: &[Vec2],
    force: &mut [Vec2],
) {
    use super::terms::{RingIndex, point_term, segment_term};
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
