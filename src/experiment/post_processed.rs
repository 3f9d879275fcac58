//! A task whose predictions pass through a post-process before they are scored or written
//! (`model.align`: [`super::aligned::Align`]; `model.refine`: [`super::refined::Refine`]).
//! Training, the module and everything else are the wrapped task's.

use fathom_data::Batch;
use fathom_nn::metrics::EvalOptions;
use fathom_nn::Module;
use fathom_tensor::{Error, Result, Tensor};

use crate::train::{DepthStats, LossOutput, StepOutcome, Task};

/// What happens to a wrapped task's prediction of `batch` before it is scored.
pub trait PostProcess {
    /// The post-processed prediction.
    fn apply(&self, batch: &Batch, prediction: Tensor<f32>) -> Result<Tensor<f32>>;
}

/// `inner` with its predictions post-processed by `post`.
pub struct PostProcessed<P: PostProcess> {
    inner: Box<dyn Task>,
    post: P,
}

impl<P: PostProcess> PostProcessed<P> {
    /// `inner` with its predictions through `post`.
    pub fn new(inner: Box<dyn Task>, post: P) -> Self {
        PostProcessed { inner, post }
    }
}

impl<P: PostProcess> Task for PostProcessed<P> {
    fn name(&self) -> String {
        self.inner.name()
    }
    fn module(&self) -> &dyn Module<f32> {
        self.inner.module()
    }
    fn loss(&mut self, batch: &Batch) -> Result<LossOutput> {
        self.inner.loss(batch)
    }
    /// The wrapped prediction, post-processed.
    fn predict(&self, batch: &Batch) -> Result<Tensor<f32>> {
        self.post.apply(batch, self.inner.predict(batch)?)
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
    /// The wrapped task's criterion on its own prediction, not on the post-processed one the
    /// metrics see.
    fn val_loss(&self, batch: &Batch, pred: &Tensor<f32>) -> Option<Result<f64>> {
        // Only a task with a criterion pays for the second, unprocessed prediction.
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
