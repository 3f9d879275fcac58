//! SRNet-Trans (seed 004; docs/models/srnet_trans.md) as a task: RGB, the raw sensor depth and
//! the camera intrinsics in, the fused completed depth out; trained with the paper's
//! `L = L_si + 0.1·L_ssim + 0.01·L_sm` (§3.3), scored on TransCG's protocol like DFNet.

use fathom_autograd::Var;
use fathom_data::transcg_prep::TranscgPrep;
use fathom_data::Batch;
use fathom_models::srnet_trans::{SrnetTrans, SrnetTransConfig, SrnetTransOutput, SIZE_MULTIPLE};
use fathom_nn::loss::{edge_aware_smoothness, silog_eigen, ssim_loss, SsimOptions};
use fathom_nn::metrics::EvalOptions;
use fathom_nn::Module;
use fathom_tensor::{Error, PadMode, Result, Rng, Tensor};

use super::data::DataInfo;
use super::dfnet_task::batch_rays_extended;
use crate::train::{LossOutput, Task};

/// λ₁, the weight of the SSIM term (§3.3).
pub const SSIM_WEIGHT: f64 = 0.1;
/// λ₂, the weight of the smoothness term (§3.3).
pub const SMOOTHNESS_WEIGHT: f64 = 0.01;
/// λ of the scale-invariant term `mean d² − λ(mean d)²` **[ours: Eigen et al.'s 0.5; the
/// paper's λ = 1 leaves the global scale unconstrained]**.
pub const SI_LAMBDA: f64 = 0.5;

/// SRNet-Trans with the paper's loss and TransCG's protocol.
pub struct SrnetTask {
    net: SrnetTrans,
    prep: TranscgPrep,
    eval: EvalOptions,
}

/// The network of `model.variant`: `""` the full SRNet-Trans (M4 + SA); the ablation's
/// backbones without the attention mechanism (§4.3): `"no-attention"` (= `"m4"`: both inputs),
/// `"m1"` (stage 1 without the sparse depth, stage 2 without `D₁`), `"m2"` (stage 1 with the
/// sparse depth, stage 2 without `D₁`), `"m3"` (stage 1 without the sparse depth, stage 2 with
/// `D₁`), `"m5"` (M4 and stage 1's guidance map into stage 2) **[ours: the paper names the two
/// switches of M1–M4, not which of M2 and M3 is which]**.
pub fn srnet_variant(variant: &str) -> Result<SrnetTransConfig> {
    let backbone = SrnetTransConfig {
        attention: false,
        ..SrnetTransConfig::default()
    };
    let switches = |stage1_sparse, stage2_dense| SrnetTransConfig {
        stage1_sparse,
        stage2_dense,
        ..backbone
    };
    Ok(match variant {
        "" => SrnetTransConfig::default(),
        "no-attention" | "m4" => backbone,
        "m1" => switches(false, false),
        "m2" => switches(true, false),
        "m3" => switches(false, true),
        "m5" => SrnetTransConfig {
            guidance: true,
            ..backbone
        },
        other => {
            return Err(Error::invalid(
                "srnet-trans",
                format!(
                    "unknown model.variant {other:?}; use \"\", no-attention, m1, m2, m3, m4 or m5"
                ),
            ))
        }
    })
}

impl SrnetTask {
    /// A randomly initialised network for `h × w` inputs (any size: the task pads them to
    /// multiples of 32, see [`SrnetTask::forward`]); `variant` as [`srnet_variant`] reads it.
    pub fn new(
        (h, w): (usize, usize),
        variant: &str,
        prep: TranscgPrep,
        rng: &mut Rng,
        info: &DataInfo,
    ) -> Result<Self> {
        if h == 0 || w == 0 {
            return Err(Error::invalid("srnet-trans", format!("input size {h}×{w}")));
        }
        let config = srnet_variant(variant)?;
        Ok(SrnetTask {
            net: SrnetTrans::new(config, rng),
            prep,
            eval: info.eval.clone(),
        })
    }

    /// The sparse depth the network reads: the raw depth with everything outside
    /// `[depth_min, depth_max]` (or not finite) missing, holes kept as 0 (no inpainting: the
    /// network's geometric branch reads holes as holes).
    fn sparse(&self, batch: &Batch) -> Result<Tensor<f32>> {
        let raw = batch.raw_depth.as_ref().ok_or_else(|| {
            Error::invalid(
                "srnet-trans",
                "the batch has no raw_depth (the sensor's depth with holes)",
            )
        })?;
        if raw.shape() != batch.depth.shape() {
            return Err(Error::mismatch(
                "srnet-trans",
                raw.shape(),
                batch.depth.shape(),
                "raw_depth",
            ));
        }
        Ok(self.prep.range_clip(raw))
    }

    /// The network on `batch`, its every output cropped back to the batch's size. The inputs
    /// are padded at the bottom and right to multiples of 32 **[ours]**: RGB by repeating the
    /// edge, the sparse depth with holes, the rays by extending the camera — TransCG's 240 rows
    /// become 256.
    pub fn forward(&self, batch: &Batch) -> Result<SrnetTransOutput> {
        let sparse = self.sparse(batch)?;
        let (h, w) = (batch.depth.shape()[2], batch.depth.shape()[3]);
        let up = |v: usize| v.div_ceil(SIZE_MULTIPLE) * SIZE_MULTIPLE;
        let (ph, pw) = (up(h), up(w));
        let pads = [(0, ph - h), (0, pw - w)];
        let rgb = batch.rgb.pad(&pads, PadMode::Replicate)?;
        let sparse = sparse.pad(&pads, PadMode::Constant(0.0))?;
        let rays = batch_rays_extended(batch, ph, pw)?;
        let out = self.net.forward(&Var::constant(rgb), &sparse, &rays)?;
        if (ph, pw) == (h, w) {
            return Ok(out);
        }
        let crop = |v: Var| -> Result<Var> { v.narrow(2, 0, h)?.narrow(3, 0, w) };
        Ok(SrnetTransOutput {
            semantic: crop(out.semantic)?,
            depth_guided: crop(out.depth_guided)?,
            fused: crop(out.fused)?,
            semantic_confidence: crop(out.semantic_confidence)?,
            depth_confidence: crop(out.depth_confidence)?,
        })
    }
}

/// `L_si + 0.1·L_ssim + 0.01·L_sm` of `depth` against `gt` over `mask` (the paper's §3.3; SSIM
/// with a 3×3 window and range `data_range`, smoothness edge-aware on `rgb`).
pub fn srnet_loss(
    depth: &Var,
    gt: &Tensor<f32>,
    mask: &Tensor<f32>,
    rgb: &Tensor<f32>,
    data_range: f64,
) -> Result<(Var, [f64; 3])> {
    let si = silog_eigen(depth, gt, Some(mask), SI_LAMBDA)?;
    let ssim = ssim_loss(
        depth,
        &Var::constant(gt.clone()),
        Some(mask),
        &SsimOptions::box3(data_range),
    )?;
    let smooth = edge_aware_smoothness(depth, rgb, Some(mask))?;
    let parts =
        [&si, &ssim, &smooth].map(|v| v.value().item().map(|x| x as f64).unwrap_or(f64::NAN));
    let total = si
        .add(&ssim.mul_scalar(SSIM_WEIGHT as f32))?
        .add(&smooth.mul_scalar(SMOOTHNESS_WEIGHT as f32))?;
    Ok((total, parts))
}

impl Task for SrnetTask {
    fn name(&self) -> String {
        "srnet-trans".into()
    }
    fn module(&self) -> &dyn Module<f32> {
        &self.net
    }
    /// [`srnet_loss`] of the fused depth on every valid pixel plus the same on the transparent
    /// objects **[ours: the two regions weighted equally]**; parts `si`, `ssim`, `smooth` (all
    /// pixels) and `object_si`, `object_ssim`, `object_smooth`. "Valid" is what the metrics
    /// score: TransCG's preparation's `zero_mask` (ground truth inside `[depth_min,
    /// depth_max]` and the raw depth's μ ± c·σ); the target is its clipped ground truth,
    /// nearest-inpainted, so SSIM windows beside a hole compare against a neighbour's depth
    /// rather than 0.
    fn loss(&mut self, batch: &Batch) -> Result<LossOutput> {
        let out = self.forward(batch)?;
        let objects = batch.object_mask.as_ref().ok_or_else(|| {
            Error::invalid(
                "srnet-trans",
                "the batch has no object_mask (the loss's second region)",
            )
        })?;
        let prep = self.prep.prepare(batch)?;
        let range = self.prep.depth_max as f64;
        let (gt, valid) = (&prep.target, &prep.valid);
        let (all, p_all) = srnet_loss(&out.fused, gt, valid, &batch.rgb, range)?;
        let on_objects = valid.mul(objects)?;
        let (obj, p_obj) = srnet_loss(&out.fused, gt, &on_objects, &batch.rgb, range)?;
        let names = ["si", "ssim", "smooth"];
        let mut parts: Vec<(String, f64)> = names
            .iter()
            .zip(p_all)
            .map(|(n, v)| (n.to_string(), v))
            .collect();
        parts.extend(
            names
                .iter()
                .zip(p_obj)
                .map(|(n, v)| (format!("object_{n}"), v)),
        );
        Ok(LossOutput {
            loss: all.add(&obj)?,
            parts,
        })
    }
    /// The fused depth, metres.
    fn predict(&self, batch: &Batch) -> Result<Tensor<f32>> {
        Ok(self.forward(batch)?.fused.value().clone())
    }
    /// TransCG's `zero_mask`, as for DFNet, so both are scored on the same pixels.
    fn eval_mask(&self, batch: &Batch) -> Option<Result<Tensor<f32>>> {
        Some(self.prep.prepare(batch).map(|p| p.valid))
    }
    fn eval_options(&self) -> EvalOptions {
        self.eval.clone()
    }
}
