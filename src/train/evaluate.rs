//! Validation and test: a task's predictions against ground truth over a loader, with the
//! protocol's metrics, and the constant-depth baseline every result is compared with.

use fathom_autograd::no_grad;
use fathom_data::{Batch, Loader};
use fathom_nn::metrics::{DepthMetrics, EvalOptions, MetricAccumulator, MetricSummary};
use fathom_tensor::{Error, Result, Tensor};

use super::task::Task;

/// Metrics over a data set.
#[derive(Clone, Debug)]
pub struct Evaluation {
    /// Both averages, image count and skipped images.
    pub summary: MetricSummary,
}

impl Evaluation {
    /// The per-image-mean metrics (the protocol of every seed except the UAV paper).
    pub fn image_mean(&self) -> Result<&DepthMetrics> {
        self.summary
            .image_mean
            .as_ref()
            .ok_or_else(|| Error::invalid("evaluate", "no image had a valid ground-truth pixel"))
    }

    /// `(name, value)` of the per-image means, empty if there were no images.
    pub fn named(&self) -> Vec<(String, f64)> {
        self.summary
            .image_mean
            .as_ref()
            .map(|m| m.named())
            .unwrap_or_default()
    }
}

/// Evaluates `task` over one pass of `loader` (epoch 0, in order), calling `on_batch` with each
/// batch and its prediction (for panels). The module is put in evaluation mode and restored to
/// training mode afterwards.
pub fn evaluate(
    task: &dyn Task,
    loader: &Loader,
    opts: &EvalOptions,
    on_batch: &mut dyn FnMut(&Batch, &Tensor<f32>) -> Result<()>,
) -> Result<Evaluation> {
    task.module().set_training(false);
    let result = (|| {
        let mut acc = MetricAccumulator::new(opts.clone());
        for batch in loader.epoch(0) {
            let batch = batch?;
            let pred = no_grad(|| task.predict(&batch))?;
            if pred.shape() != batch.depth.shape() {
                return Err(Error::invalid(
                    "evaluate",
                    format!(
                        "{} predicted {:?} for ground truth {:?}",
                        task.name(),
                        pred.shape(),
                        batch.depth.shape()
                    ),
                ));
            }
            acc.add_batch(&pred, &batch.depth, Some(&batch.mask))?;
            on_batch(&batch, &pred)?;
        }
        Ok(Evaluation {
            summary: acc.summary(),
        })
    })();
    task.module().set_training(true);
    result
}

/// The metrics of predicting `depth` metres everywhere.
pub fn constant_baseline(depth: f32, loader: &Loader, opts: &EvalOptions) -> Result<Evaluation> {
    let mut acc = MetricAccumulator::new(opts.clone());
    for batch in loader.epoch(0) {
        let batch = batch?;
        let pred = Tensor::full(batch.depth.shape(), depth);
        acc.add_batch(&pred, &batch.depth, Some(&batch.mask))?;
    }
    Ok(Evaluation {
        summary: acc.summary(),
    })
}

/// Mean valid ground-truth depth over up to `max_batches` batches of `loader` (the constant a
/// baseline predicts, estimated on training data).
pub fn mean_depth(loader: &Loader, max_batches: usize) -> Result<f32> {
    let (mut sum, mut n) = (0.0f64, 0usize);
    for batch in loader.epoch(0).take(max_batches) {
        let batch = batch?;
        for (&d, &m) in batch.depth.data().iter().zip(batch.mask.data()) {
            if m > 0.5 {
                sum += d as f64;
                n += 1;
            }
        }
    }
    if n == 0 {
        return Err(Error::invalid(
            "mean_depth",
            "the training data has no valid depth pixel",
        ));
    }
    Ok((sum / n as f64) as f32)
}
