//! Reading and writing named f32 tensors in safetensors files (the CLI's tensor inputs and outputs).

use std::collections::BTreeMap;
use std::path::Path;

use fathom_tensor::{Error, Result, Tensor};
use safetensors::tensor::TensorView;
use safetensors::{Dtype, SafeTensors};

/// A safetensors file read once, whose tensors are then taken by name.
pub struct TensorFile {
    path: std::path::PathBuf,
    bytes: Vec<u8>,
}

impl TensorFile {
    /// Reads the file at `path` and checks that it is a safetensors file.
    pub fn open(path: &Path) -> Result<Self> {
        let bytes = std::fs::read(path).map_err(|e| {
            Error::invalid("tensors", format!("{}: cannot read: {e}", path.display()))
        })?;
        let f = TensorFile {
            path: path.to_path_buf(),
            bytes,
        };
        f.view()?;
        Ok(f)
    }

    fn view(&self) -> Result<SafeTensors<'_>> {
        SafeTensors::deserialize(&self.bytes).map_err(|e| {
            Error::invalid(
                "tensors",
                format!("{}: not a safetensors file: {e}", self.path.display()),
            )
        })
    }

    /// True when the file holds a tensor called `name`.
    pub fn has(&self, name: &str) -> bool {
        self.view().is_ok_and(|st| st.tensor(name).is_ok())
    }

    /// Tensor `name` (F32, F64, F16 or BF16) as f32; the error lists the names the file has.
    pub fn get(&self, name: &str) -> Result<Tensor<f32>> {
        let st = self.view()?;
        let view = st.tensor(name).map_err(|_| {
            let names: Vec<String> = st.names().into_iter().map(|s| s.to_string()).collect();
            Error::invalid(
                "tensors",
                format!(
                    "{}: no tensor named {name:?} (it has: {})",
                    self.path.display(),
                    names.join(", ")
                ),
            )
        })?;
        let values = fathom_nn::checkpoint::decode::<f32>(name, view.dtype(), view.data())
            .map_err(|e| Error::invalid("tensors", format!("{}: {e}", self.path.display())))?;
        Tensor::from_vec(values, view.shape())
    }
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
    fathom::tensor::fs::write_bytes_atomic("save", path, &out)
}
