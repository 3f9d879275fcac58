//! Samples stacked into batches (`N×C×H×W`).

use fathom_tensor::{Error, Result, Tensor};

use crate::sample::{Intrinsics, Sample};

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
            indices: samples.iter().map(|(i, _)| *i).collect(),
            names: samples.into_iter().map(|(_, s)| s.name).collect(),
        })
    }
}
