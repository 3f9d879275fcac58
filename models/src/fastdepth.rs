//! FastDepth (Wofk et al. 2019, `dwofk/fast-depth`, class `MobileNetSkipAdd`): a MobileNet-v1
//! encoder and the NNConv5 depthwise decoder with additive skip connections.
//!
//! **Encoder** (`conv0` … `conv13`, the ImageNet MobileNet's `model[0..13]` without its pooling
//! and classifier). Every conv has no bias and is followed by BatchNorm and ReLU6. `conv0` is a
//! 3×3 stride-2 conv 3→32; `conv1` … `conv13` are depthwise-separable blocks
//! (dw 3×3 stride s + BN + ReLU6 → pw 1×1 + BN + ReLU6) with channels
//! 32→64, 64→128 (s2), 128→128, 128→256 (s2), 256→256, 256→512 (s2), 5 × 512→512,
//! 512→1024 (s2), 1024→1024. The outputs of `conv1`, `conv3` and `conv5` are the skips
//! `x1` (H/2), `x2` (H/4) and `x3` (H/8).
//!
//! **Decoder** (`decode_conv1` … `decode_conv5`): each stage is a depthwise 5×5 conv (pad 2),
//! BN and ReLU followed by a pointwise conv, BN and ReLU (channels 1024→512→256→128→64→32), then
//! a nearest-neighbour ×2 upsample; after stages 2, 3 and 4 the skips `x3`, `x2`, `x1` are added.
//! `decode_conv6` is a pointwise 32→1 conv + BN + ReLU, so the output (N×1×H×W) is non-negative.
//!
//! **Names.** [`Module::visit`] yields exactly the keys of the original model's `state_dict`:
//! `conv0.0.weight`, `conv0.1.{weight,bias,running_mean,running_var,num_batches_tracked}`,
//! `convI.{0,1,3,4}.…` for the blocks (indices 2 and 5 are the ReLU6s), and
//! `decode_convI.{0,1}.{0,1}.…` / `decode_conv6.{0,1}.…` for the decoder; a checkpoint converted
//! from PyTorch with [`fathom_nn::checkpoint::load`] loads strictly.
//!
//! **Input size.** Height and width must be multiples of 32 (five stride-2 stages down, five ×2
//! upsamples back, and the skips are added elementwise); anything else is an error naming the
//! constraint. 3,960,930 parameters.

use fathom_autograd::Var;
use fathom_nn::init;
use fathom_nn::layers::{conv_bn_act, BatchNorm2d, Conv2d};
use fathom_nn::{Forward, Module};
use fathom_tensor::kernels::conv::Activation;
use fathom_tensor::ops::nn::{Conv2dOptions, InterpMode, InterpTarget};
use fathom_tensor::{ensure, Result, Rng};

/// The total number of parameters (conv weights and BatchNorm γ/β) of FastDepth.
pub const FASTDEPTH_PARAMETERS: usize = 3_960_930;

/// Height and width of a FastDepth input must be multiples of this.
pub const FASTDEPTH_SIZE_MULTIPLE: usize = 32;

/// `(c_in, c_out, stride)` of the encoder's depthwise-separable blocks `conv1` … `conv13`.
pub const ENCODER_BLOCKS: [(usize, usize, usize); 13] = [
    (32, 64, 1),
    (64, 128, 2),
    (128, 128, 1),
    (128, 256, 2),
    (256, 256, 1),
    (256, 512, 2),
    (512, 512, 1),
    (512, 512, 1),
    (512, 512, 1),
    (512, 512, 1),
    (512, 512, 1),
    (512, 1024, 2),
    (1024, 1024, 1),
];

/// `(c_in, c_out)` of the decoder stages `decode_conv1` … `decode_conv5`.
pub const DECODER_STAGES: [(usize, usize); 5] =
    [(1024, 512), (512, 256), (256, 128), (128, 64), (64, 32)];

/// Kernel size of the decoder's depthwise convs.
pub const DECODER_KERNEL: usize = 5;

/// A bias-free conv followed by BatchNorm and an activation (PyTorch
/// `nn.Sequential(Conv2d(bias=False), BatchNorm2d, ReLU/ReLU6)`; state names `0.weight`, `1.…`).
pub struct ConvBnAct {
    /// The convolution (no bias).
    pub conv: Conv2d,
    /// Its BatchNorm.
    pub bn: BatchNorm2d,
    /// The activation after the BatchNorm (`Relu` or `Relu6`).
    pub act: Activation,
}

impl ConvBnAct {
    /// A `k×k` conv `c_in → c_out` with `stride`, padding `(k-1)/2`, `groups`, PyTorch's default
    /// initialisation, a fresh BatchNorm and `act`.
    pub fn new(
        c_in: usize,
        c_out: usize,
        k: usize,
        stride: usize,
        groups: usize,
        act: Activation,
        rng: &mut Rng,
    ) -> Self {
        let options = Conv2dOptions::new()
            .stride(stride)
            .padding((k - 1) / 2)
            .groups(groups);
        ConvBnAct {
            conv: Conv2d::new(c_in, c_out, k, options, false, rng),
            bn: BatchNorm2d::new(c_out),
            act,
        }
    }

    /// A `k×k` conv `c_in → c_out` **with a bias** (PyTorch's `nn.Conv2d` default), `stride`,
    /// padding `(k-1)/2`, PyTorch's default initialisation, a fresh BatchNorm and `act` — the
    /// `nn.Sequential(Conv2d, BatchNorm2d, ReLU)` of networks that keep the conv's bias (DFNet).
    pub fn biased(
        c_in: usize,
        c_out: usize,
        k: usize,
        stride: usize,
        act: Activation,
        rng: &mut Rng,
    ) -> Self {
        let options = Conv2dOptions::new().stride(stride).padding((k - 1) / 2);
        ConvBnAct {
            conv: Conv2d::new(c_in, c_out, k, options, true, rng),
            bn: BatchNorm2d::new(c_out),
            act,
        }
    }

    /// Re-initialises the conv weight as the original `weights_init`: `N(0, 2/(k·k·c_out))`.
    fn fastdepth_init(&self, rng: &mut Rng) -> Result<()> {
        let s = self.conv.weight.shape();
        let n = (s[0] * s[2] * s[3]) as f64;
        self.conv
            .weight
            .set(init::normal(&s, 0.0, (2.0 / n).sqrt(), rng))
    }
}

impl Module for ConvBnAct {
    fn children(&self, f: &mut dyn FnMut(&str, &dyn Module)) {
        f("0", &self.conv);
        f("1", &self.bn);
    }
}

impl Forward for ConvBnAct {
    fn forward(&self, x: &Var) -> Result<Var> {
        conv_bn_act(&self.conv, &self.bn, x, self.act)
    }
}

/// A MobileNet depthwise-separable block (`conv_dw` of `imagenet/mobilenet.py`): dw 3×3 + BN +
/// ReLU6 → pw 1×1 + BN + ReLU6, one flat `nn.Sequential` (state names `0.`, `1.`, `3.`, `4.`).
pub struct DwSeparable {
    /// Depthwise 3×3 conv (stride 1 or 2) + BN + ReLU6.
    pub dw: ConvBnAct,
    /// Pointwise 1×1 conv + BN + ReLU6.
    pub pw: ConvBnAct,
}

impl DwSeparable {
    /// The block `c_in → c_out` with the depthwise conv at `stride`.
    pub fn new(c_in: usize, c_out: usize, stride: usize, rng: &mut Rng) -> Self {
        DwSeparable {
            dw: ConvBnAct::new(c_in, c_in, 3, stride, c_in, Activation::Relu6, rng),
            pw: ConvBnAct::new(c_in, c_out, 1, 1, 1, Activation::Relu6, rng),
        }
    }
}

impl Module for DwSeparable {
    fn children(&self, f: &mut dyn FnMut(&str, &dyn Module)) {
        // One `nn.Sequential` of six layers in the original: 0 dw conv, 1 BN, 2 ReLU, 3 pw conv,
        // 4 BN, 5 ReLU.
        f("0", &self.dw.conv);
        f("1", &self.dw.bn);
        f("3", &self.pw.conv);
        f("4", &self.pw.bn);
    }
}

impl Forward for DwSeparable {
    fn forward(&self, x: &Var) -> Result<Var> {
        self.pw.forward(&self.dw.forward(x)?)
    }
}

/// One NNConv5 decoder stage before its upsample (`nn.Sequential(depthwise(c_in, 5),
/// pointwise(c_in, c_out))` of `models.py`; state names `0.0.`, `0.1.`, `1.0.`, `1.1.`).
pub struct DecoderStage {
    /// Depthwise 5×5 conv (pad 2) + BN + ReLU.
    pub dw: ConvBnAct,
    /// Pointwise 1×1 conv + BN + ReLU.
    pub pw: ConvBnAct,
}

impl DecoderStage {
    /// The stage `c_in → c_out`.
    pub fn new(c_in: usize, c_out: usize, rng: &mut Rng) -> Self {
        DecoderStage {
            dw: ConvBnAct::new(c_in, c_in, DECODER_KERNEL, 1, c_in, Activation::Relu, rng),
            pw: ConvBnAct::new(c_in, c_out, 1, 1, 1, Activation::Relu, rng),
        }
    }
}

impl Module for DecoderStage {
    fn children(&self, f: &mut dyn FnMut(&str, &dyn Module)) {
        f("0", &self.dw);
        f("1", &self.pw);
    }
}

impl Forward for DecoderStage {
    fn forward(&self, x: &Var) -> Result<Var> {
        self.pw.forward(&self.dw.forward(x)?)
    }
}

/// FastDepth (`MobileNetSkipAdd`): see the module documentation for the architecture and names.
pub struct FastDepth {
    /// `conv0`: 3×3 stride-2 conv 3→32 + BN + ReLU6.
    pub conv0: ConvBnAct,
    /// `conv1` … `conv13` (index 0 is `conv1`).
    pub blocks: Vec<DwSeparable>,
    /// `decode_conv1` … `decode_conv5` (index 0 is `decode_conv1`).
    pub decoder: Vec<DecoderStage>,
    /// `decode_conv6`: pointwise 32→1 + BN + ReLU.
    pub head: ConvBnAct,
}

/// Which skip is added after decoder stage `i` (0-based): stage 2 gets `x3`, 3 gets `x2`, 4 gets
/// `x1` — as indices into the encoder blocks whose outputs they are (`conv5`, `conv3`, `conv1`).
pub fn decoder_skip(stage: usize) -> Option<usize> {
    match stage {
        1 => Some(4),
        2 => Some(2),
        3 => Some(0),
        _ => None,
    }
}

/// Checks that `shape` is a valid FastDepth input: `N × 3 × H × W` with H and W multiples of 32.
pub fn check_input(shape: &[usize]) -> Result<()> {
    ensure!(
        shape.len() == 4 && shape[1] == 3,
        "FastDepth",
        "input must be N×3×H×W (RGB), got shape {shape:?}"
    );
    let m = FASTDEPTH_SIZE_MULTIPLE;
    ensure!(
        shape[2] >= m && shape[3] >= m && shape[2] % m == 0 && shape[3] % m == 0,
        "FastDepth",
        "input height and width must be positive multiples of {m} (the encoder halves the \
         resolution five times and the decoder doubles it back, adding skips elementwise); got \
         {}×{} — pad or crop the image to a multiple of {m}",
        shape[2],
        shape[3]
    );
    Ok(())
}

impl FastDepth {
    /// A freshly initialised FastDepth as `MobileNetSkipAdd(pretrained=False)` builds it: the
    /// encoder convs drawn from `N(0, 2/(k·k·c_out))` (the original `weights_init`), the decoder
    /// convs with PyTorch's default initialisation (the original's `weights_init` calls on the
    /// decoder `nn.Sequential`s are no-ops), BatchNorm γ=1, β=0, running mean 0, variance 1.
    pub fn new(rng: &mut Rng) -> Result<Self> {
        let conv0 = ConvBnAct::new(3, 32, 3, 2, 1, Activation::Relu6, rng);
        conv0.fastdepth_init(rng)?;
        let mut blocks = vec![];
        for &(ci, co, s) in &ENCODER_BLOCKS {
            let b = DwSeparable::new(ci, co, s, rng);
            b.dw.fastdepth_init(rng)?;
            b.pw.fastdepth_init(rng)?;
            blocks.push(b);
        }
        let decoder = DECODER_STAGES
            .iter()
            .map(|&(ci, co)| DecoderStage::new(ci, co, rng))
            .collect();
        let head = ConvBnAct::new(32, 1, 1, 1, 1, Activation::Relu, rng);
        Ok(FastDepth {
            conv0,
            blocks,
            decoder,
            head,
        })
    }

    /// Every conv+BN+activation unit in execution order, with its `state_dict` prefix and a
    /// short layer name (`conv1.dw`, `decode_conv3.pw`, …).
    pub fn units(&self) -> Vec<(String, &ConvBnAct)> {
        let mut v = vec![("conv0".to_string(), &self.conv0)];
        for (i, b) in self.blocks.iter().enumerate() {
            v.push((format!("conv{}.dw", i + 1), &b.dw));
            v.push((format!("conv{}.pw", i + 1), &b.pw));
        }
        for (i, s) in self.decoder.iter().enumerate() {
            v.push((format!("decode_conv{}.dw", i + 1), &s.dw));
            v.push((format!("decode_conv{}.pw", i + 1), &s.pw));
        }
        v.push(("decode_conv6".to_string(), &self.head));
        v
    }
}

impl Module for FastDepth {
    fn children(&self, f: &mut dyn FnMut(&str, &dyn Module)) {
        f("conv0", &self.conv0);
        for (i, b) in self.blocks.iter().enumerate() {
            f(&format!("conv{}", i + 1), b);
        }
        for (i, s) in self.decoder.iter().enumerate() {
            f(&format!("decode_conv{}", i + 1), s);
        }
        f("decode_conv6", &self.head);
    }
}

impl Forward for FastDepth {
    /// `N×3×H×W` RGB → `N×1×H×W` depth (H, W multiples of 32), in training or evaluation mode.
    fn forward(&self, x: &Var) -> Result<Var> {
        check_input(x.shape())?;
        let mut h = self.conv0.forward(x)?;
        let mut skips = Vec::with_capacity(self.blocks.len());
        for b in &self.blocks {
            h = b.forward(&h)?;
            skips.push(h.clone());
        }
        for (i, s) in self.decoder.iter().enumerate() {
            h = s
                .forward(&h)?
                .interpolate(InterpTarget::Scale(2.0, 2.0), InterpMode::Nearest)?;
            if let Some(j) = decoder_skip(i) {
                h = h.add(&skips[j])?;
            }
        }
        self.head.forward(&h)
    }
}
