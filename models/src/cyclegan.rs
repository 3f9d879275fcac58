//! CycleGAN's generator (seed 002's second baseline), `resnet_9blocks` as the original
//! CycleGAN-and-pix2pix repository builds it (`ResnetGenerator` in `models/networks.py`):
//! reflection-padded 7×7 convs at both ends, two stride-2 convs down, residual blocks at a
//! quarter of the size, two transposed convs up, Tanh. Its discriminators are the PatchGAN of
//! [`crate::pix2pix`] on 3 channels with instance norm. Layer table and counts:
//! docs/models/gan_nets.md (CycleGAN section); state names are the original `state_dict` keys
//! (`model.1.weight`, `model.10.conv_block.1.weight`, …).

use fathom_autograd::Var;
use fathom_nn::layers::{Activation, Dropout, Sequential, Spatial};
use fathom_nn::{Forward, Module};
use fathom_tensor::{ensure, PadMode, Result, Rng};

use crate::pix2pix::{gan_conv, gan_conv_transpose, GanNorm};

/// `nn.ReflectionPad2d(p)`.
fn reflect(p: usize) -> Spatial {
    Spatial::Pad2d([p; 4], PadMode::Reflect)
}

/// `ResnetBlock(dim, padding_type='reflect', use_dropout)`: `x + conv_block(x)` with
/// `conv_block` = reflect-pad 1, conv 3×3, norm, ReLU, (Dropout 0.5), reflect-pad 1, conv 3×3,
/// norm — no activation after the sum.
pub struct ResnetBlock {
    /// `conv_block.{i}`.
    pub conv_block: Sequential,
}

impl ResnetBlock {
    /// A block of `dim` channels; `dropout` is the seed of its dropout layer, if it has one.
    pub fn new(dim: usize, norm: GanNorm, dropout: Option<u64>, rng: &mut Rng) -> Self {
        let bias = norm.conv_bias();
        let mut b = Sequential::new()
            .push(reflect(1))
            .push(gan_conv(dim, dim, 3, 1, 0, bias, rng))
            .push_boxed(norm.layer(dim, rng))
            .push(Activation::Relu);
        if let Some(seed) = dropout {
            b = b.push(Dropout::new(0.5, seed));
        }
        b = b
            .push(reflect(1))
            .push(gan_conv(dim, dim, 3, 1, 0, bias, rng))
            .push_boxed(norm.layer(dim, rng));
        ResnetBlock { conv_block: b }
    }
}

impl Module for ResnetBlock {
    fn children(&self, f: &mut dyn FnMut(&str, &dyn Module)) {
        f("conv_block", &self.conv_block);
    }
}

impl Forward for ResnetBlock {
    fn forward(&self, x: &Var<f32>) -> Result<Var<f32>> {
        x.add(&self.conv_block.forward(x)?)
    }
}

/// `ResnetGenerator(input_nc, output_nc, ngf, norm_layer, use_dropout, n_blocks)`, one
/// `Sequential` (`model.{i}`): reflect-pad 3, conv 7×7 (in→ngf), norm, ReLU; two × [conv 3×3
/// stride 2, norm, ReLU] doubling the channels; `n_blocks` [`ResnetBlock`]s at 4·ngf; two ×
/// [ConvT 3×3 stride 2 (output padding 1), norm, ReLU] halving them; reflect-pad 3, conv 7×7
/// (ngf→out, bias), Tanh. Input sides must be multiples of 4 (the two halvings and doublings
/// then give the input's size back) and at least 8 (the residual blocks' reflection padding
/// needs 2 pixels).
pub struct ResnetGenerator {
    /// `model.{i}`: the original's layer order.
    pub model: Sequential,
}

impl ResnetGenerator {
    /// The generator of `in_c` to `out_c` channels; `dropout` adds dropout 0.5 inside each
    /// residual block (CycleGAN trains with `--no_dropout`).
    pub fn new(
        in_c: usize,
        out_c: usize,
        ngf: usize,
        norm: GanNorm,
        dropout: bool,
        n_blocks: usize,
        rng: &mut Rng,
    ) -> Self {
        let bias = norm.conv_bias();
        let mut m = Sequential::new()
            .push(reflect(3))
            .push(gan_conv(in_c, ngf, 7, 1, 0, bias, rng))
            .push_boxed(norm.layer(ngf, rng))
            .push(Activation::Relu);
        for i in 0..2 {
            let c = ngf << i;
            m = m
                .push(gan_conv(c, 2 * c, 3, 2, 1, bias, rng))
                .push_boxed(norm.layer(2 * c, rng))
                .push(Activation::Relu);
        }
        for _ in 0..n_blocks {
            let seed = dropout.then(|| rng.next_u64());
            m = m.push(ResnetBlock::new(4 * ngf, norm, seed, rng));
        }
        for i in 0..2 {
            let c = (4 * ngf) >> i;
            m = m
                .push(gan_conv_transpose(c, c / 2, 3, 1, bias, rng))
                .push_boxed(norm.layer(c / 2, rng))
                .push(Activation::Relu);
        }
        m = m
            .push(reflect(3))
            .push(gan_conv(ngf, out_c, 7, 1, 0, true, rng))
            .push(Activation::Tanh);
        ResnetGenerator { model: m }
    }

    /// CycleGAN's `resnet_9blocks` (ngf 64, instance norm, no dropout) from `in_c` to `out_c`
    /// channels: 11,378,179 parameters for 3 → 3.
    pub fn resnet_9blocks(in_c: usize, out_c: usize, rng: &mut Rng) -> Self {
        Self::new(in_c, out_c, 64, GanNorm::Instance, false, 9, rng)
    }
}

impl Module for ResnetGenerator {
    fn children(&self, f: &mut dyn FnMut(&str, &dyn Module)) {
        f("model", &self.model);
    }
}

impl Forward for ResnetGenerator {
    fn forward(&self, x: &Var<f32>) -> Result<Var<f32>> {
        let s = x.shape();
        ensure!(
            s.len() == 4 && s[2] % 4 == 0 && s[3] % 4 == 0 && s[2] >= 8 && s[3] >= 8,
            "ResnetGenerator",
            "input must be N×C×H×W with H and W multiples of 4 and at least 8, got {s:?}"
        );
        self.model.forward(x)
    }
}
