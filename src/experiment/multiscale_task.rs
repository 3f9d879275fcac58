//! Eigen et al.'s multi-scale network (seed 002's baseline) as a task, trained as the paper
//! trains it: the coarse network first (`model.variant = "coarse"`), then the fine network with
//! the coarse one frozen (`"fine"`, the default, from the coarse run's weights through
//! `model.weights`), both with the scale-invariant loss of eq. 8 (λ 0.5) on log-depth.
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

/// The multi-scale network trained in one of its two stages.
pub struct MultiScaleTask {
    net: MultiScaleNet,
    stage: MultiScaleStage,
    eval: EvalOptions,
}

impl MultiScaleTask {
    /// The network for `h × w` inputs at `variant`: `coarse`; `fine` (or empty); `fine-dropout`
    /// (dropout 0.5 after the fine convs, seed 002's variant). In the fine stages the coarse
    /// network's parameters are frozen.
    pub fn new(
        (h, w): (usize, usize),
        variant: &str,
        rng: &mut Rng,
        info: &DataInfo,
    ) -> Result<Self> {
        let (stage, fine_dropout) = match variant {
            "coarse" => (MultiScaleStage::Coarse, false),
            "" | "fine" => (MultiScaleStage::Fine, false),
            "fine-dropout" => (MultiScaleStage::Fine, true),
            other => {
                return Err(Error::invalid(
                    "model",
                    format!(
                        "multiscale: unknown variant {other:?}; use coarse, fine or fine-dropout"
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
            eval: info.eval.clone(),
        })
    }

    /// Log-depth at the input's resolution.
    fn log_depth(&self, batch: &Batch) -> Result<Var<f32>> {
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
    /// Eq. 8 on the valid pixels: `mean d² − λ (mean d)²`, `d = log ŷ − log y`.
    fn loss(&mut self, batch: &Batch) -> Result<LossOutput> {
        let pred = self.log_depth(batch)?.exp();
        Ok(LossOutput {
            loss: silog_eigen(&pred, &batch.depth, Some(&batch.mask), SI_LAMBDA)?,
            parts: vec![],
        })
    }
    /// Metres.
    fn predict(&self, batch: &Batch) -> Result<Tensor<f32>> {
        Ok(self.log_depth(batch)?.value().exp())
    }
    fn eval_options(&self) -> EvalOptions {
        self.eval.clone()
    }
}
