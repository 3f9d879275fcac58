//! Helpers shared by the integration tests of every fathom crate (a dev-dependency only): the
//! proptest configuration, tolerance checks, random inputs and gradcheck for gradient tests, and
//! the reader of the PyTorch fixtures that `tools/fixtures/` writes.

pub mod fixtures;

use fathom_autograd::{gradcheck, GradcheckOptions, Var};
use fathom_tensor::{Float, Result, Rng, Tensor};
use proptest::test_runner::Config;

/// proptest configuration: `FATHOM_PROPTEST_CASES` cases (default `default_cases`), so CI stays
/// fast and a longer local soak is one environment variable away.
pub fn config(default_cases: u32) -> Config {
    let cases = std::env::var("FATHOM_PROPTEST_CASES")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(default_cases);
    Config {
        cases,
        failure_persistence: None,
        ..Config::default()
    }
}

/// Asserts `|got - want| <= atol + rtol * |want|` elementwise (NaN matches NaN), naming the first
/// offending index.
pub fn assert_close<T: Float>(got: &[T], want: &[T], rtol: f64, atol: f64, what: &str) {
    assert_eq!(
        got.len(),
        want.len(),
        "{what}: length {} vs {}",
        got.len(),
        want.len()
    );
    for (i, (&g, &w)) in got.iter().zip(want).enumerate() {
        let (g, w) = (g.to_f64(), w.to_f64());
        let ok = (g - w).abs() <= atol + rtol * w.abs() || (g.is_nan() && w.is_nan()) || g == w;
        assert!(
            ok,
            "{what}: element {i}: got {g}, want {w} (|diff| {:e}, rtol {rtol}, atol {atol})",
            (g - w).abs()
        );
    }
}

/// Asserts equal shapes and every element of `got` finite and within `atol + rtol·|want|`.
pub fn assert_tensor_close<T: Float>(
    what: &str,
    got: &Tensor<T>,
    want: &Tensor<T>,
    rtol: f64,
    atol: f64,
) {
    assert_eq!(got.shape(), want.shape(), "{what}: shape");
    for (i, (&a, &b)) in got.data().iter().zip(want.data()).enumerate() {
        let (a, b) = (a.to_f64(), b.to_f64());
        assert!(
            a.is_finite() && (a - b).abs() <= atol + rtol * b.abs(),
            "{what}[{i}]: got {a:e}, want {b:e} (|diff| {:e})",
            (a - b).abs()
        );
    }
}

/// Largest magnitude in a slice, for tolerances that scale with the data.
pub fn max_abs<T: Float>(v: &[T]) -> f64 {
    v.iter().fold(0.0f64, |m, x| m.max(x.to_f64().abs()))
}

/// Uniform values in [lo, hi).
pub fn rand(shape: &[usize], lo: f64, hi: f64, seed: u64) -> Tensor<f64> {
    Tensor::rand_uniform(shape, lo, hi, &mut Rng::seed(seed))
}

/// Distinct values, at least 0.05 apart, shuffled: inputs for max-type ops, where a near-tie
/// within the finite-difference step would make the numerical derivative meaningless.
pub fn distinct(shape: &[usize], seed: u64) -> Tensor<f64> {
    let n: usize = shape.iter().product();
    let mut r = Rng::seed(seed);
    let mut v: Vec<f64> = (0..n)
        .map(|i| (i as f64 - n as f64 / 2.0) * 0.05 + r.uniform(0.0, 0.01))
        .collect();
    for i in (1..n).rev() {
        v.swap(i, r.below(i as u64 + 1) as usize);
    }
    Tensor::from_vec(v, shape).unwrap()
}

/// Offsets for a second input of an L1-type loss: `distinct` values pushed 0.05 further from
/// zero, so every offset is at least 0.04 from zero and from every other. Added to one input
/// they keep the difference of the two, and its differences between pixels, clear of |·|'s
/// kink, where a finite difference across the kink would not match any one-sided derivative.
pub fn kink_free_offsets(shape: &[usize], seed: u64) -> Tensor<f64> {
    distinct(shape, seed).map(|v| if v < 0.0 { v - 0.05 } else { v + 0.05 })
}

/// Runs gradcheck with PyTorch's defaults and fails the test with the report if it does not pass.
pub fn check(what: &str, f: impl Fn(&[Var<f64>]) -> Result<Var<f64>>, inputs: &[Tensor<f64>]) {
    let r = gradcheck(f, inputs, &GradcheckOptions::default())
        .unwrap_or_else(|e| panic!("{what}: {e}"));
    assert!(r.passed(), "{what}: {r}");
}
