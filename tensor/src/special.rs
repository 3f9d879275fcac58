//! Special functions the standard library lacks.

/// The error function in f64, to about 1e-15 relative (W. J. Cody's rational approximations).
pub fn erf_f64(x: f64) -> f64 {
    // erf(x) = 1 - erfc(x); use the series for small |x| and a continued-fraction-free
    // rational form of erfc for large |x| (Numerical Recipes' erfc with Chebyshev coefficients).
    if x.is_nan() {
        return x;
    }
    let ax = x.abs();
    if ax < 0.5 {
        // Taylor series: erf(x) = 2/sqrt(pi) * sum_{n} (-1)^n x^(2n+1) / (n! (2n+1))
        let x2 = x * x;
        let mut term = x;
        let mut sum = x;
        let mut n = 0.0;
        while n < 60.0 {
            n += 1.0;
            term *= -x2 / n;
            let add = term / (2.0 * n + 1.0);
            sum += add;
            if add.abs() <= 1e-17 * sum.abs() {
                break;
            }
        }
        return sum * std::f64::consts::FRAC_2_SQRT_PI;
    }
    let r = erfc_cheb(ax);
    if x >= 0.0 {
        1.0 - r
    } else {
        r - 1.0
    }
}

#[allow(clippy::excessive_precision)]
/// erfc(z) for z >= 0 by the Chebyshev fit of Numerical Recipes 3rd ed. (`Erf::erfccheb`).
fn erfc_cheb(z: f64) -> f64 {
    const COF: [f64; 28] = [
        -1.3026537197817094,
        6.4196979235649026e-1,
        1.9476473204185836e-2,
        -9.561514786808631e-3,
        -9.46595344482036e-4,
        3.66839497852761e-4,
        4.2523324806907e-5,
        -2.0278578112534e-5,
        -1.624290004647e-6,
        1.303655835580e-6,
        1.5626441722e-8,
        -8.5238095915e-8,
        6.529054439e-9,
        5.059343495e-9,
        -9.91364156e-10,
        -2.27365122e-10,
        9.6467911e-11,
        2.394038e-12,
        -6.886027e-12,
        8.94487e-13,
        3.13092e-13,
        -1.12708e-13,
        3.81e-16,
        7.106e-15,
        -1.523e-15,
        -9.4e-17,
        1.21e-16,
        -2.8e-17,
    ];
    let t = 2.0 / (2.0 + z);
    let ty = 4.0 * t - 2.0;
    let mut d = 0.0;
    let mut dd = 0.0;
    for &c in COF.iter().skip(1).rev() {
        let tmp = d;
        d = ty * d - dd + c;
        dd = tmp;
    }
    t * (-z * z + 0.5 * (COF[0] + ty * d) - dd).exp()
}

/// The error function in f32 (computed in f64 and rounded).
pub fn erf_f32(x: f32) -> f32 {
    erf_f64(x as f64) as f32
}

#[cfg(test)]
mod tests {
    use super::*;
    #[test]
    fn erf_matches_known_values() {
        // Values from a table of erf (Abramowitz & Stegun 7.1), to 1e-12.
        let cases = [
            (0.0, 0.0),
            (0.1, 0.1124629160182849),
            (0.5, 0.5204998778130465),
            (1.0, 0.8427007929497149),
            (2.0, 0.9953222650189527),
            (3.0, 0.9999779095030014),
            (-1.5, -0.9661051464753108),
        ];
        for (x, want) in cases {
            assert!(
                (erf_f64(x) - want).abs() < 1e-12,
                "erf({x}) = {} want {want}",
                erf_f64(x)
            );
        }
    }
}

/// Below this, [`exp_f32_in_place`] gives 0 (`exp(−87.3)` ≈ 1.2·10⁻³⁸, the smallest normal
/// f32): the subnormal results of the library `exp` are flushed.
const EXP_F32_LO: f32 = -87.33;
/// Arguments above this are clamped to it (`exp(88.7)` is near the largest finite f32).
const EXP_F32_HI: f32 = 88.7;
/// ln 2 in two parts (Cody–Waite): few significant bits in the first, so `n · LN2_HI` is exact.
const LN2_HI: f32 = 0.693_359_4;
const LN2_LO: f32 = -2.121_944_4e-4;
/// 1.5·2²³: adding and subtracting it rounds an f32 of magnitude < 2²² to the nearest integer
/// (ties to even) in the default rounding mode, in any vector width.
const ROUND_MAGIC: f32 = 12_582_912.0;

/// The range reduction of the vector `exp`: `x = n·ln 2 + r` with `n = round(x / ln 2)` (ties to
/// even) and `|r| ≤ ln 2 / 2`, `r` from the two-part ln 2; for `|x| < 2²¹·ln 2`.
#[inline(always)]
fn exp_reduce(x: f32) -> (i32, f32) {
    let t = x * std::f32::consts::LOG2_E + ROUND_MAGIC;
    let n = t - ROUND_MAGIC;
    let ni = t.to_bits() as i32 - ROUND_MAGIC.to_bits() as i32;
    (ni, (x - n * LN2_HI) - n * LN2_LO)
}

/// `e^r − 1` for `|r| ≤ ln 2 / 2` by its degree-7 Taylor polynomial (truncation below 2⁻²⁶
/// relative), without the cancellation of `e^r − 1` near 0.
#[inline(always)]
fn expm1_taylor(r: f32) -> f32 {
    r * (1.0
        + r * (1.0 / 2.0
            + r * (1.0 / 6.0
                + r * (1.0 / 24.0 + r * (1.0 / 120.0 + r * (1.0 / 720.0 + r * (1.0 / 5040.0)))))))
}

/// `e^x` of one f32 without branches, so that loops of it vectorise: `2ⁿ · p(r)` with
/// `n = round(x / ln 2)`, `r = x − n·ln 2` (two-part ln 2) and a degree-7 Taylor polynomial on
/// `|r| ≤ ln 2 / 2`. Relative error below 2·2⁻²³ for normal results (tested against
/// `f64::exp`); 0 below
/// −87.33 (where the exact value is subnormal), clamped above 88.7; NaN stays NaN.
#[inline(always)]
pub fn exp_f32_branchless(x: f32) -> f32 {
    let xc = x.clamp(EXP_F32_LO, EXP_F32_HI);
    let (ni, r) = exp_reduce(xc);
    let p = 1.0 + expm1_taylor(r);
    // 2ⁿ for n ∈ [−126, 128]; n = 128 only for x near 88.7, split as 2·2¹²⁷.
    let half = ni >> 1;
    let scale_a = f32::from_bits(((half + 127) as u32) << 23);
    let scale_b = f32::from_bits((((ni - half) + 127) as u32) << 23);
    let y = p * scale_a * scale_b;
    // A NaN argument gives a NaN back (the bit tricks above garble it); flush the underflow.
    // `x + x` rather than `x`: returning the argument itself lets LLVM turn `*v = exp(*v)` into a
    // masked store that skips NaN lanes (`vmaskmovps`, microcoded and about ten times slower
    // than a blend on AMD Zen); the sum is the same quiet NaN.
    if x.is_nan() {
        x + x
    } else if x < EXP_F32_LO {
        0.0
    } else {
        y
    }
}

/// [`exp_f32_branchless`] of every element of `v`, in place, compiled for the CPU's widest
/// vectors ([`crate::kernels::simd::dispatch`]).
pub fn exp_f32_in_place(v: &mut [f32]) {
    crate::kernels::simd::dispatch(
        #[inline(always)]
        || {
            for x in v.iter_mut() {
                *x = exp_f32_branchless(*x);
            }
        },
    )
}

/// The logistic sigmoid `1/(1 + e^{−x})` of one f32 without branches, on the vector `exp`:
/// `e = e^{−|x|} ≤ 1` never overflows, and `σ = 1/(1 + e)` for `x ≥ 0`, `e/(1 + e)` below.
/// Relative error below 4·2⁻²³ (tested against `f64`); 0 below −87.33, where the exact value is
/// subnormal; NaN stays NaN.
#[inline(always)]
pub fn sigmoid_f32_branchless(x: f32) -> f32 {
    let e = exp_f32_branchless(-x.abs());
    let s = 1.0 / (1.0 + e);
    if x >= 0.0 {
        s
    } else {
        e * s
    }
}

/// ELU `x` for `x > 0`, else `α·(eˣ − 1)`, of one f32 without branches. `eˣ − 1` comes from the
/// vector `exp`'s reduction as `2ⁿ·(e^r − 1) + (2ⁿ − 1)`, with `e^r − 1` from its own
/// polynomial, so it keeps full relative precision near 0 (where `eˣ − 1` would cancel); below
/// −30 it is −1 to f32 precision and the argument is clamped there. Relative error of `eˣ − 1`
/// below 4·2⁻²³ (tested against `f64::exp_m1`); NaN stays NaN.
#[inline(always)]
pub fn elu_f32_branchless(x: f32, alpha: f32) -> f32 {
    let xc = x.clamp(-30.0, 0.0);
    let (ni, r) = exp_reduce(xc);
    // 2ⁿ for n ∈ [−44, 0]: normal, and 2ⁿ − 1 exact down to n = −24, within 2⁻²⁵ below.
    let scale = f32::from_bits(((ni + 127) as u32) << 23);
    let em1 = scale * expm1_taylor(r) + (scale - 1.0);
    if x > 0.0 {
        x
    } else if x.is_nan() {
        x + x
    } else {
        alpha * em1
    }
}

/// [`sigmoid_f32_branchless`] of every element of `v`, in place, for the CPU's widest vectors.
pub fn sigmoid_f32_in_place(v: &mut [f32]) {
    crate::kernels::simd::dispatch(
        #[inline(always)]
        || {
            for x in v.iter_mut() {
                *x = sigmoid_f32_branchless(*x);
            }
        },
    )
}

/// [`elu_f32_branchless`] of every element of `v`, in place, for the CPU's widest vectors.
pub fn elu_f32_in_place(v: &mut [f32], alpha: f32) {
    crate::kernels::simd::dispatch(
        #[inline(always)]
        || {
            for x in v.iter_mut() {
                *x = elu_f32_branchless(*x, alpha);
            }
        },
    )
}

#[cfg(test)]
mod exp_tests {
    use super::*;
    use proptest::prelude::*;

    /// Relative error of `a` against the exact `b`, in units of f32's epsilon (2⁻²³).
    fn ulps(a: f32, b: f64) -> f64 {
        ((a as f64) - b).abs() / (b.abs() * f32::EPSILON as f64)
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(2000))]
        #[test]
        fn branchless_exp_is_within_two_ulp(x in -87.3f32..88.7) {
            let got = exp_f32_branchless(x);
            let want = (x as f64).exp();
            prop_assert!(ulps(got, want) <= 2.0, "exp({x}) = {got}, exact {want}");
        }
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(2000))]
        #[test]
        fn branchless_sigmoid_is_within_four_ulp(x in -87.0f32..87.0) {
            let got = sigmoid_f32_branchless(x);
            let want = 1.0 / (1.0 + (-(x as f64)).exp());
            prop_assert!(ulps(got, want) <= 4.0, "sigmoid({x}) = {got}, exact {want}");
        }

        #[test]
        fn branchless_elu_is_within_four_ulp(x in -40.0f32..5.0, small in -1e-3f32..1e-3) {
            for x in [x, small, x * 1e-6] {
                let got = elu_f32_branchless(x, 1.3);
                let want = if x > 0.0 { x as f64 } else { 1.3 * (x as f64).exp_m1() };
                // α·(eˣ − 1): one more rounding than eˣ − 1 itself.
                prop_assert!(got as f64 == want || ulps(got, want) <= 4.5, "elu({x}) = {got}, exact {want}");
            }
        }
    }

    #[test]
    fn sigmoid_and_elu_edges_and_their_slice_versions_agree() {
        assert_eq!(sigmoid_f32_branchless(0.0), 0.5);
        assert_eq!(sigmoid_f32_branchless(-0.0), 0.5);
        assert_eq!(sigmoid_f32_branchless(f32::INFINITY), 1.0);
        assert_eq!(sigmoid_f32_branchless(f32::NEG_INFINITY), 0.0);
        assert_eq!(sigmoid_f32_branchless(200.0), 1.0);
        assert!(sigmoid_f32_branchless(f32::NAN).is_nan());
        assert_eq!(elu_f32_branchless(0.0, 1.0), 0.0);
        assert_eq!(elu_f32_branchless(2.5, 1.0), 2.5);
        assert_eq!(elu_f32_branchless(f32::INFINITY, 1.0), f32::INFINITY);
        assert_eq!(elu_f32_branchless(f32::NEG_INFINITY, 0.5), -0.5);
        assert_eq!(elu_f32_branchless(-1000.0, 1.0), -1.0);
        assert!(elu_f32_branchless(f32::NAN, 1.0).is_nan());
        let xs: Vec<f32> = (0..20_001).map(|i| -100.0 + i as f32 * 0.01).collect();
        let (mut s, mut e) = (xs.clone(), xs.clone());
        sigmoid_f32_in_place(&mut s);
        elu_f32_in_place(&mut e, 0.7);
        for (i, &x) in xs.iter().enumerate() {
            assert_eq!(
                s[i].to_bits(),
                sigmoid_f32_branchless(x).to_bits(),
                "x = {x}"
            );
            assert_eq!(
                e[i].to_bits(),
                elu_f32_branchless(x, 0.7).to_bits(),
                "x = {x}"
            );
        }
    }

    #[test]
    fn branchless_exp_edges_and_the_slice_version_agree() {
        assert_eq!(exp_f32_branchless(0.0), 1.0);
        assert_eq!(exp_f32_branchless(f32::NEG_INFINITY), 0.0);
        assert_eq!(exp_f32_branchless(-1000.0), 0.0);
        assert!(exp_f32_branchless(f32::NAN).is_nan());
        assert!(exp_f32_branchless(88.7).is_finite() && exp_f32_branchless(88.7) > 3.0e38);
        // Every sample of a dense sweep, through the dispatched slice version.
        let xs: Vec<f32> = (0..20_001).map(|i| -100.0 + i as f32 * 0.01).collect();
        let mut v = xs.clone();
        exp_f32_in_place(&mut v);
        for (&x, &y) in xs.iter().zip(&v) {
            assert_eq!(y.to_bits(), exp_f32_branchless(x).to_bits(), "x = {x}");
            if (EXP_F32_LO..=EXP_F32_HI).contains(&x) {
                assert!(ulps(y, (x as f64).exp()) <= 2.0, "exp({x}) = {y}");
            }
        }
    }
}
