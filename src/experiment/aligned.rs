//! Any task scored as MiDaS is (`model.align`, `fathom eval --align`): its prediction in metres
//! turned into disparity `1/d`, aligned per image to the ground truth's disparity by the
//! least-squares scale and shift over the valid pixels, floored at `1/cap` and inverted back
//! (`fathom_nn::metrics::align_disparity_to_depth`; docs/models/midas_small.md, "Evaluation").
//! Everything else is the wrapped task's ([`PostProcessed`]).

use fathom_data::Batch;
use fathom_nn::metrics::align_disparity_to_depth;
use fathom_tensor::{Result, Tensor};

use super::post_processed::{PostProcess, PostProcessed};
use crate::train::Task;

/// The scale-and-shift alignment in disparity, capped at `depth_cap` metres.
pub struct Align {
    /// The largest depth an aligned prediction may take, metres.
    pub depth_cap: f64,
}

impl PostProcess for Align {
    /// The prediction aligned in disparity (a non-positive depth becomes disparity 0).
    fn apply(&self, batch: &Batch, depth: Tensor<f32>) -> Result<Tensor<f32>> {
        let disparity = depth.map(|d| if d > 0.0 { 1.0 / d } else { 0.0 });
        align_disparity_to_depth(&disparity, &batch.depth, Some(&batch.mask), self.depth_cap)
    }
}

/// `inner` with its predictions aligned and capped at `depth_cap` metres.
pub fn aligned(inner: Box<dyn Task>, depth_cap: f64) -> PostProcessed<Align> {
    PostProcessed::new(inner, Align { depth_cap })
}
