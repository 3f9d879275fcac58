//! Seed 002's style-transfer CNN as a task, in its two stages (`model.variant`):
//!
//! - `autoencoder`: the depth auto-encoder A learns to reconstruct the depth image Y with the
//!   composite loss of eq. 9, `L_T = L2(A(Y), Y) + λ_a·L2(f(X) − f(Y))` (λ_a = 0.1), where the
//!   features f are A's middle layer encoding the RGB image X and the depth image Y (eq. 10), so
//!   that A's features become recoverable from RGB.
//! - `transfer` (the default): the transfer network T — the same architecture, its decoder
//!   initialised from A's (`model.teacher` names the auto-encoder run's weights) — learns
//!   X → Y with eq. 11, `L = L2(T(X), Y) + λ·L2(f_T(X) − f_A(Y))` (λ = 0.01, eqs. 12–13), A
//!   frozen.
//!
//! Both networks are one module (`autoencoder.…`, `transfer.…`), so either stage's checkpoint
//! holds both and `fathom predict` loads it whole. Choices of ours where the paper is silent,
//! each marked: the depth image's encoding (Pix2Pix's and CycleGAN's, [`depth_image`]); L2 as
//! the mean squared error over pixels (and over feature elements, Johnson's `/CHW`); in the
//! auto-encoder stage the prediction is A's reconstruction of the ground truth, so its
//! validation metrics measure reconstruction, not estimation.

use fathom_autograd::{no_grad, Var};
use fathom_data::Batch;
use fathom_models::style_transfer::StyleTransferNet;
use fathom_nn::checkpoint::{self, DiskDtype};
use fathom_nn::metrics::EvalOptions;
use fathom_nn::{set_trainable, Forward, Module};
use fathom_tensor::{Error, Result, Rng, Tensor};

use super::data::DataInfo;
use super::gan_common::{depth_from_image, depth_image, image_in_unit_range};
use crate::train::{LossOutput, Task};

/// λ_a of eq. 9 (the paper's final 0.1).
pub const LAMBDA_AUTOENCODER: f32 = 0.1;

/// λ of eq. 11 (the paper's final 0.01).
pub const LAMBDA_TRANSFER: f32 = 0.01;

/// The stage a run trains.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum StyleTransferStage {
    /// The depth auto-encoder (eqs. 9–10).
    AutoEncoder,
    /// The transfer network (eqs. 11–13).
    Transfer,
}

/// The auto-encoder and the transfer network as one module.
pub struct StyleTransferNets {
    /// A: depth image → depth image.
    pub autoencoder: StyleTransferNet,
    /// T: RGB image → depth image.
    pub transfer: StyleTransferNet,
}

impl Module for StyleTransferNets {
    fn children(&self, f: &mut dyn FnMut(&str, &dyn Module)) {
        f("autoencoder", &self.autoencoder);
        f("transfer", &self.transfer);
    }
}

impl StyleTransferNets {
    /// Copies A's decoder (parameters and BatchNorm statistics) into T's: the paper's
    /// initialisation of the transfer network.
    pub fn init_transfer_decoder(&self) -> Result<()> {
        let bytes = checkpoint::to_bytes(&self.autoencoder.decoder, DiskDtype::F32, None)?;
        let report = checkpoint::load_bytes(
            &self.transfer.decoder,
            &bytes,
            "the auto-encoder's decoder",
            true,
        )?;
        if !report.is_clean() {
            return Err(Error::invalid(
                "style-transfer",
                format!(
                    "the auto-encoder's decoder does not fit the transfer network's: {report:?}"
                ),
            ));
        }
        Ok(())
    }
}

/// The style-transfer CNN trained in one of its stages.
pub struct StyleTransferTask {
    nets: StyleTransferNets,
    stage: StyleTransferStage,
    max_depth: f32,
    eval: EvalOptions,
}

impl StyleTransferTask {
    /// Both networks for `h × w` inputs at `variant` (`autoencoder`, or `transfer` / empty).
    /// In the transfer stage A is frozen and, when `autoencoder_weights` is not empty, loaded
    /// from that file (a checkpoint of the auto-encoder stage) with its decoder copied into T.
    /// Depth images span `0..max_depth` metres (0 = the data's maximum depth).
    pub fn new(
        (h, w): (usize, usize),
        variant: &str,
        autoencoder_weights: &str,
        max_depth: f64,
        rng: &mut Rng,
        info: &DataInfo,
    ) -> Result<Self> {
        StyleTransferNet::check_input(&[1, 3, h, w])?;
        let stage = match variant {
            "autoencoder" => StyleTransferStage::AutoEncoder,
            "" | "transfer" => StyleTransferStage::Transfer,
            other => {
                return Err(Error::invalid(
                    "model",
                    format!(
                        "style-transfer: unknown variant {other:?}; use autoencoder or transfer"
                    ),
                ))
            }
        };
        let nets = StyleTransferNets {
            autoencoder: StyleTransferNet::new(rng),
            transfer: StyleTransferNet::new(rng),
        };
        match stage {
            StyleTransferStage::AutoEncoder => {
                if !autoencoder_weights.is_empty() {
                    return Err(Error::invalid(
                        "model",
                        "style-transfer: model.teacher (the auto-encoder's weights) belongs to the transfer stage",
                    ));
                }
                set_trainable(&nets, "transfer", false);
            }
            StyleTransferStage::Transfer => {
                if !autoencoder_weights.is_empty() {
                    super::zoo::load_weights(&nets, autoencoder_weights, "style-transfer")?;
                    nets.init_transfer_decoder()?;
                }
                set_trainable(&nets, "autoencoder", false);
            }
        }
        Ok(StyleTransferTask {
            nets,
            stage,
            max_depth: info.model_max_depth(max_depth)? as f32,
            eval: info.eval.clone(),
        })
    }

    /// The stage this task trains.
    pub fn stage(&self) -> StyleTransferStage {
        self.stage
    }

    /// The networks.
    pub fn nets(&self) -> &StyleTransferNets {
        &self.nets
    }
}

/// `mean (a − b)²` over every element.
fn mean_squared(a: &Var<f32>, b: &Var<f32>) -> Result<Var<f32>> {
    Ok(a.sub(b)?.square().mean_all())
}

impl Task for StyleTransferTask {
    fn name(&self) -> String {
        match self.stage {
            StyleTransferStage::AutoEncoder => "style-transfer (auto-encoder)".into(),
            StyleTransferStage::Transfer => "style-transfer".into(),
        }
    }
    fn module(&self) -> &dyn Module<f32> {
        &self.nets
    }
    /// Eq. 9 (auto-encoder) or eq. 11 (transfer); parts `l2` and `features` (weighted).
    fn loss(&mut self, batch: &Batch) -> Result<LossOutput> {
        let y3 = depth_image(batch, self.max_depth)?;
        let y = Var::constant(y3.narrow(1, 0, 1)?);
        let y3 = Var::constant(y3);
        let x = Var::constant(image_in_unit_range(batch));
        let (l2, features) = match self.stage {
            StyleTransferStage::AutoEncoder => {
                let ae = &self.nets.autoencoder;
                let f_y = ae.encode(&y3)?;
                let l2 = mean_squared(&ae.decode(&f_y)?, &y)?;
                let f_x = ae.encode(&x)?;
                (l2, mean_squared(&f_x, &f_y)?.mul_scalar(LAMBDA_AUTOENCODER))
            }
            StyleTransferStage::Transfer => {
                let t = &self.nets.transfer;
                let f_x = t.encode(&x)?;
                let l2 = mean_squared(&t.decode(&f_x)?, &y)?;
                // A is frozen and in evaluation mode: its features are a fixed target.
                let ae = &self.nets.autoencoder;
                ae.set_training(false);
                let f_y = no_grad(|| ae.encode(&y3).map(|v| v.value().clone()));
                ae.set_training(true);
                let f_y = Var::constant(f_y?);
                (l2, mean_squared(&f_x, &f_y)?.mul_scalar(LAMBDA_TRANSFER))
            }
        };
        let parts = vec![
            ("l2".to_string(), l2.value().data()[0] as f64),
            ("features".to_string(), features.value().data()[0] as f64),
        ];
        Ok(LossOutput {
            loss: l2.add(&features)?,
            parts,
        })
    }
    /// Metres: T(X) mapped back from [−1, 1]; in the auto-encoder stage A's reconstruction of
    /// the batch's own depth image.
    fn predict(&self, batch: &Batch) -> Result<Tensor<f32>> {
        let image = match self.stage {
            StyleTransferStage::AutoEncoder => self
                .nets
                .autoencoder
                .forward(&Var::constant(depth_image(batch, self.max_depth)?))?,
            StyleTransferStage::Transfer => self
                .nets
                .transfer
                .forward(&Var::constant(image_in_unit_range(batch)))?,
        };
        depth_from_image(&image.value().clamp(Some(-1.0), Some(1.0)), self.max_depth)
    }
    fn eval_options(&self) -> EvalOptions {
        self.eval.clone()
    }
}
