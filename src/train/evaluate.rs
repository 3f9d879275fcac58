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
    /// The task's [`Task::val_loss`] averaged over the batches weighted by their sizes (fastai's
    /// `valid_loss`), when the task has one.
    pub loss: Option<f64>,
    /// The same metrics on the transparent objects alone (the scored pixels inside the batch's
    /// `object_mask`; TransCG's "masked" metrics), when the data has object masks.
    pub objects: Option<MetricSummary>,
}

impl Evaluation {
    /// The per-image-mean metrics (the protocol of every seed except the UAV paper).
    pub fn image_mean(&self) -> Result<&DepthMetrics> {
        self.summary
            .image_mean
            .as_ref()
            .ok_or_else(|| Error::invalid("evaluate", "no image had a valid ground-truth pixel"))
    }

    /// `(name, value)` of the per-image means (empty if there were no images), then those on
    /// the objects prefixed `masked_` (when there are objects), then `valid_loss` when the task
    /// has one.
    pub fn named(&self) -> Vec<(String, f64)> {
        let mut named = self
            .summary
            .image_mean
            .as_ref()
            .map(|m| m.named())
            .unwrap_or_default();
        if let Some(m) = self.objects.as_ref().and_then(|o| o.image_mean.as_ref()) {
            named.extend(
                m.named()
                    .into_iter()
                    .map(|(k, v)| (format!("masked_{k}"), v)),
            );
        }
        named.extend(self.loss.map(|l| ("valid_loss".to_string(), l)));
        named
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
    let mut all = evaluate_each(task, loader, std::slice::from_ref(opts), on_batch)?;
    Ok(all.remove(0))
}

/// [`evaluate`] under several option sets at once (one inference pass, one [`Evaluation`] per
/// entry of `opts`, in order) — e.g. UwDepth's depth ranges, `opts` with
/// [`EvalOptions::below`] 5 and 1 m beside the whole range.
pub fn evaluate_each(
    task: &dyn Task,
    loader: &Loader,
    opts: &[EvalOptions],
    on_batch: &mut dyn FnMut(&Batch, &Tensor<f32>) -> Result<()>,
) -> Result<Vec<Evaluation>> {
    task.module().set_training(false);
    let result = (|| {
        let mut accs: Vec<MetricAccumulator> = opts
            .iter()
            .map(|o| MetricAccumulator::new(o.clone()))
            .collect();
        // On the objects alone, once a batch has an object mask (all or none do).
        let mut object_accs: Option<Vec<MetricAccumulator>> = None;
        // Σ loss · batch size and Σ batch size; None once a batch has no loss.
        let mut loss: Option<(f64, usize)> = Some((0.0, 0));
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
            let scored = match no_grad(|| task.eval_mask(&batch)) {
                Some(m) => m?,
                None => batch.mask.clone(),
            };
            for acc in &mut accs {
                acc.add_batch(&pred, &batch.depth, Some(&scored))?;
            }
            if let Some(objects) = &batch.object_mask {
                let on_objects = scored.mul(objects)?;
                let object_accs = object_accs.get_or_insert_with(|| {
                    opts.iter()
                        .map(|o| MetricAccumulator::new(o.clone()))
                        .collect()
                });
                for acc in object_accs {
                    acc.add_batch(&pred, &batch.depth, Some(&on_objects))?;
                }
            }
            loss = match (loss, task.val_loss(&batch, &pred)) {
                (Some((sum, n)), Some(l)) => Some((sum + l? * batch.len() as f64, n + batch.len())),
                _ => None,
            };
            on_batch(&batch, &pred)?;
        }
        let loss = loss.and_then(|(sum, n)| (n > 0).then(|| sum / n as f64));
        Ok(accs
            .iter()
            .enumerate()
            .map(|(i, a)| Evaluation {
                summary: a.summary(),
                loss,
                objects: object_accs.as_ref().map(|o| o[i].summary()),
            })
            .collect())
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
        loss: None,
        objects: None,
    })
}

/// Mean and standard deviation of the valid training depth (metres).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct DepthStats {
    /// Mean valid depth: the constant-depth baseline predicts it.
    pub mean: f32,
    /// Standard deviation of the valid depth.
    pub std: f32,
}

/// [`DepthStats`] over the valid pixels of the first `max_batches` batches of epoch 0.
pub fn depth_stats(loader: &Loader, max_batches: usize) -> Result<DepthStats> {
    let (mut sum, mut sq, mut n) = (0.0f64, 0.0f64, 0usize);
    for batch in loader.epoch(0).take(max_batches) {
        let batch = batch?;
        for (&d, &m) in batch.depth.data().iter().zip(batch.mask.data()) {
            if m > 0.5 {
                sum += d as f64;
                sq += d as f64 * d as f64;
                n += 1;
            }
        }
    }
    if n == 0 {
        return Err(Error::invalid(
            "depth_stats",
            "the training data has no valid depth pixel",
        ));
    }
    let mean = sum / n as f64;
    let var = (sq / n as f64 - mean * mean).max(0.0);
    Ok(DepthStats {
        mean: mean as f32,
        std: var.sqrt() as f32,
    })
}
