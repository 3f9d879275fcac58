//! Training checkpoints: weights, optimizer state, module generators (dropout), the caller's RNG
//! and the position in training, in one safetensors file written atomically, so that a run killed
//! at any moment resumes from its last checkpoint and continues exactly as if uninterrupted.
//!
//! Layout: `model.<state_dict name>` (in the element type, so values are exact),
//! `optim.<slot>` (see [`Optimizer::state`]), `rng.<module name>` (48-byte generator states as U8);
//! `__metadata__` holds `epoch`, `step`, `rng` (hex of the caller's generator) and `format`.

use std::collections::BTreeMap;
use std::path::Path;

use fathom_tensor::{Error, Float, Result, Rng, Tensor};
use safetensors::tensor::TensorView;
use safetensors::{Dtype, SafeTensors};

use crate::module::{Entry, Module};
use crate::optim::Optimizer;
use fathom_tensor::fs::write_bytes_atomic;

/// Where a run is: epoch and step counters and the caller's random generator (data order,
/// augmentation).
#[derive(Clone, Debug)]
pub struct Progress {
    /// Completed epochs.
    pub epoch: u64,
    /// Completed optimizer steps.
    pub step: u64,
    /// The training loop's generator.
    pub rng: Rng,
}

fn dtype_of<T: Float>() -> Dtype {
    if T::NAME == "f64" {
        Dtype::F64
    } else {
        Dtype::F32
    }
}

fn hex(b: &[u8]) -> String {
    b.iter().map(|x| format!("{x:02x}")).collect()
}

fn unhex(s: &str) -> Option<[u8; 48]> {
    let mut out = [0u8; 48];
    if s.len() != 96 {
        return None;
    }
    for (i, o) in out.iter_mut().enumerate() {
        *o = u8::from_str_radix(&s[2 * i..2 * i + 2], 16).ok()?;
    }
    Some(out)
}

/// Writes a training checkpoint of `model`, `opt` and `progress` to `path` atomically.
pub fn save_training<T: Float>(
    path: &Path,
    model: &dyn Module<T>,
    opt: &dyn Optimizer<T>,
    progress: &Progress,
) -> Result<()> {
    let mut entries: Vec<(String, Dtype, Vec<usize>, Vec<u8>)> = vec![];
    model.visit("", &mut |name, e| match e {
        Entry::Param(p) => {
            let t = p.value();
            entries.push((
                format!("model.{name}"),
                dtype_of::<T>(),
                t.shape().to_vec(),
                t.to_le_bytes(),
            ));
        }
        Entry::Buffer(b) => {
            let t = b.value();
            entries.push((
                format!("model.{name}"),
                dtype_of::<T>(),
                t.shape().to_vec(),
                t.to_le_bytes(),
            ));
        }
        Entry::Counter(c) => entries.push((
            format!("model.{name}"),
            Dtype::I64,
            vec![],
            (c.get() as i64).to_le_bytes().to_vec(),
        )),
        Entry::Rng(r) => entries.push((
            format!("rng.{name}"),
            Dtype::U8,
            vec![48],
            r.state().to_vec(),
        )),
    });
    for (slot, t) in opt.state() {
        entries.push((
            format!("optim.{slot}"),
            dtype_of::<T>(),
            t.shape().to_vec(),
            t.to_le_bytes(),
        ));
    }
    let views: Vec<(String, TensorView<'_>)> = entries
        .iter()
        .map(|(k, d, s, b)| TensorView::new(*d, s.clone(), b).map(|v| (k.clone(), v)))
        .collect::<std::result::Result<_, _>>()
        .map_err(|e| Error::invalid("save_training", e.to_string()))?;
    let meta: std::collections::HashMap<String, String> = [
        ("format".to_string(), "fathom-train-state-1".to_string()),
        ("epoch".to_string(), progress.epoch.to_string()),
        ("step".to_string(), progress.step.to_string()),
        ("rng".to_string(), hex(&progress.rng.state())),
    ]
    .into_iter()
    .collect();
    let bytes = safetensors::serialize(views, Some(meta))
        .map_err(|e| Error::invalid("save_training", e.to_string()))?;
    write_bytes_atomic("save", path, &bytes)
}

/// Restores a training checkpoint into `model` and `opt` (which must have the saved architecture
/// and parameter groups) and returns the saved progress. Any missing or mis-shaped entry is an
/// error naming it and the file.
pub fn load_training<T: Float>(
    path: &Path,
    model: &dyn Module<T>,
    opt: &mut dyn Optimizer<T>,
) -> Result<Progress> {
    let src = path.display().to_string();
    let bytes = std::fs::read(path)
        .map_err(|e| Error::invalid("load_training", format!("cannot read {src}: {e}")))?;
    let (_, meta) = SafeTensors::read_metadata(&bytes)
        .map_err(|e| Error::invalid("load_training", format!("{src}: {e}")))?;
    let st = SafeTensors::deserialize(&bytes)
        .map_err(|e| Error::invalid("load_training", format!("{src}: {e}")))?;
    let meta: BTreeMap<String, String> = meta
        .metadata()
        .clone()
        .unwrap_or_default()
        .into_iter()
        .collect();
    if meta.get("format").map(String::as_str) != Some("fathom-train-state-1") {
        return Err(Error::invalid(
            "load_training",
            format!("{src} is not a fathom training checkpoint"),
        ));
    }
    let num = |k: &str| {
        meta.get(k)
            .and_then(|v| v.parse::<u64>().ok())
            .ok_or_else(|| Error::invalid("load_training", format!("{src}: bad {k}")))
    };
    let rng = meta
        .get("rng")
        .and_then(|s| unhex(s))
        .ok_or_else(|| Error::invalid("load_training", format!("{src}: bad rng")))?;
    let read = |key: &str, shape: &[usize]| -> Result<Tensor<T>> {
        let t = st
            .tensor(key)
            .map_err(|_| Error::invalid("load_training", format!("{src} has no {key}")))?;
        if t.dtype() != dtype_of::<T>() || t.shape() != shape {
            return Err(Error::invalid(
                "load_training",
                format!(
                    "{src}: {key} is {:?} {:?}, expected {} {shape:?}",
                    t.dtype(),
                    t.shape(),
                    T::NAME
                ),
            ));
        }
        Tensor::from_le_bytes(t.data(), shape)
    };
    let mut failure: Option<Error> = None;
    model.visit("", &mut |name, e| {
        if failure.is_some() {
            return;
        }
        let key = format!("model.{name}");
        let r = match e {
            Entry::Param(p) => read(&key, &p.shape()).and_then(|t| p.set(t)),
            Entry::Buffer(b) => read(&key, b.value().shape()).and_then(|t| b.set(t)),
            Entry::Counter(c) => st
                .tensor(&key)
                .map_err(|_| Error::invalid("load_training", format!("{src} has no {key}")))
                .and_then(|t| crate::checkpoint::counter_value("load_training", &src, &key, &t))
                .map(|v| c.set(v)),
            Entry::Rng(r) => {
                let rkey = format!("rng.{name}");
                match st.tensor(&rkey) {
                    Err(_) => Err(Error::invalid(
                        "load_training",
                        format!("{src} has no generator state {rkey}"),
                    )),
                    Ok(t) if t.dtype() != Dtype::U8 || t.shape() != [48] => Err(Error::invalid(
                        "load_training",
                        format!(
                            "{src}: {rkey} is {:?} {:?}, expected U8 [48]",
                            t.dtype(),
                            t.shape()
                        ),
                    )),
                    Ok(t) => {
                        let s = <[u8; 48]>::try_from(t.data()).expect("48 bytes checked");
                        r.restore(&s);
                        Ok(())
                    }
                }
            }
        };
        if let Err(e) = r {
            failure = Some(e);
        }
    });
    if let Some(e) = failure {
        return Err(e);
    }
    let mut state = vec![];
    for name in st.names() {
        if let Some(slot) = name.strip_prefix("optim.") {
            let t = st.tensor(name).expect("listed");
            state.push((slot.to_string(), read(name, t.shape())?));
        }
    }
    opt.load_state(&state)?;
    Ok(Progress {
        epoch: num("epoch")?,
        step: num("step")?,
        rng: Rng::from_state(&rng),
    })
}
