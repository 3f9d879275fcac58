//! MiDaS v2.1 small (seed 003's comparison; docs/models/midas_small.md) as a task: the network
//! predicts relative inverse depth, trained with MiDaS's scale-and-shift-invariant loss and
//! evaluated as seed 003 evaluates it — each image's prediction scaled and shifted onto the
//! ground truth's disparity, capped at the protocol's depth (80 m for KITTI, 10 m for NYU), and
//! inverted to metres.

use fathom_autograd::Var;
use fathom_data::augment::imagenet_normalize;
use fathom_data::Batch;
use fathom_models::midas_small::{check_input, MidasSmall};
use fathom_nn::loss::{ssi_loss, SsiOptions};
use fathom_nn::metrics::{align_disparity_to_depth, EvalOptions};
use fathom_nn::{Forward, Module};
use fathom_tensor::{Result, Rng, Tensor};

use super::data::DataInfo;
use crate::train::{LossOutput, Task};

/// MiDaS v2.1 small trained with the SSI loss and scored after scale-and-shift alignment.
pub struct MidasTask {
    net: MidasSmall,
    /// The depth cap of the alignment, metres.
    depth_cap: f64,
    eval: EvalOptions,
}

impl MidasTask {
    /// A randomly initialised network for `h × w` inputs (multiples of 32); `depth_cap` is the
    /// alignment's cap (0 = the data's maximum depth: 80 m under KITTI's protocol, 10 m under
    /// NYU's, as MiDaS's evaluation).
    pub fn new(
        (h, w): (usize, usize),
        depth_cap: f64,
        rng: &mut Rng,
        info: &DataInfo,
    ) -> Result<Self> {
        check_input(&[1, 3, h, w])?;
        Ok(MidasTask {
            net: MidasSmall::new(rng),
            depth_cap: info.model_max_depth(depth_cap)?,
            eval: info.eval.clone(),
        })
    }

    /// The raw output: relative inverse depth, `N×1×H×W`.
    fn relative(&self, batch: &Batch) -> Result<Var<f32>> {
        self.net
            .forward(&Var::constant(imagenet_normalize(&batch.rgb)?))
    }
}

/// The training target: each image's ground-truth disparity `1/d` over its valid pixels, shifted
/// by its median and divided by its mean absolute deviation from it (MiDaS's eqs. 5–6), so every
/// image weighs alike whatever its depth range **[ours: MiDaS's loss code takes the target as
/// given; the paper normalises the ground truth this way for its trimmed loss]**; invalid pixels
/// are 0 and masked out.
pub fn normalised_disparity(
    depth: &Tensor<f32>,
    mask: &Tensor<f32>,
) -> Result<(Tensor<f32>, Tensor<f32>)> {
    let shape = depth.shape().to_vec();
    let plane: usize = shape[1..].iter().product();
    let (d, m) = (depth.data(), mask.data());
    let mut target = vec![0.0f32; d.len()];
    let mut valid = vec![0.0f32; d.len()];
    for i in 0..shape[0] {
        let r = i * plane..(i + 1) * plane;
        let ok: Vec<usize> = r
            .filter(|&j| m[j] != 0.0 && d[j].is_finite() && d[j] > 0.0)
            .collect();
        if ok.is_empty() {
            continue;
        }
        let mut disp: Vec<f64> = ok.iter().map(|&j| 1.0 / d[j] as f64).collect();
        disp.sort_by(f64::total_cmp);
        // The lower middle for an even count, as `torch.median`.
        let median = disp[(disp.len() - 1) / 2];
        let spread = disp.iter().map(|v| (v - median).abs()).sum::<f64>() / disp.len() as f64;
        let scale = if spread > 0.0 { 1.0 / spread } else { 1.0 };
        for &j in &ok {
            target[j] = ((1.0 / d[j] as f64 - median) * scale) as f32;
            valid[j] = 1.0;
        }
    }
    Ok((
        Tensor::from_vec(target, &shape)?,
        Tensor::from_vec(valid, &shape)?,
    ))
}

impl Task for MidasTask {
    fn name(&self) -> String {
        "midas-small".into()
    }
    fn module(&self) -> &dyn Module<f32> {
        &self.net
    }
    /// MiDaS's scale-and-shift-invariant loss (α = 0.5, 4 scales) against
    /// [`normalised_disparity`].
    fn loss(&mut self, batch: &Batch) -> Result<LossOutput> {
        let pred = self.relative(batch)?;
        let (target, valid) = normalised_disparity(&batch.depth, &batch.mask)?;
        let loss = ssi_loss(&pred, &target, Some(&valid), &SsiOptions::default())?;
        Ok(LossOutput {
            loss,
            parts: vec![],
        })
    }
    /// Metres: the relative output aligned to the batch's ground truth by
    /// [`align_disparity_to_depth`] (an image without ground truth gets the cap everywhere).
    fn predict(&self, batch: &Batch) -> Result<Tensor<f32>> {
        let disparity = self.relative(batch)?;
        align_disparity_to_depth(
            disparity.value(),
            &batch.depth,
            Some(&batch.mask),
            self.depth_cap,
        )
    }
    fn relative_prediction(&self, batch: &Batch) -> Option<Result<Tensor<f32>>> {
        Some(self.relative(batch).map(|v| v.value().clone()))
    }
    fn eval_options(&self) -> EvalOptions {
        self.eval.clone()
    }
}
