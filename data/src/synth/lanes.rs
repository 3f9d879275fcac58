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
        fast_sin4_portable(x)
    }
}

/// `exp` of four arguments in `[−87, 88]` (clamped to it), within 2 ulp of the exact value
/// (tested against `f64::exp`): `2ⁿ · exp(r)` with `n = round(x / ln 2)`, `r = x − n·ln 2` in
/// two parts (Cody–Waite) and a degree-7 Taylor polynomial on `|r| ≤ ln 2 / 2`. The same
/// operations on every target, so the same bits everywhere.
pub fn exp4(x: [f32; 4]) -> [f32; 4] {
    #[cfg(target_arch = "x86_64")]
    {
        sse2::exp4(x)
    }
    #[cfg(not(target_arch = "x86_64"))]
    {
        x.map(exp_one)
    }
}

/// One lane of [`exp4`].
#[cfg_attr(all(target_arch = "x86_64", not(test)), allow(dead_code))]
fn exp_one(x: f32) -> f32 {
    let x = x.clamp(EXP_LO, EXP_HI);
    let n = (x * std::f32::consts::LOG2_E).round_ties_even();
    let r = (x - n * LN2_HI) - n * LN2_LO;
    let p = 1.0
        + r * (1.0
            + r * (1.0 / 2.0
                + r * (1.0 / 6.0
                    + r * (1.0 / 24.0
                        + r * (1.0 / 120.0 + r * (1.0 / 720.0 + r * (1.0 / 5040.0)))))));
    p * f32::from_bits(((n as i32 + 127) as u32) << 23)
}

const EXP_LO: f32 = -87.0;
const EXP_HI: f32 = 88.0;
/// ln 2 in two parts: few significant bits in the first, so `n · LN2_HI` is exact.
const LN2_HI: f32 = 0.693_359_4;
const LN2_LO: f32 = -2.121_944_4e-4;

/// Reference for the tests and the version on other targets.
#[cfg_attr(all(target_arch = "x86_64", not(test)), allow(dead_code))]
fn fast_sin4_portable(x: [f32; 4]) -> [f32; 4] {
    x.map(fast_sin)
}

#[cfg(target_arch = "x86_64")]
#[allow(unused_unsafe)] // the SSE2 intrinsics are safe to call in newer Rust, unsafe in 1.85
mod sse2 {
    use std::arch::x86_64::*;
    use std::f32::consts::{FRAC_PI_2, LOG2_E, PI, TAU};

    use super::{EXP_HI, EXP_LO, LN2_HI, LN2_LO};

    /// [`super::exp_one`] on four lanes: the same operations in the same order (`cvtps2dq`
    /// rounds to nearest even, as `round_ties_even` does).
    pub fn exp4(x: [f32; 4]) -> [f32; 4] {
        // SAFETY: SSE2 is part of the x86-64 baseline; the only memory accesses are unaligned
        // loads and stores of local four-element arrays.
        unsafe {
            let set = |v: f32| _mm_set1_ps(v);
            let x = _mm_min_ps(
                _mm_max_ps(_mm_loadu_ps(x.as_ptr()), set(EXP_LO)),
                set(EXP_HI),
            );
            let ni = _mm_cvtps_epi32(_mm_mul_ps(x, set(LOG2_E)));
            let n = _mm_cvtepi32_ps(ni);
            let r = _mm_sub_ps(
                _mm_sub_ps(x, _mm_mul_ps(n, set(LN2_HI))),
                _mm_mul_ps(n, set(LN2_LO)),
            );
            let step = |c: f32, p: __m128| _mm_add_ps(set(c), _mm_mul_ps(r, p));
            let p = step(1.0 / 720.0, set(1.0 / 5040.0));
            let p = step(1.0 / 120.0, p);
            let p = step(1.0 / 24.0, p);
            let p = step(1.0 / 6.0, p);
            let p = step(1.0 / 2.0, p);
            let p = step(1.0, p);
            let p = step(1.0, p);
            let scale =
                _mm_castsi128_ps(_mm_slli_epi32(_mm_add_epi32(ni, _mm_set1_epi32(127)), 23));
            let mut out = [0.0f32; 4];
            _mm_storeu_ps(out.as_mut_ptr(), _mm_mul_ps(p, scale));
            out
        }
    }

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
        /// `exp4` is within 2 ulp of the exact exponential, and lane for lane the portable
        /// version's bits.
        #[test]
        fn exp4_is_accurate_and_matches_the_portable_lanes(
            x in prop::array::uniform4(prop_oneof![-87.0f32..88.0, -1.0f32..1.0, -40.0f32..0.0])
        ) {
            let got = exp4(x);
            for i in 0..4 {
                let exact = (x[i] as f64).exp();
                let ulp = (exact as f32).abs() as f64 * f32::EPSILON as f64;
                prop_assert!((got[i] as f64 - exact).abs() <= 2.0 * ulp, "exp({}) = {} vs {exact}", x[i], got[i]);
                prop_assert_eq!(got[i].to_bits(), exp_one(x[i]).to_bits());
            }
        }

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
