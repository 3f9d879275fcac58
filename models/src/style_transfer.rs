//! Seed 002's style-transfer CNN: one encoder–decoder architecture used twice, first as a depth
//! auto-encoder (depth image in, depth image out; the paper's eqs. 9–10), then as the transfer
//! network (RGB in, depth image out; eqs. 11–13) whose decoder starts from the auto-encoder's.
//!
//! The seed describes the architecture in words only (stride-2 convolutions down to a minimal
//! middle layer, transposed convolutions up to **twice** the output size, then a stride-2
//! convolution against checkerboarding, one output channel) and no code is public, so the layer
//! table is ours: docs/models/style_transfer.md, with the parameter count.
//!
//! Both networks take three channels (the auto-encoder reads the one-channel depth image
//! repeated, as the paper duplicates its grayscale output into RGB), so the auto-encoder's
//! encoder can also encode RGB images, as its feature term (eq. 10) needs. State names:
//! `encoder.{i}`, `decoder.{i}` (our choice).

use fathom_autograd::Var;
use fathom_nn::layers::{Activation, BatchNorm2d, Conv2d, ConvTranspose2d, Sequential};
use fathom_nn::{Forward, Module};
use fathom_tensor::ops::nn::{Conv2dOptions, ConvTranspose2dOptions};
use fathom_tensor::{ensure, Result, Rng};

use crate::cyclegan::ResnetBlock;
use crate::pix2pix::GanNorm;

/// Channels of the four stride-2 encoder stages.
pub const ENCODER_CHANNELS: [usize; 4] = [32, 64, 128, 256];

/// Residual blocks at the middle layer.
pub const MIDDLE_BLOCKS: usize = 2;

/// Input sides must be multiples of this (four halvings) …
pub const SIDE_MULTIPLE: usize = 16;

/// … and at least this (the middle layer's residual blocks pad by reflection, which needs two
/// pixels).
pub const MIN_SIDE: usize = 32;

/// The encoder–decoder of the style-transfer CNN (both the auto-encoder and the transfer
/// network are one of these).
pub struct StyleTransferNet {
    /// Four × [conv 3×3 stride 2, BN, ReLU] (3 → 32 → 64 → 128 → 256), then
    /// [`MIDDLE_BLOCKS`] residual blocks at 256 channels: the "minimal features" at H/16.
    pub encoder: Sequential,
    /// Three × [ConvT 4×4 stride 2, BN, ReLU] (256 → 128 → 64 → 32, up to H/2), two ×
    /// [ConvT 4×4 stride 2, ReLU] (32 → 16 → 16, up to 2H), conv 3×3 stride 2 (16 → 1, back to
    /// H), linear: the depth image in [−1, 1] (not clamped).
    pub decoder: Sequential,
}

fn conv(c_in: usize, c_out: usize, stride: usize, bias: bool, rng: &mut Rng) -> Conv2d {
    let o = Conv2dOptions::new().stride(stride).padding(1);
    Conv2d::new(c_in, c_out, 3, o, bias, rng)
}

fn up(c_in: usize, c_out: usize, bias: bool, rng: &mut Rng) -> ConvTranspose2d {
    let o = ConvTranspose2dOptions::new().stride(2).padding(1);
    ConvTranspose2d::new(c_in, c_out, 4, o, bias, rng)
}

impl StyleTransferNet {
    /// A randomly initialised network (PyTorch's default initialisation; the residual blocks
    /// as CycleGAN's, with batch norm).
    pub fn new(rng: &mut Rng) -> Self {
        let mut encoder = Sequential::new();
        let mut c = 3;
        for &c_out in &ENCODER_CHANNELS {
            encoder = encoder
                .push(conv(c, c_out, 2, false, rng))
                .push(BatchNorm2d::new(c_out))
                .push(Activation::Relu);
            c = c_out;
        }
        for _ in 0..MIDDLE_BLOCKS {
            encoder = encoder.push(ResnetBlock::new(c, GanNorm::Batch, None, rng));
        }
        let mut decoder = Sequential::new();
        for _ in 0..3 {
            decoder = decoder
                .push(up(c, c / 2, false, rng))
                .push(BatchNorm2d::new(c / 2))
                .push(Activation::Relu);
            c /= 2;
        }
        decoder = decoder
            .push(up(c, 16, true, rng))
            .push(Activation::Relu)
            .push(up(16, 16, true, rng))
            .push(Activation::Relu)
            .push(conv(16, 1, 2, true, rng));
        StyleTransferNet { encoder, decoder }
    }

    /// An error unless `x` is `N×3×H×W` with both sides multiples of [`SIDE_MULTIPLE`] and at
    /// least [`MIN_SIDE`].
    pub fn check_input(shape: &[usize]) -> Result<()> {
        ensure!(
            shape.len() == 4 && shape[1] == 3,
            "StyleTransferNet",
            "input must be N×3×H×W, got {shape:?}"
        );
        let (h, w) = (shape[2], shape[3]);
        ensure!(
            h % SIDE_MULTIPLE == 0 && w % SIDE_MULTIPLE == 0 && h >= MIN_SIDE && w >= MIN_SIDE,
            "StyleTransferNet",
            "input {h}×{w}: both sides must be multiples of {SIDE_MULTIPLE} and at least {MIN_SIDE}"
        );
        Ok(())
    }

    /// The middle-layer features `f(x)` of eqs. 10 and 13: `N×256×H/16×W/16`.
    pub fn encode(&self, x: &Var<f32>) -> Result<Var<f32>> {
        Self::check_input(x.shape())?;
        self.encoder.forward(x)
    }

    /// The depth image (`N×1×H×W`) from middle-layer features.
    pub fn decode(&self, features: &Var<f32>) -> Result<Var<f32>> {
        self.decoder.forward(features)
    }
}

impl Module for StyleTransferNet {
    fn children(&self, f: &mut dyn FnMut(&str, &dyn Module)) {
        f("encoder", &self.encoder);
        f("decoder", &self.decoder);
    }
}

impl Forward for StyleTransferNet {
    fn forward(&self, x: &Var<f32>) -> Result<Var<f32>> {
        self.decode(&self.encode(x)?)
    }
}
