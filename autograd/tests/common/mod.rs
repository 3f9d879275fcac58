//! Helpers shared by the autograd tests.
#![allow(dead_code)]

use fathom_autograd::{gradcheck, GradcheckOptions, Var};
use fathom_tensor::{Result, Rng, Tensor};
use proptest::test_runner::Config;

/// proptest configuration: `FATHOM_PROPTEST_CASES` cases (default `default_cases`).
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

/// Runs gradcheck with PyTorch's defaults and fails the test with the report if it does not pass.
pub fn check(what: &str, f: impl Fn(&[Var<f64>]) -> Result<Var<f64>>, inputs: &[Tensor<f64>]) {
    let r = gradcheck(f, inputs, &GradcheckOptions::default())
        .unwrap_or_else(|e| panic!("{what}: {e}"));
    assert!(r.passed(), "{what}: {r}");
}
