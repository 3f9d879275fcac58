//! Four-lane versions of the renderer's scalar math, bit for bit the same per lane: SSE2 on
//! x86-64 (part of its baseline, so always present), one lane at a time elsewhere.

use super::geometry::fast_sin;

/// [`fast_sin`] of four arguments. The same bits as four scalar calls for `|x| < 1.3·10¹⁰`
/// (beyond that the scalar version's saturating integer conversion and SSE2's differ).
pub fn fast_sin4(x: [f32; 4]) -> [f32; 4] {
    #[cfg(target_arch = "x86_64")]
    {
        sse2::fast_sin4(x)
    }
    #[cfg(not(target_arch = "x86_64"))]
    {
        x.map(fast_sin)
    }
}

/// Reference for the tests and the version on other targets.
#[cfg_attr(all(target_arch = "x86_64", not(test)), allow(dead_code))]
fn fast_sin4_portable(x: [f32; 4]) -> [f32; 4] {
    x.map(fast_sin)
}

#[cfg(target_arch = "x86_64")]
#[allow(unused_unsafe)] // the SSE2 intrinsics are safe to call in newer Rust, unsafe in 1.85
mod sse2 {
    use std::arch::x86_64::*;
    use std::f32::consts::{FRAC_PI_2, PI, TAU};

    /// [`super::fast_sin`] on four lanes: the same operations in the same order.
    pub fn fast_sin4(x: [f32; 4]) -> [f32; 4] {
        // SAFETY: SSE2 is part of the x86-64 baseline; the only memory accesses are unaligned
        // loads and stores of local four-element arrays.
        unsafe {
            let set = |v: f32| _mm_set1_ps(v);
            let select =
                |m: __m128, a: __m128, b: __m128| _mm_or_ps(_mm_and_ps(m, a), _mm_andnot_ps(m, b));
            let x = _mm_loadu_ps(x.as_ptr());
            let q = _mm_mul_ps(x, set(1.0 / TAU));
            let half = select(_mm_cmpge_ps(q, _mm_setzero_ps()), set(0.5), set(-0.5));
            let k = _mm_cvtepi32_ps(_mm_cvttps_epi32(_mm_add_ps(q, half)));
            let y = _mm_sub_ps(x, _mm_mul_ps(k, set(TAU)));
            let y = select(
                _mm_cmpgt_ps(y, set(FRAC_PI_2)),
                _mm_sub_ps(set(PI), y),
                select(_mm_cmplt_ps(y, set(-FRAC_PI_2)), _mm_sub_ps(set(-PI), y), y),
            );
            let y2 = _mm_mul_ps(y, y);
            let p = _mm_add_ps(set(-1.0 / 5040.0), _mm_mul_ps(y2, set(1.0 / 362_880.0)));
            let p = _mm_add_ps(set(1.0 / 120.0), _mm_mul_ps(y2, p));
            let p = _mm_add_ps(set(-1.0 / 6.0), _mm_mul_ps(y2, p));
            let p = _mm_add_ps(set(1.0), _mm_mul_ps(y2, p));
            let mut out = [0.0f32; 4];
            _mm_storeu_ps(out.as_mut_ptr(), _mm_mul_ps(y, p));
            out
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn same(a: f32, b: f32) -> bool {
        a.to_bits() == b.to_bits() || (a.is_nan() && b.is_nan())
    }

    proptest! {
        /// Every lane is the scalar `fast_sin`, bit for bit, over arguments like the terrain's
        /// (phases of up to thousands of radians) and near the reduction's branch points.
        #[test]
        fn fast_sin4_is_four_scalar_calls(
            x in prop::array::uniform4(prop_oneof![
                -5.0e3f32..5.0e3,
                (-1000i32..1000).prop_map(|k| k as f32 * std::f32::consts::FRAC_PI_2),
                (-1000i32..1000).prop_map(|k| (k as f32 + 0.5) * std::f32::consts::TAU),
                Just(0.0f32),
                Just(-0.0f32),
            ])
        ) {
            let (a, b) = (fast_sin4(x), fast_sin4_portable(x));
            for i in 0..4 {
                prop_assert!(same(a[i], b[i]), "lane {i}: sin({}) = {} vs {}", x[i], a[i], b[i]);
            }
        }
    }
}
