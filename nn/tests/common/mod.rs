//! Helpers of the loss and metric tests: the fixture reader (nn/tests/fixtures/losses.safetensors,
//! format in tools/fixtures/make_loss_fixtures.py), the proptest config and gradcheck.
#![allow(dead_code)]

use std::collections::BTreeMap;
use std::path::PathBuf;

use fathom_tensor::{Float, Tensor};
use safetensors::{Dtype, SafeTensors};
use serde_json::Value;

// The proptest config, random inputs and the gradcheck wrapper are autograd's test helpers.
#[path = "../../../autograd/tests/common/mod.rs"]
mod grad;
#[allow(unused_imports)] // metrics.rs uses none of them
pub use grad::{check, config, distinct, rand};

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
