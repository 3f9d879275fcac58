//! fastai's Dynamic U-Net of seed 001 (docs/models/unet.md) as a task: `unet-resnet34` and
//! `unet-resnet50`, built as the thesis's `unet_learner` call builds them (`blur=True`,
//! `norm_type=NormType.Weight`, `self_attention=True`, `y_range`), fed the RGB image normalised
//! with the ImageNet statistics (the thesis's `normalize(imagenet_stats)`), trained with the
//! scale-invariant loss on the valid depth pixels.
//!
//! Choices of ours where the thesis is silent, each in a doc comment below: one output channel,
//! `y_range = (0, D)`, Eigen's λ = 0.5.

use fathom_autograd::Var;
use fathom_data::augment::imagenet_normalize;
use fathom_data::Batch;
use fathom_models::resnet::ResNetDepth;
use fathom_models::unet::{DynamicUnet, UnetNorm, UnetOptions};
use fathom_nn::loss::depth::silog_eigen;
use fathom_nn::metrics::EvalOptions;
use fathom_nn::{Forward, Module};
use fathom_tensor::{Result, Rng, Tensor};

use super::data::DataInfo;
use crate::train::{LossOutput, Task};

/// λ of the training loss `mean d² − λ(mean d)²`, `d = ln ŷ − ln y` **[ours]**: the thesis names
/// Eigen's scale-invariant error without its λ; λ = 0.5 is Eigen's training value (λ = 1 would
/// leave the global scale, and so RMSE, unlearnt).
pub const SILOG_LAMBDA: f64 = 0.5;

/// The thesis's learner options for a `max_depth`-metre range: blur, weight norm, self-attention,
/// `y_range = (0, max_depth)` **[ours: the thesis does not give its y_range, and its later runs
/// drop the sigmoid (its Figs. 5.1–5.5, "without sigmoid layer"); the scale-invariant loss needs a
/// positive output, which the range keeps]**, one output channel **[ours: depth has one; the
/// thesis's parameter count matches fastai's with three]**.
pub fn thesis_options(max_depth: f32) -> UnetOptions {
    UnetOptions {
        n_out: 1,
        blur: true,
        self_attention: true,
        y_range: Some((0.0, max_depth)),
        norm: UnetNorm::Weight,
        ..UnetOptions::default()
    }
}

/// A Dynamic U-Net trained and evaluated as seed 001 does.
pub struct UnetTask {
    net: DynamicUnet,
    eval: EvalOptions,
}

impl UnetTask {
    /// A randomly initialised U-Net on `depth`, built for `h × w` inputs; `max_depth` is the
    /// top of the output range (0 = the data's maximum depth).
    pub fn new(
        depth: ResNetDepth,
        (h, w): (usize, usize),
        max_depth: f64,
        rng: &mut Rng,
        info: &DataInfo,
    ) -> Result<Self> {
        let d = info.model_max_depth(max_depth)?;
        Ok(UnetTask {
            net: DynamicUnet::new(depth, (h, w), thesis_options(d as f32), rng)?,
            eval: info.eval.clone(),
        })
    }

    fn forward(&self, batch: &Batch) -> Result<Var<f32>> {
        self.net
            .forward(&Var::constant(imagenet_normalize(&batch.rgb)?))
    }
}

impl Task for UnetTask {
    fn name(&self) -> String {
        format!("unet-{}", self.net.depth().name())
    }
    fn module(&self) -> &dyn Module<f32> {
        &self.net
    }
    fn loss(&mut self, batch: &Batch) -> Result<LossOutput> {
        let pred = self.forward(batch)?;
        let loss = silog_eigen(&pred, &batch.depth, Some(&batch.mask), SILOG_LAMBDA)?;
        Ok(LossOutput {
            loss,
            parts: vec![],
        })
    }
    /// Metres: the raw network output (inside `y_range`).
    fn predict(&self, batch: &Batch) -> Result<Tensor<f32>> {
        Ok(self.forward(batch)?.value().clone())
    }
    fn eval_options(&self) -> EvalOptions {
        self.eval.clone()
    }
    /// fastai's `valid_loss`: the training criterion on the validation prediction.
    fn val_loss(&self, batch: &Batch, pred: &Tensor<f32>) -> Option<Result<f64>> {
        let l = silog_eigen(
            &Var::constant(pred.clone()),
            &batch.depth,
            Some(&batch.mask),
            SILOG_LAMBDA,
        );
        Some(l.map(|l| l.value().data()[0] as f64))
    }
    /// fastai's three groups of a ResNet U-Net (`_resnet_split`).
    fn layer_group(&self, name: &str) -> Option<usize> {
        Some(DynamicUnet::layer_group(name))
    }
}
