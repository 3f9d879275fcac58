//! The value noise's building blocks on four SSE2 lanes, shared by the one-point noise (whose
//! lanes are corners) and the four-point noise (whose lanes are points): the lattice hash's
//! finaliser, the lattice cell of a coordinate, and interpolation. Each is the scalar
//! operation of `texture.rs` per lane, in the same order, so the same bits.
//!
//! SSE2 is part of the x86-64 baseline, so calling these intrinsics is always sound; the
//! functions are safe and hold one `unsafe` block each for the Rust versions (1.85) that still
//! mark the intrinsics `unsafe`.
#![cfg(target_arch = "x86_64")]
#![allow(unused_unsafe)]

use std::arch::x86_64::*;

/// `a · k` per 32-bit lane, wrapping (two `pmuludq`: SSE2 has no `pmulld`).
#[inline(always)]
pub(crate) fn mul32(a: __m128i, k: u32) -> __m128i {
    // SAFETY: SSE2 register operations only (baseline on x86-64).
    unsafe {
        let k = _mm_set1_epi32(k as i32);
        let even = _mm_mul_epu32(a, k);
        let odd = _mm_mul_epu32(_mm_srli_epi64(a, 32), k);
        _mm_unpacklo_epi32(
            _mm_shuffle_epi32(even, 0b00_00_10_00),
            _mm_shuffle_epi32(odd, 0b00_00_10_00),
        )
    }
}

/// The lattice hash's finaliser (`texture::mix`, a "lowbias32" variant) and its top 24 bits as
/// a value in `[0, 1)` (`texture::unit`), per lane.
#[inline(always)]
pub(crate) fn mix_unit(mut h: __m128i) -> __m128 {
    // SAFETY: SSE2 register operations only (baseline on x86-64).
    unsafe {
        h = _mm_xor_si128(h, _mm_srli_epi32(h, 16));
        h = mul32(h, 0x7feb_352d);
        h = _mm_xor_si128(h, _mm_srli_epi32(h, 15));
        h = mul32(h, 0x846c_a68b);
        h = _mm_xor_si128(h, _mm_srli_epi32(h, 16));
        _mm_mul_ps(
            _mm_cvtepi32_ps(_mm_srli_epi32(h, 8)),
            _mm_set1_ps(1.0 / (1u32 << 24) as f32),
        )
    }
}

/// Per lane, the lattice coordinate `⌊x⌋` (for `|x| < 2³¹`) and the smoothstepped position
/// `t² (3 − 2t)` of `x` in its cell: truncate, step down where truncation went up.
#[inline(always)]
pub(crate) fn lattice_axis(x: __m128) -> (__m128i, __m128) {
    // SAFETY: SSE2 register operations only (baseline on x86-64).
    unsafe {
        let trunc = _mm_cvttps_epi32(x);
        // −1 (all bits set) in the lanes where truncation went up, i.e. below zero.
        let up = _mm_castps_si128(_mm_cmpgt_ps(_mm_cvtepi32_ps(trunc), x));
        let i = _mm_add_epi32(trunc, up);
        let f = _mm_sub_ps(x, _mm_cvtepi32_ps(i));
        let t = _mm_mul_ps(
            _mm_mul_ps(f, f),
            _mm_sub_ps(_mm_set1_ps(3.0), _mm_mul_ps(_mm_set1_ps(2.0), f)),
        );
        (i, t)
    }
}

/// `a + (b − a) · t` per lane.
#[inline(always)]
pub(crate) fn lerp(a: __m128, b: __m128, t: __m128) -> __m128 {
    // SAFETY: SSE2 register operations only (baseline on x86-64).
    unsafe { _mm_add_ps(a, _mm_mul_ps(_mm_sub_ps(b, a), t)) }
}
