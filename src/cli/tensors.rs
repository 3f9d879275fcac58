//! Reading and writing named f32 tensors in safetensors files (the CLI's tensor inputs and outputs).

use std::collections::BTreeMap;
use std::path::Path;

use fathom_tensor::{Error, Result, Tensor};
use safetensors::tensor::TensorView;
use safetensors::{Dtype, SafeTensors};

/// Reads tensor `name` (F32, F64, F16 or BF16) from a safetensors file as f32.
pub fn read_tensor(path: &Path, name: &str) -> Result<Tensor<f32>> {
    let bytes = std::fs::read(path)
        .map_err(|e| Error::invalid("tensors", format!("{}: cannot read: {e}", path.display())))?;
    let st = SafeTensors::deserialize(&bytes).map_err(|e| {
        Error::invalid(
            "tensors",
            format!("{}: not a safetensors file: {e}", path.display()),
        )
    })?;
    let view = st.tensor(name).map_err(|_| {
        let names: Vec<String> = st.names().into_iter().map(|s| s.to_string()).collect();
        Error::invalid(
            "tensors",
            format!(
                "{}: no tensor named {name:?} (it has: {})",
                path.display(),
                names.join(", ")
            ),
        )
    })?;
    let values = fathom_nn::checkpoint::decode::<f32>(name, view.dtype(), view.data())
        .map_err(|e| Error::invalid("tensors", format!("{}: {e}", path.display())))?;
    Tensor::from_vec(values, view.shape())
}

/// True when the file holds a tensor called `name`.
pub fn has_tensor(path: &Path, name: &str) -> bool {
    std::fs::read(path)
        .ok()
        .and_then(|b| {
            SafeTensors::deserialize(&b)
                .ok()
                .map(|st| st.tensor(name).is_ok())
        })
        .unwrap_or(false)
}

/// Writes f32 tensors under their names, atomically.
pub fn write_tensors(path: &Path, tensors: &[(&str, &Tensor<f32>)]) -> Result<()> {
    let bytes: Vec<Vec<u8>> = tensors.iter().map(|(_, t)| t.to_le_bytes()).collect();
    let mut views = BTreeMap::new();
    for ((name, t), b) in tensors.iter().zip(&bytes) {
        let v = TensorView::new(Dtype::F32, t.shape().to_vec(), b)
            .map_err(|e| Error::invalid("tensors", format!("{name}: {e}")))?;
        views.insert(name.to_string(), v);
    }
    let out = safetensors::serialize(&views, None)
        .map_err(|e| Error::invalid("tensors", format!("{}: {e}", path.display())))?;
    fathom_nn::checkpoint::write_atomic(path, &out)
}
