//! Any task scored as MiDaS is (`model.align`, `fathom eval --align`): its prediction in metres
//! turned into disparity `1/d`, aligned per image to the ground truth's disparity by the
//! least-squares scale and shift over the valid pixels, floored at `1/cap` and inverted back
//! (`fathom_nn::metrics::align_disparity_to_depth`; docs/models/midas_small.md, "Evaluation").
//! Everything else is the wrapped task's.

use fathom_data::Batch;
use fathom_nn::metrics::{align_disparity_to_depth, EvalOptions};
use fathom_nn::Module;
use fathom_tensor::{Error, Result, Tensor};

use crate::train::{DepthStats, LossOutput, StepOutcome, Task};

/// A metric task whose predictions are scored after scale-and-shift alignment.
pub struct Aligned {
    inner: Box<dyn Task>,
    depth_cap: f64,
}

impl Aligned {
    /// `inner` with its predictions aligned and capped at `depth_cap` metres.
    pub fn new(inner: Box<dyn Task>, depth_cap: f64) -> Self {
        Aligned { inner, depth_cap }
    }
}

impl Task for Aligned {
    fn name(&self) -> String {
        self.inner.name()
    }
    fn module(&self) -> &dyn Module<f32> {
        self.inner.module()
    }
    fn loss(&mut self, batch: &Batch) -> Result<LossOutput> {
        self.inner.loss(batch)
    }
    /// The wrapped prediction aligned in disparity (a non-positive depth becomes disparity 0).
    fn predict(&self, batch: &Batch) -> Result<Tensor<f32>> {
        let depth = self.inner.predict(batch)?;
        let disparity = depth.map(|d| if d > 0.0 { 1.0 / d } else { 0.0 });
        align_disparity_to_depth(&disparity, &batch.depth, Some(&batch.mask), self.depth_cap)
    }
    fn eval_options(&self) -> EvalOptions {
        self.inner.eval_options()
    }
    fn eval_mask(&self, batch: &Batch) -> Option<Result<Tensor<f32>>> {
        self.inner.eval_mask(batch)
    }
    fn init_output(&mut self, depth: DepthStats) -> Result<()> {
        self.inner.init_output(depth)
    }
    fn layer_group(&self, name: &str) -> Option<usize> {
        self.inner.layer_group(name)
    }
    /// The wrapped task's criterion on its own (unaligned) prediction, not on the aligned one
    /// the metrics see.
    fn val_loss(&self, batch: &Batch, pred: &Tensor<f32>) -> Option<Result<f64>> {
        // Only a task with a criterion pays for the second, unaligned prediction.
        let _has_criterion = self.inner.val_loss(batch, pred)?;
        Some(self.inner.predict(batch).and_then(|raw| {
            self.inner.val_loss(batch, &raw).unwrap_or_else(|| {
                Err(Error::invalid(
                    "val_loss",
                    format!("{} stopped reporting a validation loss", self.inner.name()),
                ))
            })
        }))
    }
    fn training_state(&self) -> Vec<(String, Tensor<f32>)> {
        self.inner.training_state()
    }
    fn load_training_state(&mut self, state: &[(String, Tensor<f32>)]) -> Result<()> {
        self.inner.load_training_state(state)
    }
    fn custom_step(
        &mut self,
        batch: &Batch,
        step: u64,
        lr_scale: f64,
    ) -> Option<Result<StepOutcome>> {
        self.inner.custom_step(batch, step, lr_scale)
    }
}
