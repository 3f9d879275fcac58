//! Weights as safetensors with PyTorch `state_dict` names, written atomically; strict and
//! non-strict loading with a report of missing, unexpected and mis-shaped keys.
//!
//! A `state_dict` exported from PyTorch (`safetensors.torch.save_file(model.state_dict(), …)`)
//! loads by name into the fathom module of the same architecture. Floats are stored as f32, f16
//! or bf16 and read from any of F64/F32/F16/BF16; counters are int64 scalars as in PyTorch.

use std::collections::{BTreeMap, BTreeSet};
use std::fmt;
use std::path::Path;

use fathom_tensor::fs::write_bytes_atomic;
use fathom_tensor::{Error, Float, Result, Tensor};
use half::{bf16, f16};
use safetensors::tensor::TensorView;
use safetensors::{Dtype, SafeTensors};

use crate::module::{Entry, Module};

/// Floating-point storage format on disk.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum DiskDtype {
    /// IEEE single precision.
    F32,
    /// IEEE half precision.
    F16,
    /// bfloat16.
    BF16,
}

/// What a load found: keys the module has but the file lacks, keys the file has but the module
/// lacks, and keys whose shapes differ.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct LoadReport {
    /// In the module, not in the file.
    pub missing: Vec<String>,
    /// In the file, not in the module.
    pub unexpected: Vec<String>,
    /// `(key, module shape, file shape)`.
    pub mismatched: Vec<(String, Vec<usize>, Vec<usize>)>,
    /// BatchNorm `num_batches_tracked` counters the file lacks: they keep their value (0 in a
    /// fresh model), as PyTorch's `load_state_dict` does for a plain state dict, even strictly.
    pub counters_kept: Vec<String>,
    /// Keys loaded.
    pub loaded: usize,
}

impl LoadReport {
    /// True when every key matched.
    pub fn is_clean(&self) -> bool {
        self.missing.is_empty() && self.unexpected.is_empty() && self.mismatched.is_empty()
    }
}

impl fmt::Display for LoadReport {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{} keys loaded", self.loaded)?;
        if !self.counters_kept.is_empty() {
            write!(
                f,
                "; counters not in the file, kept at their value: {}",
                self.counters_kept.join(", ")
            )?;
        }
        if !self.missing.is_empty() {
            write!(f, "; missing keys: {}", self.missing.join(", "))?;
        }
        if !self.unexpected.is_empty() {
            write!(f, "; unexpected keys: {}", self.unexpected.join(", "))?;
        }
        for (k, a, b) in &self.mismatched {
            write!(f, "; shape mismatch for {k}: module {a:?}, file {b:?}")?;
        }
        Ok(())
    }
}

/// Encoded entries of a module: name → (dtype, shape, bytes).
fn encode<T: Float>(
    m: &dyn Module<T>,
    dtype: DiskDtype,
) -> BTreeMap<String, (Dtype, Vec<usize>, Vec<u8>)> {
    let mut out = BTreeMap::new();
    let float = |t: &Tensor<T>| -> (Dtype, Vec<u8>) {
        match dtype {
            DiskDtype::F32 => (
                Dtype::F32,
                t.data()
                    .iter()
                    .flat_map(|v| v.to_f32().to_le_bytes())
                    .collect(),
            ),
            DiskDtype::F16 => (
                Dtype::F16,
                t.to_f16().iter().flat_map(|v| v.to_le_bytes()).collect(),
            ),
            DiskDtype::BF16 => (
                Dtype::BF16,
                t.to_bf16().iter().flat_map(|v| v.to_le_bytes()).collect(),
            ),
        }
    };
    m.visit("", &mut |name, e| {
        let entry = match e {
            Entry::Rng(_) => return,
            Entry::Param(p) => {
                let t = p.value();
                let (d, b) = float(&t);
                (d, t.shape().to_vec(), b)
            }
            Entry::Buffer(b) => {
                let t = b.value();
                let (d, bytes) = float(&t);
                (d, t.shape().to_vec(), bytes)
            }
            Entry::Counter(c) => (Dtype::I64, vec![], (c.get() as i64).to_le_bytes().to_vec()),
        };
        out.insert(name.to_string(), entry);
    });
    out
}

/// Serialises the module's state to safetensors bytes, with optional string metadata.
pub fn to_bytes<T: Float>(
    m: &dyn Module<T>,
    dtype: DiskDtype,
    metadata: Option<BTreeMap<String, String>>,
) -> Result<Vec<u8>> {
    let enc = encode(m, dtype);
    let views: Vec<(String, TensorView<'_>)> = enc
        .iter()
        .map(|(k, (d, s, b))| TensorView::new(*d, s.clone(), b).map(|v| (k.clone(), v)))
        .collect::<std::result::Result<_, _>>()
        .map_err(|e| Error::invalid("save", format!("cannot encode tensor: {e}")))?;
    safetensors::serialize(views, metadata.map(|m| m.into_iter().collect()))
        .map_err(|e| Error::invalid("save", e.to_string()))
}

/// Saves the module's `state_dict` to `path` (atomically).
pub fn save<T: Float>(m: &dyn Module<T>, path: &Path, dtype: DiskDtype) -> Result<()> {
    write_bytes_atomic("save", path, &to_bytes(m, dtype, None)?)
}

/// Decodes little-endian safetensors data of a float dtype (F64, F32, F16, BF16) into `T`;
/// any other dtype is an error naming tensor `name`.
pub fn decode<T: Float>(name: &str, d: Dtype, bytes: &[u8]) -> Result<Vec<T>> {
    Ok(match d {
        Dtype::F64 => bytes
            .chunks_exact(8)
            .map(|c| T::from_f64(f64::from_le_bytes(c.try_into().unwrap())))
            .collect(),
        Dtype::F32 => bytes
            .chunks_exact(4)
            .map(|c| T::from_f32(f32::from_le_bytes(c.try_into().unwrap())))
            .collect(),
        Dtype::F16 => bytes
            .chunks_exact(2)
            .map(|c| T::from_f32(f16::from_le_bytes([c[0], c[1]]).to_f32()))
            .collect(),
        Dtype::BF16 => bytes
            .chunks_exact(2)
            .map(|c| T::from_f32(bf16::from_le_bytes([c[0], c[1]]).to_f32()))
            .collect(),
        other => {
            return Err(Error::invalid(
                "load",
                format!("tensor {name} has dtype {other:?}, expected a float type"),
            ))
        }
    })
}

/// Loads safetensors `bytes` (named `source` in messages) into `m` by name. With `strict`, any
/// missing, unexpected or mis-shaped key fails the load before anything is changed, with a message
/// listing them all; without, the matching keys load and the report lists the rest. A BatchNorm's
/// `num_batches_tracked` absent from the file is no error, strict or not (PyTorch's rule for a
/// plain state dict): the counter keeps its value and the report lists it.
pub fn load_bytes<T: Float>(
    m: &dyn Module<T>,
    bytes: &[u8],
    source: &str,
    strict: bool,
) -> Result<LoadReport> {
    let st = SafeTensors::deserialize(bytes).map_err(|e| {
        Error::invalid(
            "load",
            format!("{source} is not a readable safetensors file: {e}"),
        )
    })?;
    let file_keys: BTreeSet<String> = st.names().into_iter().map(String::from).collect();
    let mut report = LoadReport::default();
    let mut module_keys = BTreeSet::new();
    m.visit("", &mut |name, e| {
        if matches!(e, Entry::Rng(_)) {
            return;
        }
        module_keys.insert(name.to_string());
        let want = match &e {
            Entry::Rng(_) => unreachable!("skipped above"),
            Entry::Param(p) => p.shape(),
            Entry::Buffer(b) => b.value().shape().to_vec(),
            Entry::Counter(_) => vec![],
        };
        match st.tensor(name) {
            Err(_) if matches!(e, Entry::Counter(_)) && name.ends_with("num_batches_tracked") => {
                report.counters_kept.push(name.to_string())
            }
            Err(_) => report.missing.push(name.to_string()),
            Ok(t)
                if t.shape() != want.as_slice()
                    && !(matches!(e, Entry::Counter(_))
                        && t.shape().iter().product::<usize>() == 1) =>
            {
                report
                    .mismatched
                    .push((name.to_string(), want, t.shape().to_vec()))
            }
            Ok(_) => {}
        }
    });
    report.unexpected = file_keys.difference(&module_keys).cloned().collect();
    if strict && !report.is_clean() {
        return Err(Error::invalid(
            "load",
            format!("{source} does not match the model (strict): {report}"),
        ));
    }
    let bad: BTreeSet<String> = report
        .missing
        .iter()
        .chain(&report.counters_kept)
        .cloned()
        .chain(report.mismatched.iter().map(|m| m.0.clone()))
        .collect();
    let mut failure = None;
    m.visit("", &mut |name, e| {
        if bad.contains(name) || failure.is_some() || matches!(e, Entry::Rng(_)) {
            return;
        }
        let t = st.tensor(name).expect("checked above");
        let r = match e {
            Entry::Rng(_) => unreachable!("skipped above"),
            Entry::Counter(c) => counter_value("load", source, name, &t).map(|v| c.set(v)),
            Entry::Param(p) => decode(name, t.dtype(), t.data())
                .and_then(|v| p.set(Tensor::from_vec(v, t.shape())?)),
            Entry::Buffer(b) => decode(name, t.dtype(), t.data())
                .and_then(|v| b.set(Tensor::from_vec(v, t.shape())?)),
        };
        match r {
            Ok(()) => report.loaded += 1,
            Err(e) => failure = Some(e),
        }
    });
    match failure {
        Some(e) => Err(e),
        None => Ok(report),
    }
}

/// The value of counter `name` stored as `t`: an I64 with one element (shape `[]` as written, or
/// `[1]`); negative values read as 0. Anything else is an error naming `source` and `name`.
pub(crate) fn counter_value(
    op: &'static str,
    source: &str,
    name: &str,
    t: &TensorView<'_>,
) -> Result<u64> {
    if t.dtype() != Dtype::I64 || t.shape().iter().product::<usize>() != 1 || t.data().len() != 8 {
        return Err(Error::invalid(
            op,
            format!(
                "{source}: counter {name} is {:?} {:?}, expected one I64",
                t.dtype(),
                t.shape()
            ),
        ));
    }
    let v = i64::from_le_bytes(t.data().try_into().expect("8 bytes checked"));
    Ok(v.max(0) as u64)
}

/// Loads the safetensors file at `path` into `m` (see [`load_bytes`]).
pub fn load<T: Float>(m: &dyn Module<T>, path: &Path, strict: bool) -> Result<LoadReport> {
    let bytes = std::fs::read(path)
        .map_err(|e| Error::invalid("load", format!("cannot read {}: {e}", path.display())))?;
    load_bytes(m, &bytes, &path.display().to_string(), strict)
}
