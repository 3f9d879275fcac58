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
