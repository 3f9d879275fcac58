//! Helpers of the loss and metric tests: the fixture reader (nn/tests/fixtures/losses.safetensors,
//! format in tools/fixtures/make_loss_fixtures.py), the proptest config and gradcheck.
#![allow(dead_code)]

use std::collections::BTreeMap;
use std::path::PathBuf;

use fathom_autograd::{gradcheck, GradcheckOptions, Var};
use fathom_tensor::{Float, Result, Rng, Tensor};
use proptest::test_runner::Config;
use safetensors::{Dtype, SafeTensors};
use serde_json::Value;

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

/// Distinct values at least 0.05 apart, shuffled (inputs of max-type ops).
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

/// Runs gradcheck with PyTorch's defaults; fails with the report.
pub fn check(what: &str, f: impl Fn(&[Var<f64>]) -> Result<Var<f64>>, inputs: &[Tensor<f64>]) {
    let r = gradcheck(f, inputs, &GradcheckOptions::default())
        .unwrap_or_else(|e| panic!("{what}: {e}"));
    assert!(r.passed(), "{what}: {r}");
}

/// The loss/metric fixture file.
pub struct Fixture {
    bytes: Vec<u8>,
    /// Case → parameters.
    pub cases: BTreeMap<String, Value>,
}

impl Fixture {
    pub fn load() -> Fixture {
        let path =
            PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/losses.safetensors");
        let bytes =
            std::fs::read(&path).unwrap_or_else(|e| panic!("cannot read {}: {e}", path.display()));
        let (_, meta) = SafeTensors::read_metadata(&bytes).unwrap();
        let cases = meta
            .metadata()
            .as_ref()
            .expect("no __metadata__")
            .iter()
            .map(|(k, v)| (k.clone(), serde_json::from_str(v).unwrap()))
            .collect();
        Fixture { bytes, cases }
    }

    pub fn has(&self, case: &str, role: &str) -> bool {
        SafeTensors::deserialize(&self.bytes)
            .unwrap()
            .tensor(&format!("{case}.{role}"))
            .is_ok()
    }

    /// Tensor `<case>.<role>` converted to `T` (f64 values rounded to f32 for `T = f32`).
    pub fn get<T: Float>(&self, case: &str, role: &str) -> Tensor<T> {
        let name = format!("{case}.{role}");
        let st = SafeTensors::deserialize(&self.bytes).unwrap();
        let t = st
            .tensor(&name)
            .unwrap_or_else(|_| panic!("no tensor {name}"));
        let d = t.data();
        let vals: Vec<f64> = match t.dtype() {
            Dtype::F64 => d
                .chunks_exact(8)
                .map(|c| f64::from_le_bytes(c.try_into().unwrap()))
                .collect(),
            Dtype::F32 => d
                .chunks_exact(4)
                .map(|c| f32::from_le_bytes(c.try_into().unwrap()) as f64)
                .collect(),
            other => panic!("{name}: unexpected dtype {other:?}"),
        };
        Tensor::from_vec(vals.into_iter().map(T::from_f64).collect(), t.shape()).unwrap()
    }

    /// Expected output for precision `T`: `<role>` (f64) or `<role>_f32`.
    pub fn want<T: Float>(&self, case: &str, role: &str) -> Tensor<T> {
        if T::NAME == "f64" {
            self.get(case, role)
        } else {
            self.get(case, &format!("{role}_f32"))
        }
    }
}

/// Fails unless every element of `got` is within `atol + rtol·|want|`.
pub fn assert_close<T: Float>(what: &str, got: &Tensor<T>, want: &Tensor<T>, rtol: f64, atol: f64) {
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
