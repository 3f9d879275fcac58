//! The model registry: a name in `[model]` becomes a [`Task`] (network + loss + prediction).
//! Adding a model means adding one arm to [`build_task`] and a small `Task` impl here.

use fathom_autograd::Var;
use fathom_data::refine::RefineOptions;
use fathom_data::Batch;
use fathom_models::FastDepth;
use fathom_nn::loss::depth::l1;
use fathom_nn::metrics::EvalOptions;
use fathom_nn::{checkpoint, Forward, Module};
use fathom_tensor::{Error, Result, Rng, Tensor};

use super::config::{ExperimentConfig, ModelConfig};
use super::data::DataInfo;
use super::guidedepth_task::{GuideDepthSize, GuideDepthTask};
use super::unet_task::UnetTask;
use crate::train::{DepthStats, LossOutput, Task};
use fathom_models::resnet::ResNetDepth;

/// Every model name [`build_task`] knows, with a one-line description.
pub const MODELS: &[(&str, &str)] = &[
    (
        "fastdepth",
        "FastDepth (Wofk et al. 2019): MobileNet-v1 + NNConv5 decoder with additive skips, 3.96 M params; L1 loss",
    ),
    (
        "uwdepth",
        "UwDepth / UDFNet teacher: MobileNetV2 + decoder + mViT adaptive bins (80), sparse priors, 15.59 M; 0.6 SILog + 0.1 chamfer + 0.3 RMSE",
    ),
    (
        "kd-student",
        "KD student (seed 000): GuideDepth + GTM + GLFM, model.variant = baseline | kd | kd-gtm | kd-gtm-glfm (| kd-gtm-paper | kd-gtm-glfm-paper: the paper's module inputs); eq. 7 loss with model.alpha and model.teacher",
    ),
    (
        "guidedepth",
        "GuideDepth (Rudolph et al. 2022) as GuidedDecoding: DDRNet-23-slim + guided upsampling, 5.82 M, normalised inverse depth out (metres = clamp(D/out, D/100, D), D = model.max_depth); 0.1 L1 + SSIM + gradient loss",
    ),
    (
        "guidedepth-s",
        "GuideDepth-S, the small decoder [32, 8, 4] of GuidedDecoding, 5.72 M; otherwise as guidedepth",
    ),
    (
        "midas-small",
        "MiDaS v2.1 small (seed 003's comparison): EfficientNet-Lite3 + MiDaS's refinement decoder, 21.3 M, relative inverse depth out, inputs multiples of 32; MiDaS's scale-and-shift-invariant loss; scored after per-image scale-and-shift alignment in disparity, capped at model.max_depth (0 = the protocol's: 80 m KITTI, 10 m NYU)",
    ),
    (
        "dfnet",
        "DFNet (TransCG's baseline, seed 004's comparison): dense blocks and DUC upsampling on RGB + raw depth, 1.25 M, inputs multiples of 16; TransCG's preparation (model.depth_min, depth_max, raw_sigma), masked MSE + 0.001·normal loss on the transparent objects",
    ),
    (
        "srnet-trans",
        "SRNet-Trans (seed 004): a semantic stage of spectrally normalised gated-conv bottlenecks with SAGAN attention and a geometric stage on XYZ maps of the min-pooled sparse depth, confidence-fused, inputs padded to multiples of 32; model.variant = \"\" | no-attention | m1 … m5 (the ablation's backbones, without attention); loss SI + 0.1·SSIM + 0.01·smoothness on all valid pixels and on the transparent objects",
    ),
    (
        "unet-resnet34",
        "fastai's Dynamic U-Net (seed 001) on ResNet-34 as the thesis's learner (blur, weight norm, self-attention, y_range (0, model.max_depth)), 41.4 M; ImageNet-normalised input; scale-invariant loss",
    ),
    (
        "unet-resnet50",
        "the same U-Net on ResNet-50, 342 M; otherwise as unet-resnet34",
    ),
    (
        "pix2pix",
        "Pix2Pix (seed 002): the unet_256 generator (fewer levels below 256² inputs) on RGB → depth image and the 70×70 PatchGAN, 54.4 M + 2.8 M; vanilla GAN + 100·L1, Adam β (0.5, 0.999), D then G each step",
    ),
    (
        "multiscale",
        "Eigen et al.'s multi-scale network (seed 002): coarse (5 convs + 2 FC over the whole image) and fine (3 convs on the image and the coarse map), 70.9 M at 228×304; log-depth, scale-invariant loss (eq. 8, λ 0.5); model.variant = coarse | fine | fine-dropout (the fine stages freeze the coarse net), each with -difference for Table 3's loss without the logarithm",
    ),
    (
        "cyclegan",
        "CycleGAN (seed 002): two resnet_9blocks generators (RGB ↔ depth image) and two instance-norm PatchGANs, 2 × 11.4 M + 2 × 2.8 M; LSGAN, cycle λ 10, identity 0.5, 50-image pools, G then D each step",
    ),
    (
        "style-transfer",
        "seed 002's style-transfer CNN: a depth auto-encoder and a transfer network of one encoder–decoder (3.45 M each); model.variant = autoencoder (eq. 9: L2 + 0.1·feature loss) | transfer (eq. 11: L2 + 0.01·feature loss against the frozen auto-encoder's features, its decoder from model.teacher)",
    ),
];

/// The models whose output is relative (scale and shift unknown): their tasks align it to the
/// ground truth themselves, so `model.align` adds nothing to them.
pub const RELATIVE_MODELS: &[&str] = &["midas-small"];

/// The depth-completion models: besides RGB they read the raw sensor depth (`Batch::raw_depth`),
/// and train on the transparent objects (`object_mask`) with the camera intrinsics.
pub const COMPLETION_MODELS: &[&str] = &["dfnet", "srnet-trans"];

/// True when `model` is scored after scale-and-shift alignment: `model.align`, or a relative
/// model.
pub fn scores_aligned(model: &ModelConfig) -> bool {
    model.align || RELATIVE_MODELS.contains(&model.name.as_str())
}

/// FastDepth trained with a masked L1 loss on metres (the original's criterion).
pub struct FastDepthTask {
    net: FastDepth,
    eval: EvalOptions,
}

impl Task for FastDepthTask {
    fn name(&self) -> String {
        "fastdepth".into()
    }
    fn module(&self) -> &dyn Module<f32> {
        &self.net
    }
    fn loss(&mut self, batch: &Batch) -> Result<LossOutput> {
        let pred = self.net.forward(&Var::constant(batch.rgb.clone()))?;
        let loss = l1(&pred, &batch.depth, Some(&batch.mask))?;
        Ok(LossOutput {
            loss,
            parts: vec![],
        })
    }
    fn predict(&self, batch: &Batch) -> Result<Tensor<f32>> {
        Ok(self
            .net
            .forward(&Var::constant(batch.rgb.clone()))?
            .value()
            .clone())
    }
    fn eval_options(&self) -> EvalOptions {
        self.eval.clone()
    }
    /// The head is conv → BN → ReLU; its BatchNorm starts at the training depth's statistics:
    /// shift β = mean and scale γ = standard deviation, so the output starts near
    /// `max(0, mean + std·x̂)` — already spread like the depth. Our choice; the original starts
    /// from ImageNet weights and PyTorch's β = 0, γ = 1. With γ = 1, Adam moves γ by about one
    /// learning rate per step, too slowly for outdoor depth spread over tens of metres
    /// (measured in docs/results/fastdepth.md: outdoor RMSE 13.12 → 6.09 m with γ = std).
    fn init_output(&mut self, depth: DepthStats) -> Result<()> {
        self.net.head.bn.bias.set(Tensor::full(&[1], depth.mean))?;
        self.net
            .head
            .bn
            .weight
            .set(Tensor::full(&[1], depth.std.max(1e-3)))
    }
}

/// Loads `path` into `m` strictly, naming the model in the error.
pub fn load_weights(m: &dyn Module<f32>, path: &str, model: &str) -> Result<()> {
    let report = checkpoint::load(m, std::path::Path::new(path), true)
        .map_err(|e| Error::invalid("weights", format!("{path}: cannot load into {model}: {e}")))?;
    if !report.is_clean() {
        return Err(Error::invalid(
            "weights",
            format!("{path}: does not match {model}: {report:?}"),
        ));
    }
    Ok(())
}

/// The task of `model` for `h × w` inputs outside any run: the data protocol and depth range
/// are the defaults of a config with that size (what `fathom info`, `bench` and `predict` use).
pub fn task_for_model(model: &ModelConfig, h: usize, w: usize) -> Result<Box<dyn Task>> {
    let (cfg, info) = config_outside_run(model, h, w)?;
    build_task(&cfg, &info)
}

/// The task `fathom bench` times: [`task_for_model`], except that a distilling `kd-student`
/// variant without `model.teacher` gets a randomly initialised UwDepth teacher, so that its
/// training step runs the teacher as training would.
pub fn task_for_benchmark(model: &ModelConfig, h: usize, w: usize) -> Result<Box<dyn Task>> {
    if model.name != "kd-student" || !model.teacher.is_empty() {
        return task_for_model(model, h, w);
    }
    let (cfg, info) = config_outside_run(model, h, w)?;
    let mut rng = Rng::seed(cfg.train.seed ^ 0x5EED);
    let teacher = fathom_models::uwdepth::UwDepth::new(&mut rng);
    let task = super::kd_tasks::StudentTask::with_teacher(
        &model.variant,
        model.alpha,
        Some(teacher),
        &mut rng,
        &info,
    )?;
    Ok(Box::new(task))
}

/// The default config and data description of `model` at `h × w`, outside any run.
fn config_outside_run(
    model: &ModelConfig,
    h: usize,
    w: usize,
) -> Result<(ExperimentConfig, DataInfo)> {
    let mut cfg = ExperimentConfig {
        model: model.clone(),
        ..ExperimentConfig::default()
    };
    cfg.data.height = h;
    cfg.data.width = w;
    let (p, eval) = super::data::protocol(&cfg.data)?;
    let info = DataInfo {
        max_depth: eval.max_depth,
        eval,
        protocol: p,
        root: Default::default(),
        notes: vec![],
    };
    Ok((cfg, info))
}

/// TransCG's sample preparation with `model.depth_min`, `depth_max` and `raw_sigma`.
pub fn transcg_prep(m: &ModelConfig) -> fathom_data::transcg_prep::TranscgPrep {
    fathom_data::transcg_prep::TranscgPrep {
        depth_min: m.depth_min as f32,
        depth_max: m.depth_max as f32,
        raw_sigma: m.raw_sigma,
    }
}

/// Builds the task `cfg.model.name` for data described by `info`.
pub fn build_task(cfg: &ExperimentConfig, info: &DataInfo) -> Result<Box<dyn Task>> {
    let mut rng = Rng::seed(cfg.train.seed ^ 0x5EED);
    let m = &cfg.model;
    let mut task: Box<dyn Task> = match m.name.as_str() {
        "fastdepth" => {
            fathom_models::fastdepth::check_input(&[1, 3, cfg.data.height, cfg.data.width])?;
            Box::new(FastDepthTask {
                net: FastDepth::new(&mut rng)?,
                eval: info.eval.clone(),
            })
        }
        "uwdepth" => Box::new(super::kd_tasks::UwDepthTask::new(&mut rng, info)?),
        "midas-small" => Box::new(super::midas_task::MidasTask::new(
            (cfg.data.height, cfg.data.width),
            m.max_depth,
            &mut rng,
            info,
        )?),
        "dfnet" => Box::new(super::dfnet_task::DfnetTask::new(
            (cfg.data.height, cfg.data.width),
            transcg_prep(m),
            &mut rng,
            info,
        )?),
        "srnet-trans" => Box::new(super::srnet_task::SrnetTask::new(
            (cfg.data.height, cfg.data.width),
            &m.variant,
            transcg_prep(m),
            &mut rng,
            info,
        )?),
        "kd-student" => Box::new(super::kd_tasks::StudentTask::new(
            &m.variant, m.alpha, &m.teacher, &mut rng, info,
        )?),
        "guidedepth" | "guidedepth-s" => {
            let size = if m.name == "guidedepth" {
                GuideDepthSize::Full
            } else {
                GuideDepthSize::Small
            };
            Box::new(GuideDepthTask::new(size, m.max_depth, &mut rng, info)?)
        }
        "unet-resnet34" | "unet-resnet50" => {
            let depth = if m.name == "unet-resnet34" {
                ResNetDepth::R34
            } else {
                ResNetDepth::R50
            };
            let size = (cfg.data.height, cfg.data.width);
            Box::new(UnetTask::new(depth, size, m.max_depth, &mut rng, info)?)
        }
        "pix2pix" => Box::new(super::pix2pix_task::Pix2PixTask::new(
            (cfg.data.height, cfg.data.width),
            cfg.train.lr,
            m.max_depth,
            &mut rng,
            info,
        )?),
        "multiscale" => Box::new(super::multiscale_task::MultiScaleTask::new(
            (cfg.data.height, cfg.data.width),
            &m.variant,
            m.max_depth,
            &mut rng,
            info,
        )?),
        "style-transfer" => Box::new(super::style_transfer_task::StyleTransferTask::new(
            (cfg.data.height, cfg.data.width),
            &m.variant,
            &m.teacher,
            m.max_depth,
            &mut rng,
            info,
        )?),
        "cyclegan" => Box::new(
            super::cyclegan_task::CycleGanTask::new(
                (cfg.data.height, cfg.data.width),
                cfg.train.lr,
                m.max_depth,
                &mut rng,
                info,
            )?
            .with_cycle_weights(m.lambda_a, m.lambda_b)?,
        ),
        other => {
            let names: Vec<&str> = MODELS.iter().map(|(n, _)| *n).collect();
            return Err(Error::invalid(
                "model",
                format!(
                    "unknown model {other:?}; known models: {}",
                    names.join(", ")
                ),
            ));
        }
    };
    if !m.weights.is_empty() {
        load_weights(task.module(), &m.weights, &m.name)?;
    }
    if m.refine {
        task = Box::new(super::refined::refined(
            task,
            RefineOptions::default(),
            transcg_prep(m),
        ));
    }
    if m.align && !RELATIVE_MODELS.contains(&m.name.as_str()) {
        return Ok(Box::new(super::aligned::aligned(task, info.eval.max_depth)));
    }
    Ok(task)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// After `init_output` a fresh FastDepth (training mode, so its head BatchNorm normalises
    /// over the batch) predicts depths spread like the training depth: mean ≈ μ and
    /// std ≈ σ (a little below, where the final ReLU clips the tail under zero).
    #[test]
    fn fastdepth_output_starts_with_the_depth_statistics() {
        let mut rng = Rng::seed(3);
        let mut task = FastDepthTask {
            net: FastDepth::new(&mut rng).unwrap(),
            eval: EvalOptions::default(),
        };
        let (mean, std) = (20.0f32, 8.0f32);
        task.init_output(DepthStats { mean, std }).unwrap();
        let x = Tensor::<f32>::rand_uniform(&[2, 3, 64, 64], 0.0, 1.0, &mut rng);
        let y = task.net.forward(&Var::constant(x)).unwrap().value().clone();
        let v = y.data();
        let m = v.iter().map(|&a| a as f64).sum::<f64>() / v.len() as f64;
        let s = (v.iter().map(|&a| (a as f64 - m).powi(2)).sum::<f64>() / v.len() as f64).sqrt();
        assert!(
            (m - mean as f64).abs() < 0.05 * mean as f64,
            "output mean {m}, want ≈ {mean}"
        );
        assert!(
            s > 0.85 * std as f64 && s < 1.05 * std as f64,
            "output std {s}, want ≈ {std}"
        );
    }
}
