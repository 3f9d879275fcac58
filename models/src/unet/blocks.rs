//! fastai v2's layers of the Dynamic U-Net (fastai 2.8 `layers.py`, docs/models/unet.md): the
//! decoder's `ConvLayer` without BatchNorm (plain or weight-normalised), `PixelShuffle_ICNR`,
//! `UnetBlock` and the `ResBlock` of `last_cross`, each with fastai's state names and
//! initialisation.

use fathom_autograd::Var;
use fathom_nn::init::{self, FanMode};
use fathom_nn::layers::{BatchNorm2d, Conv2d, SelfAttention, WeightNormConv2d};
use fathom_nn::param::Param;
use fathom_nn::{Forward, Module};
use fathom_tensor::kernels::conv::Activation as Fused;
use fathom_tensor::ops::movement::PadMode;
use fathom_tensor::ops::nn::{Conv2dOptions, InterpMode, InterpTarget, Pool2dOptions};
use fathom_tensor::{Result, Rng, Tensor};

/// The `norm_type` of the decoder's convolutions (fastai's `NormType`; a U-Net's default is
/// `None`, the thesis's learner is built with either).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub enum UnetNorm {
    /// `norm_type=None`: plain convs with a bias.
    #[default]
    None,
    /// `NormType.Weight`: `torch.nn.utils.weight_norm` on every decoder conv.
    Weight,
}

/// The convolution inside a [`ConvLayer`].
enum ConvKind {
    Plain(Conv2d),
    Weight(WeightNormConv2d),
}

impl ConvKind {
    fn conv(&self) -> &Conv2d {
        match self {
            ConvKind::Plain(c) => c,
            ConvKind::Weight(w) => &w.conv,
        }
    }
}

/// fastai's `ConvLayer(ni, nf, ks, act_cls=ReLU | None, norm_type=None | Weight, xtra)` as the
/// U-Net decoder builds it: conv (stride 1, padding (ks−1)/2, with bias) · ReLU · `xtra`.
/// Names: the conv at `0` (`0.weight`, `0.bias`; `0.bias`, `0.weight_g`, `0.weight_v` with
/// weight norm), the self-attention `xtra` at `2` (after the ReLU at `1`).
pub struct ConvLayer {
    conv: ConvKind,
    relu: bool,
    /// fastai's `xtra`: the self-attention of the U-Net's third-last block.
    pub attention: Option<SelfAttention>,
}

impl ConvLayer {
    /// `ConvLayer(ni, nf, ks)` initialised as fastai's `init_linear`: bias ~ N(0, 0.01); weight
    /// `kaiming_uniform_` before a ReLU, PyTorch's default otherwise.
    pub fn new(ni: usize, nf: usize, ks: usize, relu: bool, norm: UnetNorm, rng: &mut Rng) -> Self {
        let opts = Conv2dOptions::new().padding((ks - 1) / 2);
        let conv = Conv2d::new(ni, nf, ks, opts, true, rng);
        let bias = conv.bias.as_ref().expect("with bias");
        bias.set(init::normal(&[nf], 0.0, 0.01, rng))
            .expect("same shape");
        if relu {
            let shape = conv.weight.shape();
            conv.weight
                .set(init::kaiming_uniform(&shape, 0.0, FanMode::FanIn, rng))
                .expect("same shape");
        }
        let conv = match norm {
            UnetNorm::None => ConvKind::Plain(conv),
            UnetNorm::Weight => ConvKind::Weight(WeightNormConv2d::new(conv)),
        };
        ConvLayer {
            conv,
            relu,
            attention: None,
        }
    }

    /// The same with fastai's `SelfAttention(nf)` as its `xtra`.
    pub fn with_attention(mut self, rng: &mut Rng) -> Self {
        let nf = self.weight().shape()[0];
        self.attention = Some(SelfAttention::new(nf, rng));
        self
    }

    /// The kernel parameter (`weight`, or `weight_v` with weight norm).
    pub fn weight(&self) -> &Param {
        &self.conv.conv().weight
    }

    /// The bias parameter.
    pub fn bias(&self) -> &Param {
        self.conv
            .conv()
            .bias
            .as_ref()
            .expect("decoder convs have a bias")
    }

    /// fastai's `apply_init(m, nn.init.kaiming_normal_)` (`init_default` on every leaf but the
    /// BatchNorms): biases 0, weights `kaiming_normal_` (fan-in, ReLU gain), the self-attention
    /// projections' `weight_orig` included. A weight-normalised conv keeps its weight: fastai
    /// initialises the attribute `weight` that `weight_norm` recomputes from `g` and `v` at the
    /// next forward, so only the bias takes effect there.
    pub fn init_kaiming_normal(&self, rng: &mut Rng) {
        self.bias()
            .set(Tensor::zeros(&[self.bias().numel()]))
            .expect("same shape");
        if let ConvKind::Plain(c) = &self.conv {
            let shape = c.weight.shape();
            c.weight
                .set(init::kaiming_normal(&shape, 0.0, FanMode::FanIn, rng))
                .expect("same shape");
        }
        if let Some(a) = &self.attention {
            for p in [&a.query.weight, &a.key.weight, &a.value.weight] {
                let shape = p.shape();
                p.set(init::kaiming_normal(&shape, 0.0, FanMode::FanIn, rng))
                    .expect("same shape");
            }
        }
    }

    /// Re-initialises the kernel with ICNR for a `pixel_shuffle(2)` after it (fastai's
    /// `PixelShuffle_ICNR`), the bias with 0 (`bias_std=0`), and a weight norm's `g` with `‖v‖`.
    fn init_icnr(&self, rng: &mut Rng) -> Result<()> {
        let shape = self.weight().shape();
        self.weight().set(init::icnr(&shape, 2, rng))?;
        self.bias().set(Tensor::zeros(&[shape[0]]))?;
        if let ConvKind::Weight(w) = &self.conv {
            w.reset_magnitude()?;
        }
        Ok(())
    }
}

impl Module for ConvLayer {
    fn children(&self, f: &mut dyn FnMut(&str, &dyn Module)) {
        match &self.conv {
            ConvKind::Plain(c) => f("0", c),
            ConvKind::Weight(w) => f("0", w),
        }
        if let Some(a) = &self.attention {
            f(if self.relu { "2" } else { "1" }, a);
        }
    }
}

impl Forward for ConvLayer {
    fn forward(&self, x: &Var<f32>) -> Result<Var<f32>> {
        let y = match (&self.conv, self.relu) {
            (ConvKind::Plain(c), true) => c.forward_act(x, Fused::Relu)?,
            (ConvKind::Plain(c), false) => c.forward(x)?,
            (ConvKind::Weight(w), relu) => {
                let y = w.forward(x)?;
                if relu {
                    y.relu()
                } else {
                    y
                }
            }
        };
        match &self.attention {
            Some(a) => a.forward(&y),
            None => Ok(y),
        }
    }
}

/// fastai's `BatchNorm(nf)`: γ = 1, β = 0.001.
pub fn fastai_batch_norm(c: usize) -> BatchNorm2d {
    let bn = BatchNorm2d::new(c);
    bn.bias.set(Tensor::full(&[c], 1e-3)).expect("same shape");
    bn
}

/// fastai's `PixelShuffle_ICNR(ni, nf, scale=2, blur)`: `ConvLayer(ni, 4·nf, 1)` · ReLU with
/// an ICNR kernel (so the shuffle starts as nearest-neighbour upsampling), `pixel_shuffle(2)`,
/// and with `blur` a `ReplicationPad2d((1, 0, 1, 0))` · `AvgPool2d(2, stride 1)` that keeps the
/// size. Names: `0.0.weight`, `0.0.bias` (the `ConvLayer` at `0`).
pub struct PixelShuffleIcnr {
    /// The 1×1 conv and its ReLU.
    pub conv: ConvLayer,
    /// Whether the blur follows.
    pub blur: bool,
}

impl PixelShuffleIcnr {
    /// `PixelShuffle_ICNR(ni, nf, blur=blur, norm_type=norm)`.
    pub fn new(ni: usize, nf: usize, blur: bool, norm: UnetNorm, rng: &mut Rng) -> Result<Self> {
        let conv = ConvLayer::new(ni, nf * 4, 1, true, norm, rng);
        conv.init_icnr(rng)?;
        Ok(PixelShuffleIcnr { conv, blur })
    }
}

impl Module for PixelShuffleIcnr {
    fn children(&self, f: &mut dyn FnMut(&str, &dyn Module)) {
        f("0", &self.conv);
    }
}

impl Forward for PixelShuffleIcnr {
    fn forward(&self, x: &Var<f32>) -> Result<Var<f32>> {
        let y = self.conv.forward(x)?.pixel_shuffle(2)?;
        if !self.blur {
            return Ok(y);
        }
        y.pad(&[(1, 0), (1, 0)], PadMode::Replicate)?
            .avg_pool2d(&Pool2dOptions::new(2).stride(1), true)
    }
}

/// `x` resized with nearest neighbours to `h × w` when it is not already that size (fastai's
/// `F.interpolate(…, mode='nearest')` in `UnetBlock` and `ResizeToOrig`).
pub fn resize_nearest(x: &Var<f32>, h: usize, w: usize) -> Result<Var<f32>> {
    let s = x.shape();
    if s[2] == h && s[3] == w {
        return Ok(x.clone());
    }
    x.interpolate(InterpTarget::Size(h, w), InterpMode::Nearest)
}

/// fastai's `UnetBlock(up_in_c, x_in_c, hook, final_div, blur, self_attention)`:
/// `up = shuf(up_in)` (resized to the skip's size if it differs), `z = ReLU(cat[up, bn(skip)])`,
/// `conv2(conv1(z))` with `conv1: ni → nf`, `conv2: nf → nf` (3×3 · ReLU), `ni = up_in_c/2 +
/// x_in_c`, `nf = ni` (or `ni/2` for the last block, `final_div=False`). Names `shuf.*`, `bn.*`,
/// `conv1.*`, `conv2.*` (the attention at `conv2.2.*`).
pub struct UnetBlock {
    /// Upsampling of the incoming features: `up_in_c → up_in_c/2`.
    pub shuf: PixelShuffleIcnr,
    /// BatchNorm of the skip connection.
    pub bn: BatchNorm2d,
    /// First 3×3 conv.
    pub conv1: ConvLayer,
    /// Second 3×3 conv, with the self-attention where the U-Net has it.
    pub conv2: ConvLayer,
}

/// Options of one [`UnetBlock`].
#[derive(Clone, Copy, Debug)]
pub struct UnetBlockOptions {
    /// `final_div`: false for the last block (its convs halve the channels).
    pub final_div: bool,
    /// Blur after the pixel shuffle.
    pub blur: bool,
    /// Self-attention after `conv2`.
    pub self_attention: bool,
    /// The convs' norm.
    pub norm: UnetNorm,
}

impl UnetBlock {
    /// A block taking `up_in_c` channels from below and a skip of `x_in_c` channels.
    pub fn new(up_in_c: usize, x_in_c: usize, o: UnetBlockOptions, rng: &mut Rng) -> Result<Self> {
        let shuf = PixelShuffleIcnr::new(up_in_c, up_in_c / 2, o.blur, o.norm, rng)?;
        let ni = up_in_c / 2 + x_in_c;
        let nf = if o.final_div { ni } else { ni / 2 };
        let conv1 = ConvLayer::new(ni, nf, 3, true, o.norm, rng);
        let mut conv2 = ConvLayer::new(nf, nf, 3, true, o.norm, rng);
        if o.self_attention {
            conv2 = conv2.with_attention(rng);
        }
        conv1.init_kaiming_normal(rng);
        conv2.init_kaiming_normal(rng);
        Ok(UnetBlock {
            shuf,
            bn: fastai_batch_norm(x_in_c),
            conv1,
            conv2,
        })
    }

    /// Output channels.
    pub fn out_channels(&self) -> usize {
        self.conv2.weight().shape()[0]
    }

    /// The block on the features from below and the encoder's skip.
    pub fn forward(&self, up_in: &Var<f32>, skip: &Var<f32>) -> Result<Var<f32>> {
        let s = skip.shape();
        let up = resize_nearest(&self.shuf.forward(up_in)?, s[2], s[3])?;
        let z = Var::concat(&[&up, &self.bn.forward(skip)?], 1)?.relu();
        self.conv2.forward(&self.conv1.forward(&z)?)
    }
}

impl Module for UnetBlock {
    fn children(&self, f: &mut dyn FnMut(&str, &dyn Module)) {
        f("shuf", &self.shuf);
        f("bn", &self.bn);
        f("conv1", &self.conv1);
        f("conv2", &self.conv2);
    }
}

/// fastai's `ResBlock(1, ni, ni)` of `last_cross` without BatchNorm: `ReLU(conv2(conv1(x)) + x)`
/// with `conv1` 3×3 · ReLU and `conv2` 3×3 without activation. Names `convpath.0.*`,
/// `convpath.1.*` (the identity path is empty).
pub struct ResBlock {
    /// 3×3 · ReLU.
    pub conv1: ConvLayer,
    /// 3×3, no activation.
    pub conv2: ConvLayer,
}

impl ResBlock {
    /// `ResBlock(1, c, c, norm_type=norm)` re-initialised with `kaiming_normal_` (the U-Net's
    /// `apply_init` on it).
    pub fn new(c: usize, norm: UnetNorm, rng: &mut Rng) -> Self {
        let conv1 = ConvLayer::new(c, c, 3, true, norm, rng);
        let conv2 = ConvLayer::new(c, c, 3, false, norm, rng);
        conv1.init_kaiming_normal(rng);
        conv2.init_kaiming_normal(rng);
        ResBlock { conv1, conv2 }
    }
}

impl Module for ResBlock {
    fn children(&self, f: &mut dyn FnMut(&str, &dyn Module)) {
        f("convpath.0", &self.conv1);
        f("convpath.1", &self.conv2);
    }
}

impl Forward for ResBlock {
    fn forward(&self, x: &Var<f32>) -> Result<Var<f32>> {
        self.conv2.forward(&self.conv1.forward(x)?)?.add_relu(x)
    }
}
