//! Pix2Pix's networks (seed 002's first baseline), as the original CycleGAN-and-pix2pix
//! repository builds them (`models/networks.py`): the U-Net generator `unet_256` and the 70×70
//! PatchGAN discriminator (`NLayerDiscriminator`, `n_layers` 3). Layer tables, initialisation and
//! parameter counts: docs/models/gan_nets.md. State names are the original `state_dict` keys
//! (`model.model.1.model.3.…` for the generator's nested skip blocks, `model.0.weight` … for the
//! discriminator), so weights converted from a PyTorch checkpoint load strictly.

use fathom_autograd::Var;
use fathom_nn::init;
use fathom_nn::layers::{
    Activation, BatchNorm2d, Conv2d, ConvTranspose2d, Dropout, InstanceNorm2d, Sequential,
};
use fathom_nn::{Forward, Module};
use fathom_tensor::ops::nn::{Conv2dOptions, ConvTranspose2dOptions};
use fathom_tensor::{ensure, Result, Rng};

/// The normalisation layer of the GAN networks (`--norm`): `batch` is `BatchNorm2d` (affine,
/// running statistics), `instance` is `InstanceNorm2d` without affine parameters or running
/// statistics. Convolutions have a bias exactly when the norm is `instance` (the original's
/// `use_bias`).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum GanNorm {
    /// `nn.BatchNorm2d(c)` (pix2pix's default).
    Batch,
    /// `nn.InstanceNorm2d(c, affine=False)` (CycleGAN's default).
    Instance,
}

impl GanNorm {
    /// Whether the convolution before this norm has a bias.
    pub fn conv_bias(self) -> bool {
        self == GanNorm::Instance
    }

    /// The norm layer over `c` channels, BatchNorm's γ drawn from N(1, 0.02) (`init_weights`).
    pub fn layer(self, c: usize, rng: &mut Rng) -> Box<dyn Forward> {
        match self {
            GanNorm::Batch => {
                let bn = BatchNorm2d::new(c);
                bn.weight
                    .set(init::normal(&[c], 1.0, INIT_GAIN, rng))
                    .expect("γ of the norm's own shape");
                Box::new(bn)
            }
            GanNorm::Instance => Box::new(InstanceNorm2d::new(c, false)),
        }
    }
}

/// The standard deviation of the original's `init_type normal` (`init_gain` 0.02).
pub const INIT_GAIN: f64 = 0.02;

/// `nn.Conv2d(c_in, c_out, k, stride, padding)` initialised as `init_weights(normal, 0.02)`:
/// weights from N(0, 0.02), bias 0.
pub fn gan_conv(
    c_in: usize,
    c_out: usize,
    k: usize,
    stride: usize,
    padding: usize,
    bias: bool,
    rng: &mut Rng,
) -> Conv2d {
    let o = Conv2dOptions::new().stride(stride).padding(padding);
    let conv = Conv2d::new(c_in, c_out, k, o, bias, rng);
    gan_init(&conv.weight, conv.bias.as_ref(), rng);
    conv
}

/// `nn.ConvTranspose2d(c_in, c_out, 4, stride 2, padding 1)` initialised as [`gan_conv`].
pub fn gan_up_conv(c_in: usize, c_out: usize, bias: bool, rng: &mut Rng) -> ConvTranspose2d {
    gan_conv_transpose(c_in, c_out, 4, 0, bias, rng)
}

/// `nn.ConvTranspose2d(c_in, c_out, k, stride 2, padding 1, output_padding)` initialised as
/// [`gan_conv`]: doubles the size (k 4, or k 3 with output padding 1).
pub fn gan_conv_transpose(
    c_in: usize,
    c_out: usize,
    k: usize,
    output_padding: usize,
    bias: bool,
    rng: &mut Rng,
) -> ConvTranspose2d {
    let o = ConvTranspose2dOptions::new()
        .stride(2)
        .padding(1)
        .output_padding(output_padding);
    let conv = ConvTranspose2d::new(c_in, c_out, k, o, bias, rng);
    gan_init(&conv.weight, conv.bias.as_ref(), rng);
    conv
}

fn gan_init(w: &fathom_nn::Param<f32>, b: Option<&fathom_nn::Param<f32>>, rng: &mut Rng) {
    w.set(init::normal(&w.shape(), 0.0, INIT_GAIN, rng))
        .expect("the weight's own shape");
    if let Some(b) = b {
        b.set(fathom_tensor::Tensor::zeros(&b.shape()))
            .expect("the bias's own shape");
    }
}

/// Where a [`UnetSkipBlock`] sits in the generator.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Level {
    /// The input and output block: a bare conv down, ReLU → ConvT (with bias) → Tanh up, no skip.
    Outermost,
    /// A middle block: LeakyReLU → conv → norm down, ReLU → ConvT → norm (→ dropout) up.
    Middle,
    /// The bottleneck: no norm on the way down, its ConvT takes the down conv's channels.
    Innermost,
}

/// `UnetSkipConnectionBlock`: `cat[x, model(x)]` along the channels (the outermost block returns
/// `model(x)`), its `model` the down path, the inner block and the up path in one `Sequential`.
/// The original's down path starts with an in-place LeakyReLU, so its concatenation reads
/// `LeakyReLU(x)`, not `x`; the ReLU that starts the enclosing block's up path makes the two the
/// same, values and gradients (docs/models/gan_nets.md).
pub struct UnetSkipBlock {
    /// `model.{i}`: the original's layer order (module docs of [`UnetGenerator`]).
    pub model: Sequential,
    outermost: bool,
}

impl UnetSkipBlock {
    /// One block with `outer` channels outside and `inner` inside; `sub` is the block within
    /// (none for the innermost), `input` the channels it reads (`outer` except for the outermost).
    #[allow(clippy::too_many_arguments)]
    fn new(
        outer: usize,
        inner: usize,
        input: usize,
        sub: Option<UnetSkipBlock>,
        level: Level,
        norm: GanNorm,
        dropout: Option<u64>,
        rng: &mut Rng,
    ) -> Self {
        let bias = norm.conv_bias();
        let down = gan_conv(input, inner, 4, 2, 1, bias, rng);
        let mut m = Sequential::new();
        match level {
            Level::Outermost => {
                let up = gan_up_conv(inner * 2, outer, true, rng);
                m = m
                    .push(down)
                    .push(sub.expect("the outermost block wraps one"))
                    .push(Activation::Relu)
                    .push(up)
                    .push(Activation::Tanh);
            }
            Level::Innermost => {
                let up = gan_up_conv(inner, outer, bias, rng);
                m = m
                    .push(Activation::LeakyRelu(0.2))
                    .push(down)
                    .push(Activation::Relu)
                    .push(up)
                    .push_boxed(norm.layer(outer, rng));
            }
            Level::Middle => {
                let down_norm = norm.layer(inner, rng);
                let up = gan_up_conv(inner * 2, outer, bias, rng);
                m = m
                    .push(Activation::LeakyRelu(0.2))
                    .push(down)
                    .push_boxed(down_norm)
                    .push(sub.expect("a middle block wraps one"))
                    .push(Activation::Relu)
                    .push(up)
                    .push_boxed(norm.layer(outer, rng));
                if let Some(seed) = dropout {
                    m = m.push(Dropout::new(0.5, seed));
                }
            }
        }
        UnetSkipBlock {
            model: m,
            outermost: level == Level::Outermost,
        }
    }
}

impl Module for UnetSkipBlock {
    fn children(&self, f: &mut dyn FnMut(&str, &dyn Module)) {
        f("model", &self.model);
    }
}

impl Forward for UnetSkipBlock {
    fn forward(&self, x: &Var<f32>) -> Result<Var<f32>> {
        let y = self.model.forward(x)?;
        if self.outermost {
            Ok(y)
        } else {
            Var::concat(&[x, &y], 1)
        }
    }
}

/// `UnetGenerator(input_nc, output_nc, num_downs, ngf, norm_layer, use_dropout)`: `num_downs`
/// stride-2 levels (8 for `unet_256`: a 256×256 input reaches 1×1 at the bottleneck), built
/// from the innermost block out. Channels from the outside in: ngf, 2·ngf, 4·ngf, then 8·ngf for
/// the remaining `num_downs − 4` levels, of which the `num_downs − 5` below the 8·ngf entry have
/// dropout 0.5 after their up-norm when `dropout` is on. Input sides must be multiples of
/// 2^`num_downs`. Output through Tanh, in (−1, 1).
pub struct UnetGenerator {
    /// The outermost skip block (`model.model.…`).
    pub model: UnetSkipBlock,
    num_downs: usize,
}

impl UnetGenerator {
    /// The generator of `in_c` to `out_c` channels. `dropout` enables the middle blocks'
    /// dropout (pix2pix's default; CycleGAN's `--no_dropout` turns it off).
    pub fn new(
        in_c: usize,
        out_c: usize,
        num_downs: usize,
        ngf: usize,
        norm: GanNorm,
        dropout: bool,
        rng: &mut Rng,
    ) -> Result<Self> {
        ensure!(
            num_downs >= 5,
            "UnetGenerator",
            "num_downs must be at least 5 (unet_128 has 7, unet_256 has 8), got {num_downs}"
        );
        // The original builds the innermost block first and draws each block's weights in that
        // order; the order here is the same, so one seed gives one network.
        let mut block = UnetSkipBlock::new(
            ngf * 8,
            ngf * 8,
            ngf * 8,
            None,
            Level::Innermost,
            norm,
            None,
            rng,
        );
        for i in 0..num_downs - 5 {
            let seed = dropout.then(|| rng.next_u64() ^ i as u64);
            block = UnetSkipBlock::new(
                ngf * 8,
                ngf * 8,
                ngf * 8,
                Some(block),
                Level::Middle,
                norm,
                seed,
                rng,
            );
        }
        for (outer, inner) in [(ngf * 4, ngf * 8), (ngf * 2, ngf * 4), (ngf, ngf * 2)] {
            block = UnetSkipBlock::new(
                outer,
                inner,
                outer,
                Some(block),
                Level::Middle,
                norm,
                None,
                rng,
            );
        }
        let model = UnetSkipBlock::new(
            out_c,
            ngf,
            in_c,
            Some(block),
            Level::Outermost,
            norm,
            None,
            rng,
        );
        Ok(UnetGenerator { model, num_downs })
    }

    /// pix2pix's `unet_256` (8 levels, ngf 64, BatchNorm, dropout) from `in_c` to `out_c`
    /// channels: 54,413,955 parameters for 3 → 3, 54,409,857 for 3 → 1.
    pub fn unet_256(in_c: usize, out_c: usize, rng: &mut Rng) -> Self {
        Self::new(in_c, out_c, 8, 64, GanNorm::Batch, true, rng).expect("8 levels")
    }
}

impl Module for UnetGenerator {
    fn children(&self, f: &mut dyn FnMut(&str, &dyn Module)) {
        f("model", &self.model);
    }
}

impl Forward for UnetGenerator {
    fn forward(&self, x: &Var<f32>) -> Result<Var<f32>> {
        let s = x.shape();
        let m = 1usize << self.num_downs;
        ensure!(
            s.len() == 4 && s[2] % m == 0 && s[3] % m == 0,
            "UnetGenerator",
            "input must be N×C×H×W with H and W multiples of {m} ({} levels), got {s:?}",
            self.num_downs
        );
        self.model.forward(x)
    }
}

/// `NLayerDiscriminator(input_nc, ndf, n_layers, norm_layer)`, the PatchGAN: conv 4×4 stride 2
/// (bias, no norm) → LeakyReLU(0.2), then `n_layers − 1` stride-2 and one stride-1 conv → norm →
/// LeakyReLU(0.2) with the channels doubling up to 8·ndf, then a 4×4 conv to one logit per
/// patch (no sigmoid). With `n_layers` 3 each logit sees a 70×70 patch; a 256×256 input gives
/// 30×30 logits.
pub struct NLayerDiscriminator {
    /// `model.{i}`: the original's layer order.
    pub model: Sequential,
}

impl NLayerDiscriminator {
    /// The discriminator of `in_c` input channels (pix2pix: 6, the input and the output
    /// image concatenated; CycleGAN: 3).
    pub fn new(in_c: usize, ndf: usize, n_layers: usize, norm: GanNorm, rng: &mut Rng) -> Self {
        let bias = norm.conv_bias();
        let mut m = Sequential::new()
            .push(gan_conv(in_c, ndf, 4, 2, 1, true, rng))
            .push(Activation::LeakyRelu(0.2));
        let mut mult = 1;
        for n in 1..=n_layers {
            let prev = mult;
            mult = (1 << n).min(8);
            let stride = if n < n_layers { 2 } else { 1 };
            m = m
                .push(gan_conv(ndf * prev, ndf * mult, 4, stride, 1, bias, rng))
                .push_boxed(norm.layer(ndf * mult, rng))
                .push(Activation::LeakyRelu(0.2));
        }
        m = m.push(gan_conv(ndf * mult, 1, 4, 1, 1, true, rng));
        NLayerDiscriminator { model: m }
    }

    /// The 70×70 PatchGAN (ndf 64, 3 layers): 2,768,705 parameters with BatchNorm on 6 input
    /// channels (pix2pix), 2,764,737 with InstanceNorm on 3 (CycleGAN).
    pub fn patch_gan(in_c: usize, norm: GanNorm, rng: &mut Rng) -> Self {
        Self::new(in_c, 64, 3, norm, rng)
    }
}

impl Module for NLayerDiscriminator {
    fn children(&self, f: &mut dyn FnMut(&str, &dyn Module)) {
        f("model", &self.model);
    }
}

impl Forward for NLayerDiscriminator {
    fn forward(&self, x: &Var<f32>) -> Result<Var<f32>> {
        self.model.forward(x)
    }
}
