//! The original GuideDepth and GuideDepth-S of GuidedDecoding (Rudolph et al., ICRA 2022) as
//! tasks: their own `state_dict` names (`feature_extractor.…`, `up_1.…`, no prefix), their
//! normalised-inverse-depth output and their training loss. The KD baseline (`kd-student` with
//! `model.variant = "baseline"`) is a different model: a metric head on the same network.
//!
//! Facts (docs/models/guidedepth.md): the network predicts `D/d` with no output activation; the
//! target is `D / clamp(d, D/100, D)` with missing depth kept at 0; the prediction in metres is
//! `clamp(D/out, D/100, D)`; D = 10 m for NYU and 80 m for KITTI. The loss (`alhashim` mode of
//! `losses.py`) is `0.1·L1 + clamp((1 − SSIM)/2, 0, 1) + gradient-L1` on the inverse-depth maps,
//! SSIM with an 11×11 Gaussian window (σ 1.5) and dynamic range D.

use fathom_autograd::Var;
use fathom_data::Batch;
use fathom_models::guidedepth::{inverse_depth_to_metres, metres_to_inverse_depth, GuideDepth};
use fathom_nn::loss::depth::l1;
use fathom_nn::loss::structure::{gradient_l1_loss, ssim_loss, SsimOptions};
use fathom_nn::metrics::EvalOptions;
use fathom_nn::{Forward, Module};
use fathom_tensor::{Result, Rng, Tensor};

use super::data::DataInfo;
use crate::train::{LossOutput, Task};

/// Which of the two published sizes.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum GuideDepthSize {
    /// GuideDepth: `up_features = inner_features = [64, 32, 16]`, 5,824,513 parameters.
    Full,
    /// GuideDepth-S: `[32, 8, 4]`, 5,723,273 parameters.
    Small,
}

/// GuideDepth or GuideDepth-S trained and evaluated as GuidedDecoding does.
pub struct GuideDepthTask {
    net: GuideDepth,
    size: GuideDepthSize,
    /// The depth scale D of the inverse-depth encoding, metres.
    max_depth: f32,
    eval: EvalOptions,
}

impl GuideDepthTask {
    /// A randomly initialised network of `size`; `max_depth` is D (0 = the data's maximum depth:
    /// 10 m under the NYU protocol, 80 m under KITTI's, as the original's two settings).
    pub fn new(
        size: GuideDepthSize,
        max_depth: f64,
        rng: &mut Rng,
        info: &DataInfo,
    ) -> Result<Self> {
        let d = info.model_max_depth(max_depth)?;
        let net = match size {
            GuideDepthSize::Full => GuideDepth::new(rng),
            GuideDepthSize::Small => GuideDepth::small(rng),
        };
        Ok(GuideDepthTask {
            net,
            size,
            max_depth: d as f32,
            eval: info.eval.clone(),
        })
    }

    /// The depth scale D (metres).
    pub fn max_depth(&self) -> f32 {
        self.max_depth
    }
}

impl Task for GuideDepthTask {
    fn name(&self) -> String {
        match self.size {
            GuideDepthSize::Full => "guidedepth".into(),
            GuideDepthSize::Small => "guidedepth-s".into(),
        }
    }
    fn module(&self) -> &dyn Module<f32> {
        &self.net
    }
    fn loss(&mut self, batch: &Batch) -> Result<LossOutput> {
        let pred = self.net.forward(&Var::constant(batch.rgb.clone()))?;
        // Missing or masked-out depth becomes 0, as the original's target keeps zeros.
        let target = metres_to_inverse_depth(&batch.depth.mul(&batch.mask)?, self.max_depth);
        let l_depth = l1(&pred, &target, None)?;
        let ssim = SsimOptions::gaussian(self.max_depth as f64);
        let l_ssim = ssim_loss(&pred, &Var::constant(target.clone()), None, &ssim)?
            .clamp(Some(0.0), Some(1.0));
        let l_grad = gradient_l1_loss(&pred, &target, None)?;
        let loss = l_depth.mul_scalar(0.1).add(&l_ssim)?.add(&l_grad)?;
        let part = |v: &Var<f32>| v.value().data()[0] as f64;
        Ok(LossOutput {
            parts: vec![
                ("l1".to_string(), part(&l_depth)),
                ("ssim".to_string(), part(&l_ssim)),
                ("grad".to_string(), part(&l_grad)),
            ],
            loss,
        })
    }
    /// Metres: `clamp(D/out, D/100, D)`.
    fn predict(&self, batch: &Batch) -> Result<Tensor<f32>> {
        let out = self.net.forward(&Var::constant(batch.rgb.clone()))?;
        Ok(inverse_depth_to_metres(out.value(), self.max_depth))
    }
    fn eval_options(&self) -> EvalOptions {
        self.eval.clone()
    }
}
