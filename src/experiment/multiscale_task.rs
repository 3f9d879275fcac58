//! Eigen et al.'s multi-scale network (seed 002's baseline) as a task, trained as the paper
//! trains it: the coarse network first (`model.variant = "coarse"`), then the fine network with
//! the coarse one frozen (`"fine"`, the default, from the coarse run's weights through
//! `model.weights`), both with the scale-invariant loss of eq. 8 (λ 0.5) on log-depth.
//!
//! Each variant also comes with seed 002's "difference" loss (Table 3; `-difference` appended to
//! the variant): eq. 8's form on `d = ŷ − y` without the logarithm. **Ours**: with it the network
//! predicts depth in units of the data's maximum depth (the 8-bit depth image's scale, `d/D`)
//! instead of log-depth, so the loss is of order one like the log-difference's.
//!
//! Choice of ours: the loss and the prediction are taken at the input's resolution, the
//! quarter-resolution output upsampled bilinearly (the paper computes the loss at the output's
//! resolution on downsampled targets; upsampling keeps every valid ground-truth pixel).

use fathom_autograd::Var;
use fathom_data::Batch;
use fathom_models::multiscale::MultiScaleNet;
use fathom_nn::loss::depth::silog_eigen;
use fathom_nn::metrics::EvalOptions;
use fathom_nn::{set_trainable, Module};
use fathom_tensor::ops::nn::{InterpMode, InterpTarget};
use fathom_tensor::{Error, Result, Rng, Tensor};

use super::data::DataInfo;
use crate::train::{LossOutput, Task};

/// λ of eq. 8 in training (Eigen et al.'s 0.5).
pub const SI_LAMBDA: f64 = 0.5;

/// Which network a run trains.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum MultiScaleStage {
    /// The coarse network alone; its output is the prediction.
    Coarse,
    /// The fine network on the frozen coarse one.
    Fine,
}

/// The loss of seed 002's Table 3.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum MultiScaleLoss {
    /// Eq. 8 on `d = log ŷ − log y` (the network predicts log-depth).
    LogDifference,
    /// Eq. 8's form on `d = ŷ − y`, depth in units of the maximum depth (the network predicts
    /// `depth / D`).
    Difference,
}

/// The multi-scale network trained in one of its two stages.
pub struct MultiScaleTask {
    net: MultiScaleNet,
    stage: MultiScaleStage,
    loss: MultiScaleLoss,
    /// D of the difference loss's units (metres).
    max_depth: f32,
    eval: EvalOptions,
}

impl MultiScaleTask {
    /// The network for `h × w` inputs at `variant`: `coarse`; `fine` (or empty); `fine-dropout`
    /// (dropout 0.5 after the fine convs, seed 002's variant); each with `-difference` appended
    /// for the difference loss (`fine-difference`, …; a bare `difference` is `fine-difference`),
    /// its depth unit `max_depth` metres (0 = the data's maximum depth). In the fine stages the
    /// coarse network's parameters are frozen.
    pub fn new(
        (h, w): (usize, usize),
        variant: &str,
        max_depth: f64,
        rng: &mut Rng,
        info: &DataInfo,
    ) -> Result<Self> {
        let (stage_name, loss) = match variant.strip_suffix("difference") {
            Some(rest) if rest.is_empty() || rest.ends_with('-') => {
                (rest.trim_end_matches('-'), MultiScaleLoss::Difference)
            }
            _ => (variant, MultiScaleLoss::LogDifference),
        };
        let (stage, fine_dropout) = match stage_name {
            "coarse" => (MultiScaleStage::Coarse, false),
            "" | "fine" => (MultiScaleStage::Fine, false),
            "fine-dropout" => (MultiScaleStage::Fine, true),
            other => {
                return Err(Error::invalid(
                    "model",
                    format!(
                        "multiscale: unknown variant {other:?}; use coarse, fine or fine-dropout, each optionally with -difference"
                    ),
                ))
            }
        };
        let net = MultiScaleNet::new(h, w, fine_dropout, rng)?;
        if stage == MultiScaleStage::Fine {
            set_trainable(&net, "coarse", false);
        }
        Ok(MultiScaleTask {
            net,
            stage,
            loss,
            max_depth: info.model_max_depth(max_depth)? as f32,
            eval: info.eval.clone(),
        })
    }

    /// The loss this task trains with.
    pub fn loss_kind(&self) -> MultiScaleLoss {
        self.loss
    }

    /// The network's output at the input's resolution: log-depth, or depth / D with the
    /// difference loss.
    fn output(&self, batch: &Batch) -> Result<Var<f32>> {
        let x = Var::constant(batch.rgb.clone());
        let y = match self.stage {
            MultiScaleStage::Coarse => self.net.forward_coarse(&x)?,
            MultiScaleStage::Fine => {
                let coarse = self.net.forward_coarse(&x)?;
                self.net.forward_fine(&x, &coarse)?
            }
        };
        let (h, w) = self.net.geometry().input;
        y.interpolate(
            InterpTarget::Size(h, w),
            InterpMode::Bilinear {
                align_corners: false,
            },
        )
    }
}

/// Eq. 8's form without the logarithm (seed 002's "difference" loss): over the `n` pixels where
/// `mask` is set, `Σd²/n − λ(Σd)²/n²` with `d = pred − target`.
pub fn scale_invariant_difference(
    pred: &Var<f32>,
    target: &Tensor<f32>,
    mask: &Tensor<f32>,
    lambda: f64,
) -> Result<Var<f32>> {
    let n = mask.data().iter().filter(|&&m| m > 0.5).count();
    if n == 0 {
        return Err(Error::invalid(
            "multiscale",
            "difference loss: the batch has no valid depth pixel",
        ));
    }
    let m = Var::constant(mask.clone());
    let d = pred.sub(&Var::constant(target.clone()))?.mul(&m)?;
    let inv_n = 1.0 / n as f32;
    let mean_sq = d.square().sum_all().mul_scalar(inv_n);
    let mean = d.sum_all().mul_scalar(inv_n);
    mean_sq.sub(&mean.square().mul_scalar(lambda as f32))
}

impl Task for MultiScaleTask {
    fn name(&self) -> String {
        match self.stage {
            MultiScaleStage::Coarse => "multiscale (coarse)".into(),
            MultiScaleStage::Fine => "multiscale".into(),
        }
    }
    fn module(&self) -> &dyn Module<f32> {
        &self.net
    }
    /// Eq. 8 on the valid pixels: `mean d² − λ (mean d)²`, `d = log ŷ − log y` (or
    /// `d = ŷ/D − y/D` with the difference loss).
    fn loss(&mut self, batch: &Batch) -> Result<LossOutput> {
        let out = self.output(batch)?;
        let loss = match self.loss {
            MultiScaleLoss::LogDifference => {
                silog_eigen(&out.exp(), &batch.depth, Some(&batch.mask), SI_LAMBDA)?
            }
            MultiScaleLoss::Difference => {
                let target = batch.depth.mul_scalar(1.0 / self.max_depth);
                scale_invariant_difference(&out, &target, &batch.mask, SI_LAMBDA)?
            }
        };
        Ok(LossOutput {
            loss,
            parts: vec![],
        })
    }
    /// Metres.
    fn predict(&self, batch: &Batch) -> Result<Tensor<f32>> {
        let out = self.output(batch)?.value().clone();
        Ok(match self.loss {
            MultiScaleLoss::LogDifference => out.exp(),
            // A linear output can go below zero; depth cannot (the protocol's minimum depth).
            MultiScaleLoss::Difference => out
                .mul_scalar(self.max_depth)
                .clamp(Some(self.eval.min_depth as f32), None),
        })
    }
    fn eval_options(&self) -> EvalOptions {
        self.eval.clone()
    }
}
