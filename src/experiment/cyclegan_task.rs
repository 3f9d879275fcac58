//! CycleGAN (seed 002's second network) as a task: generator G_A turns the RGB image (domain A)
//! into a depth image (domain B), G_B turns depth images back into RGB, the PatchGANs D_A and
//! D_B judge domain B and A, and each training step is the original repository's
//! `optimize_parameters` — both generators' update with the discriminators frozen, then both
//! discriminators' on fakes drawn through the 50-image pools — with both Adam optimizers and
//! both pools in the resumable checkpoint.
//!
//! Choices of ours where the paper and the original are silent: the depth image's encoding
//! ([`depth_image`], Pix2Pix's); B is each batch's own depth images (the data are
//! paired; the original's unaligned loader would draw B at random).

use fathom_autograd::{Grads, Var};
use fathom_data::Batch;
use fathom_models::cyclegan::ResnetGenerator;
use fathom_models::pix2pix::{GanNorm, NLayerDiscriminator};
use fathom_nn::loss::gan::{cycle_loss, gan_loss, identity_loss, GanMode};
use fathom_nn::metrics::EvalOptions;
use fathom_nn::optim::{Adam, Optimizer};
use fathom_nn::{named_parameters, set_trainable, Forward, Module, Param};
use fathom_tensor::{ensure, Error, Result, Rng, Tensor};

use super::data::DataInfo;
use super::gan_common::{
    depth_from_image, depth_image, gan_adam, image_in_unit_range, load_optimizers_state,
    no_single_loss, optimizers_state,
};
use super::image_pool::ImagePool;
use crate::train::{LossOutput, StepOutcome, Task};

/// CycleGAN's default `--lambda_A`, `--lambda_B` (cycle weights; `model.lambda_a`,
/// `model.lambda_b` set others, seed 002's Table 2) and `--lambda_identity`.
pub const LAMBDA_A: f64 = 10.0;
/// See [`LAMBDA_A`].
pub const LAMBDA_B: f64 = 10.0;
/// See [`LAMBDA_A`]: the identity terms weigh `λ_idt · λ`.
pub const LAMBDA_IDENTITY: f64 = 0.5;
/// CycleGAN's `--pool_size`.
pub const POOL_SIZE: usize = 50;

/// A step's named loss values (logged to `metrics.csv`).
type Parts = Vec<(String, f64)>;

/// The four networks as one module (`netG_A`, `netG_B`, `netD_A`, `netD_B`, the original's
/// names), so the trainer's checkpoints hold all of them.
pub struct CycleGanNets {
    /// A → B (RGB → depth image).
    pub g_a: ResnetGenerator,
    /// B → A.
    pub g_b: ResnetGenerator,
    /// Judges domain B (real depth images against G_A's).
    pub d_a: NLayerDiscriminator,
    /// Judges domain A.
    pub d_b: NLayerDiscriminator,
}

impl Module for CycleGanNets {
    fn children(&self, f: &mut dyn FnMut(&str, &dyn Module)) {
        f("netG_A", &self.g_a);
        f("netG_B", &self.g_b);
        f("netD_A", &self.d_a);
        f("netD_B", &self.d_b);
    }
}

/// CycleGAN trained on (RGB, depth image) batches.
pub struct CycleGanTask {
    nets: CycleGanNets,
    opt_g: Adam<f32>,
    opt_d: Adam<f32>,
    pool_a: ImagePool,
    pool_b: ImagePool,
    lr: f64,
    /// The cycle weights (λ_A, λ_B).
    lambda: (f64, f64),
    max_depth: f32,
    eval: EvalOptions,
}

fn params(ms: &[&dyn Module]) -> Vec<Param<f32>> {
    ms.iter()
        .flat_map(|m| named_parameters(*m).into_iter().map(|(_, p)| p))
        .collect()
}

impl CycleGanTask {
    /// CycleGAN's defaults (`resnet_9blocks` generators, instance-norm PatchGANs, `init_type
    /// normal 0.02`) for `h × w` inputs (multiples of 4), both optimizers at `lr` (2e-4), depth
    /// images spanning `0..max_depth` metres (0 = the data's maximum depth).
    pub fn new(
        (h, w): (usize, usize),
        lr: f64,
        max_depth: f64,
        rng: &mut Rng,
        info: &DataInfo,
    ) -> Result<Self> {
        ensure!(
            h % 4 == 0 && w % 4 == 0 && h >= 8 && w >= 8,
            "cyclegan",
            "input {h}×{w}: both sides must be multiples of 4 and at least 8"
        );
        let nets = CycleGanNets {
            g_a: ResnetGenerator::resnet_9blocks(3, 3, rng),
            g_b: ResnetGenerator::resnet_9blocks(3, 3, rng),
            d_a: NLayerDiscriminator::patch_gan(3, GanNorm::Instance, rng),
            d_b: NLayerDiscriminator::patch_gan(3, GanNorm::Instance, rng),
        };
        let (sa, sb) = (rng.next_u64(), rng.next_u64());
        Ok(CycleGanTask {
            opt_g: gan_adam(params(&[&nets.g_a, &nets.g_b]), lr),
            opt_d: gan_adam(params(&[&nets.d_a, &nets.d_b]), lr),
            nets,
            pool_a: ImagePool::new(POOL_SIZE, sa),
            pool_b: ImagePool::new(POOL_SIZE, sb),
            lr,
            lambda: (LAMBDA_A, LAMBDA_B),
            max_depth: info.model_max_depth(max_depth)? as f32,
            eval: info.eval.clone(),
        })
    }

    /// Cycle weights λ_A (X → Y → X) and λ_B (Y → X → Y) instead of [`LAMBDA_A`], [`LAMBDA_B`];
    /// the identity terms follow them (`λ_idt · λ`, as in the original). An error unless both
    /// are finite and non-negative.
    pub fn with_cycle_weights(mut self, lambda_a: f64, lambda_b: f64) -> Result<Self> {
        ensure!(
            [lambda_a, lambda_b].iter().all(|l| l.is_finite() && *l >= 0.0),
            "cyclegan",
            "model.lambda_a and model.lambda_b must be finite and non-negative, got {lambda_a} and {lambda_b}"
        );
        self.lambda = (lambda_a, lambda_b);
        Ok(self)
    }

    /// The cycle weights (λ_A, λ_B).
    pub fn cycle_weights(&self) -> (f64, f64) {
        self.lambda
    }

    /// Pools of `size` images instead of [`POOL_SIZE`] (the original's `--pool_size`), freshly
    /// emptied.
    pub fn with_pool_size(mut self, size: usize, seed: u64) -> Self {
        self.pool_a = ImagePool::new(size, seed);
        self.pool_b = ImagePool::new(size, seed ^ 1);
        self
    }

    /// One step of the original's `optimize_parameters` at `lr_scale` × the base rate.
    fn gan_step(&mut self, batch: &Batch, lr_scale: f64) -> Result<StepOutcome> {
        let lr = self.lr * lr_scale;
        for opt in [&mut self.opt_g, &mut self.opt_d] {
            opt.set_lr(lr);
        }
        let n = &self.nets;
        let real_a = Var::constant(image_in_unit_range(batch));
        let real_b = Var::constant(depth_image(batch, self.max_depth)?);
        let fake_b = n.g_a.forward(&real_a)?;
        let rec_a = n.g_b.forward(&fake_b)?;
        let fake_a = n.g_b.forward(&real_b)?;
        let rec_b = n.g_a.forward(&fake_a)?;
        // The generators, the discriminators frozen: LSGAN terms, cycle and identity terms.
        set_trainable(&n.d_a, "", false);
        set_trainable(&n.d_b, "", false);
        let generators = || -> Result<(Grads<f32>, f64, Parts)> {
            let idt_a = identity_loss(
                &n.g_a.forward(&real_b)?,
                &real_b,
                self.lambda.1 * LAMBDA_IDENTITY,
            )?;
            let idt_b = identity_loss(
                &n.g_b.forward(&real_a)?,
                &real_a,
                self.lambda.0 * LAMBDA_IDENTITY,
            )?;
            let g_a = gan_loss(&n.d_a.forward(&fake_b)?, true, GanMode::Lsgan)?;
            let g_b = gan_loss(&n.d_b.forward(&fake_a)?, true, GanMode::Lsgan)?;
            let cyc_a = cycle_loss(&rec_a, &real_a, self.lambda.0)?;
            let cyc_b = cycle_loss(&rec_b, &real_b, self.lambda.1)?;
            let total = g_a
                .add(&g_b)?
                .add(&cyc_a)?
                .add(&cyc_b)?
                .add(&idt_a)?
                .add(&idt_b)?;
            let parts = [
                ("g_a", &g_a),
                ("g_b", &g_b),
                ("cycle_a", &cyc_a),
                ("cycle_b", &cyc_b),
                ("idt_a", &idt_a),
                ("idt_b", &idt_b),
                ("g_loss", &total),
            ]
            .map(|(k, v)| (k.to_string(), v.value().data()[0] as f64))
            .to_vec();
            let value = total.value().data()[0] as f64;
            Ok((total.backward()?, value, parts))
        };
        let result = generators();
        set_trainable(&n.d_a, "", true);
        set_trainable(&n.d_b, "", true);
        let (grads, loss, mut parts) = result?;
        self.opt_g.step(&grads)?;
        // The discriminators on real images and pooled, detached fakes: ½ (real + fake) each.
        let pooled_b = Var::constant(self.pool_b.query(fake_b.value())?);
        let pooled_a = Var::constant(self.pool_a.query(fake_a.value())?);
        let n = &self.nets;
        let d_loss = |d: &NLayerDiscriminator, real: &Var<f32>, fake: &Var<f32>| {
            let r = gan_loss(&d.forward(real)?, true, GanMode::Lsgan)?;
            let f = gan_loss(&d.forward(fake)?, false, GanMode::Lsgan)?;
            Ok::<_, Error>(r.add(&f)?.mul_scalar(0.5))
        };
        let d_a = d_loss(&n.d_a, &real_b, &pooled_b)?;
        let d_b = d_loss(&n.d_b, &real_a, &pooled_a)?;
        parts.push(("d_a".into(), d_a.value().data()[0] as f64));
        parts.push(("d_b".into(), d_b.value().data()[0] as f64));
        // D_A's and D_B's losses touch disjoint parameters: one backward of their sum gives
        // each its own gradient, as the original's two backward passes do.
        self.opt_d.step(&d_a.add(&d_b)?.backward()?)?;
        Ok(StepOutcome { loss, parts })
    }
}

impl Task for CycleGanTask {
    fn name(&self) -> String {
        "cyclegan".into()
    }
    fn module(&self) -> &dyn Module<f32> {
        &self.nets
    }
    /// Not used: [`Task::custom_step`] trains all four networks.
    fn loss(&mut self, _batch: &Batch) -> Result<LossOutput> {
        Err(no_single_loss("cyclegan"))
    }
    /// Metres: the mean of G_A's three channels mapped back from [−1, 1].
    fn predict(&self, batch: &Batch) -> Result<Tensor<f32>> {
        let a = Var::constant(image_in_unit_range(batch));
        depth_from_image(self.nets.g_a.forward(&a)?.value(), self.max_depth)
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
    /// Both Adam optimizers (`g.…`, `d.…`) and both pools (`pool_a.…`, `pool_b.…`).
    fn training_state(&self) -> Vec<(String, Tensor<f32>)> {
        let mut s = optimizers_state(&self.opt_g, &self.opt_d);
        s.extend(self.pool_a.state("pool_a."));
        s.extend(self.pool_b.state("pool_b."));
        s
    }
    fn load_training_state(&mut self, state: &[(String, Tensor<f32>)]) -> Result<()> {
        let pools = ["pool_a.", "pool_b."];
        load_optimizers_state("cyclegan", &mut self.opt_g, &mut self.opt_d, state, &pools)?;
        self.pool_a.load_state("pool_a.", state)?;
        self.pool_b.load_state("pool_b.", state)
    }
}
