//! Samples stacked into batches (`N×C×H×W`).

use fathom_tensor::{Error, Result, Tensor};

use crate::sample::{Intrinsics, Sample, SceneMeta};

/// A batch of samples of one size, stacked along a new leading axis.
#[derive(Clone, Debug)]
pub struct Batch {
    /// Dataset indices of the samples, in batch order.
    pub indices: Vec<usize>,
    /// Sample names, in batch order.
    pub names: Vec<String>,
    /// `N×3×H×W` RGB in `[0, 1]` (or normalised, if the transform normalised it).
    pub rgb: Tensor<f32>,
    /// `N×1×H×W` depth in metres.
    pub depth: Tensor<f32>,
    /// `N×1×H×W` validity mask.
    pub mask: Tensor<f32>,
    /// `N×1×H×W` sparse depth, when every sample has one.
    pub sparse: Option<Tensor<f32>>,
    /// `N×1×H×W` raw sensor depth, when every sample has one.
    pub raw_depth: Option<Tensor<f32>>,
    /// `N×1×H×W` transparent-object mask, when every sample has one.
    pub object_mask: Option<Tensor<f32>>,
    /// Each sample's intrinsics.
    pub intrinsics: Vec<Option<Intrinsics>>,
    /// Each sample's scene facts ([`Sample::scene`]).
    pub scene: Vec<Option<SceneMeta>>,
}

impl Batch {
    /// Number of samples.
    pub fn len(&self) -> usize {
        self.names.len()
    }

    /// True for an empty batch.
    pub fn is_empty(&self) -> bool {
        self.names.is_empty()
    }

    /// A batch of `N` maps that come from no dataset (a user's input, a test): indices `0..N`,
    /// names `input0`, `input1`, …, no sparse or raw depth, object mask or intrinsics. `rgb` is
    /// `N×C×H×W` (C = 3 for RGB), `depth` and `mask` `N×1×H×W`; the error names a map whose batch size or size
    /// differs from the RGB's.
    pub fn from_maps(rgb: Tensor<f32>, depth: Tensor<f32>, mask: Tensor<f32>) -> Result<Batch> {
        let s = rgb.shape().to_vec();
        if s.len() != 4 {
            return Err(Error::invalid(
                "Batch::from_maps",
                format!("rgb must be N×C×H×W, got {s:?}"),
            ));
        }
        let want = [s[0], 1, s[2], s[3]];
        for (name, t) in [("depth", &depth), ("mask", &mask)] {
            if t.shape() != want {
                return Err(Error::invalid(
                    "Batch::from_maps",
                    format!(
                        "{name} must be {want:?} to go with rgb {s:?}, got {:?}",
                        t.shape()
                    ),
                ));
            }
        }
        let n = s[0];
        Ok(Batch {
            indices: (0..n).collect(),
            names: (0..n).map(|i| format!("input{i}")).collect(),
            rgb,
            depth,
            mask,
            sparse: None,
            raw_depth: None,
            object_mask: None,
            intrinsics: vec![None; n],
            scene: vec![None; n],
        })
    }

    /// Stacks samples (with their dataset indices). All must have the same height and width; the
    /// error names the first sample that differs. An optional map is kept only if every sample has
    /// it.
    pub fn stack(samples: Vec<(usize, Sample)>) -> Result<Batch> {
        let Some((_, first)) = samples.first() else {
            return Err(Error::invalid("Batch::stack", "no samples to stack"));
        };
        let hw = first.hw();
        for (_, s) in &samples {
            s.validate()?;
            if s.hw() != hw {
                return Err(Error::invalid(
                    "Batch::stack",
                    format!(
                        "sample {} is {}×{} but {} is {}×{}; resize or crop to one size before batching",
                        s.name,
                        s.hw().0,
                        s.hw().1,
                        first.name,
                        hw.0,
                        hw.1
                    ),
                ));
            }
        }
        let stack = |get: &dyn Fn(&Sample) -> Option<&Tensor<f32>>| -> Result<Option<Tensor<f32>>> {
            let maps: Option<Vec<&Tensor<f32>>> = samples.iter().map(|(_, s)| get(s)).collect();
            maps.map(|m| Tensor::stack(&m, 0)).transpose()
        };
        let required = |t: Result<Option<Tensor<f32>>>| {
            t.and_then(|o| o.ok_or_else(|| Error::invalid("Batch::stack", "missing map")))
        };
        Ok(Batch {
            rgb: required(stack(&|s| Some(&s.rgb)))?,
            depth: required(stack(&|s| Some(&s.depth)))?,
            mask: required(stack(&|s| Some(&s.mask)))?,
            sparse: stack(&|s| s.sparse.as_ref())?,
            raw_depth: stack(&|s| s.raw_depth.as_ref())?,
            object_mask: stack(&|s| s.object_mask.as_ref())?,
            intrinsics: samples.iter().map(|(_, s)| s.intrinsics).collect(),
            scene: samples.iter().map(|(_, s)| s.scene).collect(),
            indices: samples.iter().map(|(i, _)| *i).collect(),
            names: samples.into_iter().map(|(_, s)| s.name).collect(),
        })
    }
}
