//! Instruction sets as capabilities, and the kernels that run on them.
//!
//! [`Isa`] names the instruction set of the hot kernels. Its AVX2 variant holds an
//! [`Avx2Token`], which only [`Avx2Token::detect`] can make, after run-time detection: safe code
//! cannot select AVX2 kernels on a CPU without AVX2, so the single `unsafe` call per kernel below
//! rests on the type, not on a convention. (The pattern of pulp's and simd-json's run-time
//! dispatch.)
//!
//! [`Kernels`] is what the ring sweep needs from an instruction set: the kick of one ring, its
//! springs, pressure and walls, the contacts of both frictions, and FIRE's reductions.
//! [`Portable`] implements it with code the compiler vectorises for the target's baseline;
//! [`Avx2Token`] with the intrinsics of [`super::avx2`], one `#[target_feature]` entry per
//! operation. Both compute the same IEEE operations in the same order (fixed lanes, no fused
//! multiply-add), so every choice gives bitwise-identical forces; the cross-ISA tests check it.
//! The sweep and the passes are written once, generic over `Kernels`; the one dispatch on
//! [`Isa`] is [`with_kernels!`].

use super::ForceParams;
use super::contacts::{ContactScratch, contacts_high, contacts_zero};
use super::reduce::{StatAcc, stats_ring};
use super::ring::{RingAcc, RingScratch, ring_forces};
use super::step::{Kick, kick_ring};
use crate::math::Vec2;
use crate::params::PressureLaw;

/// Proof that this CPU runs AVX2 (x86-64 only): obtained only from run-time detection.
#[cfg(target_arch = "x86_64")]
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Avx2Token(());

#[cfg(target_arch = "x86_64")]
impl Avx2Token {
    /// The token, if this CPU has AVX2.
    pub fn detect() -> Option<Avx2Token> {
        std::arch::is_x86_feature_detected!("avx2").then_some(Avx2Token(()))
    }
}

/// The instruction set of the hot kernels.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Isa {
    /// Baseline code for the target (SSE2 on x86-64), vectorised by the compiler.
    Portable,
    /// 256-bit AVX2 intrinsics, with the proof that the CPU has them.
    #[cfg(target_arch = "x86_64")]
    Avx2(Avx2Token),
}

impl Isa {
    /// The widest instruction set this CPU runs.
    pub fn detect() -> Isa {
        #[cfg(target_arch = "x86_64")]
        if let Some(t) = Avx2Token::detect() {
            return Isa::Avx2(t);
        }
        Isa::Portable
    }

    /// Every instruction set this CPU runs (for tests and benchmarks).
    pub fn available() -> Vec<Isa> {
        let mut v = vec![Isa::Portable];
        if Isa::detect() != Isa::Portable {
            v.push(Isa::detect());
        }
        v
    }

    /// Its name.
    pub fn name(self) -> &'static str {
        match self {
            Isa::Portable => "portable",
            #[cfg(target_arch = "x86_64")]
            Isa::Avx2(_) => "avx2",
        }
    }
}

/// The kernels of one instruction set (see the module notes).
pub(super) trait Kernels: Copy {
    /// The integrator update of one ring; its largest squared step per lane into `acc`.
    fn kick_ring<const KEEP: bool, const BACK: bool>(
        self,
        kick: &Kick,
        ring: &mut [Vec2],
        vring: &mut [Vec2],
        fring: &[Vec2],
        acc: &mut RingAcc,
    );
    /// Springs, pressure and walls of one ring (overwrites `fring`).
    fn ring_forces(
        self,
        fp: &ForceParams,
        sc: &mut RingScratch,
        ring: &[Vec2],
        fring: &mut [Vec2],
        acc: &mut RingAcc,
    );
    /// Friction `high`'s contacts of `pairs` (adds to `force`).
    fn contacts_high(
        self,
        fp: &ForceParams,
        pairs: &[(u32, u32)],
        pos: &[Vec2],
        force: &mut [Vec2],
        cs: &mut ContactScratch,
    );
    /// Friction `zero`'s contacts of `terms` (see [`NeighborList::terms`](super::NeighborList::terms); adds to `force`).
    fn contacts_zero(
        self,
        fp: &ForceParams,
        terms: &[[u32; 3]],
        pos: &[Vec2],
        force: &mut [Vec2],
        cs: &mut ContactScratch,
    );
    /// Adds one ring's forces and velocities to FIRE's reductions.
    fn stats_ring(self, st: &mut StatAcc, force: &[Vec2], vel: &[Vec2]);
}

/// The portable kernels.
#[derive(Clone, Copy, Debug)]
pub(super) struct Portable;

impl Kernels for Portable {
    #[inline(always)]
    fn kick_ring<const KEEP: bool, const BACK: bool>(
        self,
        kick: &Kick,
        ring: &mut [Vec2],
        vring: &mut [Vec2],
        fring: &[Vec2],
        acc: &mut RingAcc,
    ) {
        kick_ring::<KEEP, BACK>(kick, ring, vring, fring, acc)
    }
    #[inline(always)]
    fn ring_forces(
        self,
        fp: &ForceParams,
        sc: &mut RingScratch,
        ring: &[Vec2],
        fring: &mut [Vec2],
        acc: &mut RingAcc,
    ) {
        match fp.law {
            PressureLaw::L0 => ring_forces::<false>(fp, ring, fring, sc, acc),
            PressureLaw::Area => ring_forces::<true>(fp, ring, fring, sc, acc),
        }
    }
    #[inline(always)]
    fn contacts_high(
        self,
        fp: &ForceParams,
        pairs: &[(u32, u32)],
        pos: &[Vec2],
        force: &mut [Vec2],
        cs: &mut ContactScratch,
    ) {
        contacts_high(fp, pairs, pos, force, cs)
    }
    #[inline(always)]
    fn contacts_zero(
        self,
        fp: &ForceParams,
        terms: &[[u32; 3]],
        pos: &[Vec2],
        force: &mut [Vec2],
        cs: &mut ContactScratch,
    ) {
        contacts_zero(fp, terms, pos, force, cs)
    }
    #[inline(always)]
    fn stats_ring(self, st: &mut StatAcc, force: &[Vec2], vel: &[Vec2]) {
        stats_ring(st, force, vel)
    }
}

#[cfg(target_arch = "x86_64")]
impl Kernels for Avx2Token {
    #[inline(always)]
    fn kick_ring<const KEEP: bool, const BACK: bool>(
        self,
        kick: &Kick,
        ring: &mut [Vec2],
        vring: &mut [Vec2],
        fring: &[Vec2],
        acc: &mut RingAcc,
    ) {
        // SAFETY: an `Avx2Token` exists only on a CPU with AVX2 (`Avx2Token::detect`).
        unsafe { super::avx2::kick_ring::<KEEP, BACK>(kick, ring, vring, fring, acc) }
    }
    #[inline(always)]
    fn ring_forces(
        self,
        fp: &ForceParams,
        _sc: &mut RingScratch,
        ring: &[Vec2],
        fring: &mut [Vec2],
        acc: &mut RingAcc,
    ) {
        // SAFETY: as above.
        unsafe { super::avx2::ring_forces(fp, ring, fring, acc) }
    }
    #[inline(always)]
    fn contacts_high(
        self,
        fp: &ForceParams,
        pairs: &[(u32, u32)],
        pos: &[Vec2],
        force: &mut [Vec2],
        cs: &mut ContactScratch,
    ) {
        // SAFETY: as above.
        unsafe { super::avx2::contacts_high(fp, pairs, pos, force, cs) }
    }
    #[inline(always)]
    fn contacts_zero(
        self,
        fp: &ForceParams,
        terms: &[[u32; 3]],
        pos: &[Vec2],
        force: &mut [Vec2],
        cs: &mut ContactScratch,
    ) {
        // SAFETY: as above.
        unsafe { super::avx2::contacts_zero(fp, terms, pos, force, cs) }
    }
    #[inline(always)]
    fn stats_ring(self, st: &mut StatAcc, force: &[Vec2], vel: &[Vec2]) {
        // SAFETY: as above.
        unsafe { super::avx2::stats_ring(st, force, vel) }
    }
}

/// Runs `$body` with `$k` bound to the kernels of `$isa` (the one dispatch on the
/// instruction set).
macro_rules! with_kernels {
    ($isa:expr, $k:ident => $body:expr) => {
        match $isa {
            $crate::forces::Isa::Portable => {
                let $k = $crate::forces::kernels::Portable;
                $body
            }
            #[cfg(target_arch = "x86_64")]
            $crate::forces::Isa::Avx2(token) => {
                let $k = token;
                $body
            }
        }
    };
}
pub(super) use with_kernels;
