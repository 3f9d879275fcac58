//! Helpers shared by the integration tests of fathom-tensor.
#![allow(dead_code)]

use fathom_tensor::Float;
use proptest::test_runner::Config;

/// proptest configuration: `FATHOM_PROPTEST_CASES` cases (default `default_cases`), so CI stays
/// fast and a longer local soak is one environment variable away.
pub fn config(default_cases: u32) -> Config {
    let cases = std::env::var("FATHOM_PROPTEST_CASES")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(default_cases);
    Config { cases, failure_persistence: None, ..Config::default() }
}

/// Asserts `|got - want| <= atol + rtol * |want|` elementwise, naming the first offending index.
pub fn assert_close<T: Float>(got: &[T], want: &[T], rtol: f64, atol: f64, what: &str) {
    assert_eq!(got.len(), want.len(), "{what}: length {} vs {}", got.len(), want.len());
    for (i, (&g, &w)) in got.iter().zip(want).enumerate() {
        let (g, w) = (g.to_f64(), w.to_f64());
        let ok = (g - w).abs() <= atol + rtol * w.abs() || (g.is_nan() && w.is_nan()) || g == w;
        assert!(ok, "{what}: element {i}: got {g}, want {w} (|diff| {:e}, rtol {rtol}, atol {atol})", (g - w).abs());
    }
}

/// Largest magnitude in a slice, for tolerances that scale with the data.
pub fn max_abs<T: Float>(v: &[T]) -> f64 {
    v.iter().fold(0.0f64, |m, x| m.max(x.to_f64().abs()))
}
