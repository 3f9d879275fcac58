//! Four-lane helpers of the renderer (four pixels of a row at a time): each lane is the scalar
//! function, so the renderer's results do not depend on how many pixels go together.

use super::geometry::fast_sin;

/// [`fast_sin`] of four arguments.
pub fn fast_sin4(x: [f32; 4]) -> [f32; 4] {
    x.map(fast_sin)
}

/// `exp` of four arguments in `[−87, 88]` (clamped to it), within 2 ulp of the exact value
/// (tested against `f64::exp`): `2ⁿ · exp(r)` with `n = round(x / ln 2)`, `r = x − n·ln 2` in
/// two parts (Cody–Waite) and a degree-7 Taylor polynomial on `|r| ≤ ln 2 / 2`. The same
/// operations on every target, so the same bits everywhere.
pub fn exp4(x: [f32; 4]) -> [f32; 4] {
    x.map(exp_one)
}

/// One lane of [`exp4`].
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

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    proptest! {
        /// `exp4` is within 2 ulp of the exact exponential.
        #[test]
        fn exp4_is_accurate(
            x in prop::array::uniform4(prop_oneof![-87.0f32..88.0, -1.0f32..1.0, -40.0f32..0.0])
        ) {
            let got = exp4(x);
            for i in 0..4 {
                let exact = (x[i] as f64).exp();
                let ulp = (exact as f32).abs() as f64 * f32::EPSILON as f64;
                prop_assert!((got[i] as f64 - exact).abs() <= 2.0 * ulp, "exp({}) = {} vs {exact}", x[i], got[i]);
            }
        }
    }
}
