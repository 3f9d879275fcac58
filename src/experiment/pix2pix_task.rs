//! Pix2Pix (seed 002's first network) as a task: the U-Net generator turns the RGB image into an
//! 8-bit-style depth image, the PatchGAN judges (image, depth image) pairs, and each training
//! step is the original repository's `optimize_parameters` — the discriminator's update, then the
//! generator's with the discriminator frozen — through the trainer's custom step, with both Adam
//! optimizers' state in the resumable checkpoint.
//!
//! Choices of ours where the paper and the original are silent, each in a doc comment: the depth
//! image's encoding and the far value for invalid pixels ([`depth_image`]), the generator's depth
//! for inputs smaller than 256 ([`generator_levels`]).

use fathom_autograd::{Grads, Var};
use fathom_data::Batch;
use fathom_models::pix2pix::{GanNorm, NLayerDiscriminator, UnetGenerator};
use fathom_nn::loss::gan::{gan_loss, GanMode};
use fathom_nn::metrics::EvalOptions;
use fathom_nn::optim::{Adam, Optimizer};
use fathom_nn::{named_parameters, set_trainable, Forward, Module};
use fathom_tensor::{Error, Result, Rng, Tensor};

use super::data::DataInfo;
use super::gan_common::{
    depth_from_image, depth_image, gan_adam, image_in_unit_range, load_optimizers_state,
    no_single_loss, optimizers_state,
};
use crate::train::{LossOutput, StepOutcome, Task};

/// pix2pix's `--lambda_L1`.
pub const LAMBDA_L1: f64 = 100.0;

/// The generator's levels for an `h × w` input **[ours below 256]**: `unet_256`'s 8 where both
/// sides are multiples of 256, else the most levels L for which both sides are multiples of 2^L
/// (`unet_128`'s 7 at 128); at least 5, so both sides must be multiples of 32.
pub fn generator_levels(h: usize, w: usize) -> Result<usize> {
    let fits = |l: usize| h % (1 << l) == 0 && w % (1 << l) == 0;
    let levels = (5..=8).rev().find(|&l| fits(l));
    levels.ok_or_else(|| {
        Error::invalid(
            "pix2pix",
            format!("input {h}×{w}: both sides must be multiples of 32 (five U-Net levels)"),
        )
    })
}

/// The generator and the discriminator as one module (`netG.…`, `netD.…`), so the trainer's
/// checkpoints hold both.
pub struct Pix2PixNets {
    /// `netG`: `UnetGenerator`, 3 → 3 channels.
    pub g: UnetGenerator,
    /// `netD`: the PatchGAN on the image and the depth image (6 channels).
    pub d: NLayerDiscriminator,
}

impl Module for Pix2PixNets {
    fn children(&self, f: &mut dyn FnMut(&str, &dyn Module)) {
        f("netG", &self.g);
        f("netD", &self.d);
    }
}

/// Pix2Pix trained on (RGB, depth) pairs as the original trains its (A, B) pairs.
pub struct Pix2PixTask {
    nets: Pix2PixNets,
    opt_g: Adam<f32>,
    opt_d: Adam<f32>,
    /// The rate both optimizers start at (the trainer's `lr_scale` multiplies it).
    lr: f64,
    max_depth: f32,
    eval: EvalOptions,
}

impl Pix2PixTask {
    /// A randomly initialised Pix2Pix (`init_type normal 0.02`) for `h × w` inputs, both
    /// optimizers at `lr` (pix2pix: 2e-4), depth images spanning `0..max_depth` metres (0 = the
    /// data's maximum depth).
    pub fn new(
        (h, w): (usize, usize),
        lr: f64,
        max_depth: f64,
        rng: &mut Rng,
        info: &DataInfo,
    ) -> Result<Self> {
        let levels = generator_levels(h, w)?;
        let g = UnetGenerator::new(3, 3, levels, 64, GanNorm::Batch, true, rng)?;
        let d = NLayerDiscriminator::patch_gan(6, GanNorm::Batch, rng);
        let params = |m: &dyn Module| named_parameters(m).into_iter().map(|(_, p)| p).collect();
        Ok(Pix2PixTask {
            opt_g: gan_adam(params(&g), lr),
            opt_d: gan_adam(params(&d), lr),
            nets: Pix2PixNets { g, d },
            lr,
            max_depth: info.model_max_depth(max_depth)? as f32,
            eval: info.eval.clone(),
        })
    }

    /// One step of the original's `optimize_parameters` at `lr_scale` × the base rate.
    fn gan_step(&mut self, batch: &Batch, lr_scale: f64) -> Result<StepOutcome> {
        let lr = self.lr * lr_scale;
        for opt in [&mut self.opt_g, &mut self.opt_d] {
            opt.set_lr(lr);
        }
        let (g, d) = (&self.nets.g, &self.nets.d);
        let a = Var::constant(image_in_unit_range(batch));
        let b = Var::constant(depth_image(batch, self.max_depth)?);
        let fake = g.forward(&a)?;
        // The discriminator: ½ [GAN(D(A, G(A)), fake) + GAN(D(A, B), real)], G(A) detached.
        set_trainable(d, "", true);
        let fake_pair = Var::concat(&[&a, &Var::constant(fake.value().clone())], 1)?;
        let real_pair = Var::concat(&[&a, &b], 1)?;
        let d_fake = gan_loss(&d.forward(&fake_pair)?, false, GanMode::Vanilla)?;
        let d_real = gan_loss(&d.forward(&real_pair)?, true, GanMode::Vanilla)?;
        let loss_d = d_fake.add(&d_real)?.mul_scalar(0.5);
        self.opt_d.step(&loss_d.backward()?)?;
        // The generator, the discriminator's parameters frozen (`set_requires_grad(netD, False)`):
        // GAN(D(A, G(A)), real) + λ·mean |G(A) − B|.
        set_trainable(d, "", false);
        let generator_step = || -> Result<(Grads<f32>, [f64; 3])> {
            let g_gan = gan_loss(
                &d.forward(&Var::concat(&[&a, &fake], 1)?)?,
                true,
                GanMode::Vanilla,
            )?;
            let g_l1 = fake.sub(&b)?.abs().mean_all().mul_scalar(LAMBDA_L1 as f32);
            let loss_g = g_gan.add(&g_l1)?;
            let parts = [&loss_d, &g_gan, &g_l1].map(|v| v.value().data()[0] as f64);
            Ok((loss_g.backward()?, parts))
        };
        let result = generator_step();
        set_trainable(d, "", true);
        let (grads, [loss_d, g_gan, g_l1]) = result?;
        self.opt_g.step(&grads)?;
        Ok(StepOutcome {
            loss: g_gan + g_l1,
            parts: vec![
                ("d_loss".into(), loss_d),
                ("g_gan".into(), g_gan),
                ("g_l1".into(), g_l1),
            ],
        })
    }
}

impl Task for Pix2PixTask {
    fn name(&self) -> String {
        "pix2pix".into()
    }
    fn module(&self) -> &dyn Module<f32> {
        &self.nets
    }
    /// Not used: [`Task::custom_step`] trains both networks.
    fn loss(&mut self, _batch: &Batch) -> Result<LossOutput> {
        Err(no_single_loss("pix2pix"))
    }
    /// Metres: the mean of the generator's three channels mapped back from [−1, 1].
    fn predict(&self, batch: &Batch) -> Result<Tensor<f32>> {
        let a = Var::constant(image_in_unit_range(batch));
        depth_from_image(self.nets.g.forward(&a)?.value(), self.max_depth)
    }
    fn eval_options(&self) -> EvalOptions {
        self.eval.clone()
    }
    fn custom_step(
        &mut self,
        batch: &Batch,
        _step: u64,
        lr_scale: f64,
    ) -> Option<Result<StepOutcome>> {
        Some(self.gan_step(batch, lr_scale))
    }
    /// Both Adam optimizers: `g.…` and `d.…`.
    fn training_state(&self) -> Vec<(String, Tensor<f32>)> {
        optimizers_state(&self.opt_g, &self.opt_d)
    }
    fn load_training_state(&mut self, state: &[(String, Tensor<f32>)]) -> Result<()> {
        load_optimizers_state("pix2pix", &mut self.opt_g, &mut self.opt_d, state, &[])
    }
}
