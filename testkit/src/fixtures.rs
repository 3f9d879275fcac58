//! Reader of the PyTorch fixtures: safetensors files whose `__metadata__` maps each case to its
//! JSON parameters and whose tensors are named `<case>.<role>` (format:
//! `tensor/tests/fixtures/README.md`).

use std::collections::BTreeMap;
use std::path::PathBuf;

use fathom_tensor::ops::nn::Conv2dOptions;
use fathom_tensor::{Float, Tensor};
use safetensors::{Dtype, SafeTensors};
use serde_json::Value;

/// One fixture file: its tensors by name and its per-case parameters.
pub struct Fixture {
    bytes: Vec<u8>,
    /// Case name → parameters.
    pub cases: BTreeMap<String, Value>,
    /// The file's name without extension, for messages.
    pub family: String,
}

/// The kernel fixtures' folder, `tensor/tests/fixtures/`.
fn dir() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../tensor/tests/fixtures")
}

impl Fixture {
    /// Loads `<family>.safetensors` from the tensor crate's fixtures.
    pub fn load(family: &str) -> Fixture {
        Self::load_path(&dir().join(format!("{family}.safetensors")), family)
    }

    /// Loads a fixture file at `path`.
    pub fn load_path(path: &std::path::Path, family: &str) -> Fixture {
        let bytes =
            std::fs::read(path).unwrap_or_else(|e| panic!("cannot read {}: {e}", path.display()));
        let (_, meta) = SafeTensors::read_metadata(&bytes)
            .unwrap_or_else(|e| panic!("{}: {e}", path.display()));
        let cases = meta
            .metadata()
            .as_ref()
            .expect("fixture without __metadata__")
            .iter()
            .map(|(k, v)| {
                (
                    k.clone(),
                    serde_json::from_str(v)
                        .unwrap_or_else(|e| panic!("{family}/{k}: bad JSON {v}: {e}")),
                )
            })
            .collect();
        Fixture {
            bytes,
            cases,
            family: family.to_string(),
        }
    }

    fn view(&self) -> SafeTensors<'_> {
        SafeTensors::deserialize(&self.bytes).unwrap()
    }

    /// True when tensor `<case>.<role>` exists.
    pub fn has(&self, case: &str, role: &str) -> bool {
        self.view().tensor(&format!("{case}.{role}")).is_ok()
    }

    /// Tensor `<case>.<role>` (or `<case>` when `role` is empty) converted to `T` (F64, F32 and
    /// I64 are read).
    pub fn get<T: Float>(&self, case: &str, role: &str) -> Tensor<T> {
        let name = if role.is_empty() {
            case.to_string()
        } else {
            format!("{case}.{role}")
        };
        let st = self.view();
        let t = st
            .tensor(&name)
            .unwrap_or_else(|_| panic!("{}: no tensor {name}", self.family));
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
            Dtype::I64 => d
                .chunks_exact(8)
                .map(|c| i64::from_le_bytes(c.try_into().unwrap()) as f64)
                .collect(),
            other => panic!("{name}: unexpected dtype {other:?}"),
        };
        // f64 inputs are rounded to f32 by `T::from_f64`, as the fixture README specifies.
        Tensor::from_vec(vals.into_iter().map(T::from_f64).collect(), t.shape()).unwrap()
    }

    /// The expected output for precision `T`: `<role>` for f64, `<role>_f32` for f32.
    pub fn want<T: Float>(&self, case: &str, role: &str) -> Tensor<T> {
        if T::NAME == "f64" {
            self.get(case, role)
        } else {
            self.get(case, &format!("{role}_f32"))
        }
    }
}

/// `[a, b]` of a JSON array of two integers.
pub fn pair(v: &Value, key: &str) -> (usize, usize) {
    let a = v[key]
        .as_array()
        .unwrap_or_else(|| panic!("missing {key} in {v}"));
    (
        a[0].as_u64().unwrap() as usize,
        a[1].as_u64().unwrap() as usize,
    )
}

/// A symmetric padding `[h, h, w, w]` (top, bottom, left, right) from a JSON pair `[h, w]`.
pub fn padding(v: &Value, key: &str) -> [usize; 4] {
    let (h, w) = pair(v, key);
    [h, h, w, w]
}

/// The `Conv2dOptions` of a conv fixture case: `stride` and `dilation` pairs, `padding` as
/// `[top, bottom, left, right]`, `groups`.
pub fn conv2d_options(v: &Value) -> Conv2dOptions {
    let pad: Vec<usize> = v["padding"]
        .as_array()
        .unwrap_or_else(|| panic!("missing padding in {v}"))
        .iter()
        .map(|p| p.as_u64().unwrap() as usize)
        .collect();
    Conv2dOptions {
        stride: pair(v, "stride"),
        padding: pad
            .try_into()
            .unwrap_or_else(|_| panic!("padding needs 4 values in {v}")),
        dilation: pair(v, "dilation"),
        groups: v["groups"].as_u64().unwrap() as usize,
    }
}

/// Tolerances of fixture comparisons: (rtol, atol) for f64 and for f32.
pub fn tol<T: Float>() -> (f64, f64) {
    if T::NAME == "f64" {
        (1e-10, 1e-12)
    } else {
        (1e-5, 1e-5)
    }
}
