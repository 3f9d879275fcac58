//! MiDaS v2.1 small (Ranftl et al., `isl-org/MiDaS`, class `MidasNet_small`, checkpoint
//! `midas_v21_small_256`): an EfficientNet-Lite3 encoder and MiDaS's refinement decoder, the
//! relative-depth network seed 003 compares FastDepth against (its Tables 2 and 3). The facts it
//! follows are collected in `docs/models/midas_small.md`.
//!
//! **Encoder** (`pretrained.layer1` … `layer4`): `tf_efficientnet_lite3` without its head — a
//! 3×3 stride-2 stem 3→32 + BN + ReLU6, then seven stages of blocks (a depthwise-separable block,
//! then inverted residuals with expansion 6, ReLU6, no squeeze-excitation), BatchNorm ε = 1e-3:
//!
//! | stage | block | kernel | first stride | out | repeats |
//! |---|---|---|---|---:|---:|
//! | 0 | depthwise-separable | 3 | 1 | 24 | 1 |
//! | 1 | inverted residual | 3 | 2 | 32 | 3 |
//! | 2 | inverted residual | 5 | 2 | 48 | 3 |
//! | 3 | inverted residual | 3 | 2 | 96 | 5 |
//! | 4 | inverted residual | 5 | 1 | 136 | 5 |
//! | 5 | inverted residual | 5 | 2 | 232 | 6 |
//! | 6 | inverted residual | 3 | 1 | 384 | 1 |
//!
//! `layer1` is the stem with stages 0–1 (32 channels at H/4), `layer2` stage 2 (48 at H/8),
//! `layer3` stages 3–4 (136 at H/16), `layer4` stages 5–6 (384 at H/32). The original pads its
//! stride-2 convs TensorFlow's "same" way; for the even input sizes this network takes that is
//! `(k − 2)` zeros split as `(k−2)/2` before and the rest after: (0, 1) for 3×3, (1, 2) for 5×5.
//!
//! **Decoder** (`scratch`): `layerN_rn`, 3×3 convs without bias to 64, 128, 256, 512 channels
//! (`expand`); four fusion blocks `refinenet4` … `refinenet1`, each `out_conv(up2(rcu2(a + rcu1(b))))`
//! (`refinenet4` has no second input, its `resConfUnit1` is never called but has weights), where
//! a residual conv unit is `x + conv2(relu(conv1(relu(x))))` (3×3 convs with bias), `up2` is a
//! bilinear ×2 with `align_corners = True` and `out_conv` a 1×1 conv halving the channels (64 → 64
//! in `refinenet1`); then `output_conv`: 3×3 64→32, bilinear ×2 (`align_corners = False`), 3×3
//! 32→32, ReLU, 1×1 32→1, ReLU. The output is N×1×H×W relative inverse depth, non-negative,
//! defined up to a scale and a shift (the original squeezes the channel away).
//!
//! **Names.** [`Module::visit`] yields the original `state_dict` keys: `pretrained.layer1.0.weight`
//! (stem), `pretrained.layer1.1.…` (its BN), `pretrained.layer1.3.0.conv_dw.weight` (stage 0),
//! `pretrained.layer1.4.{0,1,2}.conv_pw.weight`, `pretrained.layer2.0.{i}.…`,
//! `pretrained.layer3.{0,1}.{i}.…`, `pretrained.layer4.{0,1}.{i}.…`, `scratch.layer1_rn.weight`,
//! `scratch.refinenet4.resConfUnit1.conv1.weight`, `scratch.output_conv.{0,2,4}.…`.
//!
//! **Input size.** Height and width must be multiples of 32 (MiDaS's own transform resizes to a
//! multiple of 32); anything else is an error naming the constraint. 21,320,545 parameters.

use fathom_autograd::Var;
use fathom_nn::layers::{conv_bn_act, BatchNorm2d, Conv2d, Sequential};
use fathom_nn::{Forward, Module};
use fathom_tensor::kernels::conv::Activation;
use fathom_tensor::ops::nn::{Conv2dOptions, InterpMode, InterpTarget};
use fathom_tensor::{Result, Rng};

use crate::kd_blocks::check_size;

/// The total number of parameters of MiDaS v2.1 small.
pub const MIDAS_SMALL_PARAMETERS: usize = 21_320_545;

/// Height and width of an input must be multiples of this.
pub const MIDAS_SMALL_SIZE_MULTIPLE: usize = 32;

/// BatchNorm ε of the TensorFlow-ported EfficientNet (`BN_EPS_TF_DEFAULT`).
pub const BN_EPS: f64 = 1e-3;

/// `(kernel, first stride, out channels, repeats)` of the inverted-residual stages 1–6.
pub const STAGES: [(usize, usize, usize, usize); 6] = [
    (3, 2, 32, 3),
    (5, 2, 48, 3),
    (3, 2, 96, 5),
    (5, 1, 136, 5),
    (5, 2, 232, 6),
    (3, 1, 384, 1),
];

/// Expansion ratio of the inverted residuals.
pub const EXPANSION: usize = 6;

/// Channels of the encoder taps `layer1` … `layer4`.
pub const TAP_CHANNELS: [usize; 4] = [32, 48, 136, 384];

/// Channels of the decoder's `layerN_rn` (`features = 64`, `expand`).
pub const DECODER_CHANNELS: [usize; 4] = [64, 128, 256, 512];

/// Padding of a `k×k` conv at `stride`: symmetric `k/2` at stride 1, TensorFlow's "same" split
/// (`(k−2)/2` before, the rest after) at stride 2 on an even input.
fn same_padding(k: usize, stride: usize) -> Conv2dOptions {
    let o = Conv2dOptions::new().stride(stride);
    if stride == 1 {
        o.padding(k / 2)
    } else {
        let before = (k - 2) / 2;
        let after = k - 2 - before;
        o.padding_asym([before, after, before, after])
    }
}

/// A BatchNorm with the EfficientNet's ε.
fn bn(c: usize) -> BatchNorm2d {
    let mut b = BatchNorm2d::new(c);
    b.eps = BN_EPS;
    b
}

/// A bias-free conv (`k×k`, `stride`, `groups`) with "same" padding.
fn conv(
    c_in: usize,
    c_out: usize,
    k: usize,
    stride: usize,
    groups: usize,
    rng: &mut Rng,
) -> Conv2d {
    Conv2d::new(
        c_in,
        c_out,
        k,
        same_padding(k, stride).groups(groups),
        false,
        rng,
    )
}

/// The depthwise-separable block of stage 0 (`DepthwiseSeparableConv`): dw 3×3 + BN + ReLU6, pw
/// 1×1 + BN (no activation); a residual when the shape is kept (never here: 32 → 24).
pub struct DsBlock {
    /// `conv_dw`.
    pub conv_dw: Conv2d,
    /// `bn1`.
    pub bn1: BatchNorm2d,
    /// `conv_pw`.
    pub conv_pw: Conv2d,
    /// `bn2`.
    pub bn2: BatchNorm2d,
    residual: bool,
}

impl DsBlock {
    fn new(c_in: usize, c_out: usize, rng: &mut Rng) -> Self {
        DsBlock {
            conv_dw: conv(c_in, c_in, 3, 1, c_in, rng),
            bn1: bn(c_in),
            conv_pw: conv(c_in, c_out, 1, 1, 1, rng),
            bn2: bn(c_out),
            residual: c_in == c_out,
        }
    }
}

impl Module for DsBlock {
    fn children(&self, f: &mut dyn FnMut(&str, &dyn Module)) {
        f("conv_dw", &self.conv_dw);
        f("bn1", &self.bn1);
        f("conv_pw", &self.conv_pw);
        f("bn2", &self.bn2);
    }
}

impl Forward for DsBlock {
    fn forward(&self, x: &Var) -> Result<Var> {
        let y = conv_bn_act(&self.conv_dw, &self.bn1, x, Activation::Relu6)?;
        let y = conv_bn_act(&self.conv_pw, &self.bn2, &y, Activation::None)?;
        if self.residual {
            y.add(x)
        } else {
            Ok(y)
        }
    }
}

/// An inverted residual (`InvertedResidual`): pw 1×1 to `6·c_in` + BN + ReLU6, dw `k×k` at
/// `stride` + BN + ReLU6, pw 1×1 to `c_out` + BN; the input added when stride is 1 and
/// `c_in == c_out`.
pub struct IrBlock {
    /// `conv_pw`: the expansion.
    pub conv_pw: Conv2d,
    /// `bn1`.
    pub bn1: BatchNorm2d,
    /// `conv_dw`: the depthwise conv.
    pub conv_dw: Conv2d,
    /// `bn2`.
    pub bn2: BatchNorm2d,
    /// `conv_pwl`: the linear projection.
    pub conv_pwl: Conv2d,
    /// `bn3`.
    pub bn3: BatchNorm2d,
    residual: bool,
}

impl IrBlock {
    fn new(c_in: usize, c_out: usize, k: usize, stride: usize, rng: &mut Rng) -> Self {
        let mid = c_in * EXPANSION;
        IrBlock {
            conv_pw: conv(c_in, mid, 1, 1, 1, rng),
            bn1: bn(mid),
            conv_dw: conv(mid, mid, k, stride, mid, rng),
            bn2: bn(mid),
            conv_pwl: conv(mid, c_out, 1, 1, 1, rng),
            bn3: bn(c_out),
            residual: stride == 1 && c_in == c_out,
        }
    }
}

impl Module for IrBlock {
    fn children(&self, f: &mut dyn FnMut(&str, &dyn Module)) {
        f("conv_pw", &self.conv_pw);
        f("bn1", &self.bn1);
        f("conv_dw", &self.conv_dw);
        f("bn2", &self.bn2);
        f("conv_pwl", &self.conv_pwl);
        f("bn3", &self.bn3);
    }
}

impl Forward for IrBlock {
    fn forward(&self, x: &Var) -> Result<Var> {
        let y = conv_bn_act(&self.conv_pw, &self.bn1, x, Activation::Relu6)?;
        let y = conv_bn_act(&self.conv_dw, &self.bn2, &y, Activation::Relu6)?;
        let y = conv_bn_act(&self.conv_pwl, &self.bn3, &y, Activation::None)?;
        if self.residual {
            y.add(x)
        } else {
            Ok(y)
        }
    }
}

/// One inverted-residual stage: `repeats` blocks, the first at `stride` and `c_in → c_out`.
fn ir_stage(
    c_in: usize,
    (k, stride, c_out, repeats): (usize, usize, usize, usize),
    rng: &mut Rng,
) -> Sequential {
    (0..repeats).fold(Sequential::new(), |seq, i| {
        let (ci, s) = if i == 0 { (c_in, stride) } else { (c_out, 1) };
        seq.push(IrBlock::new(ci, c_out, k, s, rng))
    })
}

/// `pretrained.layer1`: the stem (`0` conv, `1` BN, `2` ReLU6) and stages 0 (`3`) and 1 (`4`).
pub struct Layer1 {
    /// `conv_stem`: 3×3 stride 2, 3 → 32.
    pub conv_stem: Conv2d,
    /// `bn1`.
    pub bn1: BatchNorm2d,
    /// Stage 0: one depthwise-separable block 32 → 24.
    pub stage0: Sequential,
    /// Stage 1: three inverted residuals 24 → 32.
    pub stage1: Sequential,
}

impl Module for Layer1 {
    fn children(&self, f: &mut dyn FnMut(&str, &dyn Module)) {
        f("0", &self.conv_stem);
        f("1", &self.bn1);
        f("3", &self.stage0);
        f("4", &self.stage1);
    }
}

impl Forward for Layer1 {
    fn forward(&self, x: &Var) -> Result<Var> {
        let y = conv_bn_act(&self.conv_stem, &self.bn1, x, Activation::Relu6)?;
        self.stage1.forward(&self.stage0.forward(&y)?)
    }
}

/// `pretrained`: the encoder's four taps.
pub struct Encoder {
    /// Stem and stages 0–1 (32 channels at H/4).
    pub layer1: Layer1,
    /// Stage 2 (48 at H/8).
    pub layer2: Sequential,
    /// Stages 3–4 (136 at H/16).
    pub layer3: Sequential,
    /// Stages 5–6 (384 at H/32).
    pub layer4: Sequential,
}

impl Encoder {
    fn new(rng: &mut Rng) -> Self {
        let layer1 = Layer1 {
            conv_stem: conv(3, 32, 3, 2, 1, rng),
            bn1: bn(32),
            stage0: Sequential::new().push(DsBlock::new(32, 24, rng)),
            stage1: ir_stage(24, STAGES[0], rng),
        };
        let mut c = STAGES[0].2;
        let mut stages = |n: std::ops::Range<usize>, rng: &mut Rng| {
            n.fold(Sequential::new(), |seq, s| {
                let st = ir_stage(c, STAGES[s], rng);
                c = STAGES[s].2;
                seq.push(st)
            })
        };
        let layer2 = stages(1..2, rng);
        let layer3 = stages(2..4, rng);
        let layer4 = stages(4..6, rng);
        Encoder {
            layer1,
            layer2,
            layer3,
            layer4,
        }
    }

    /// The four taps `[layer1, layer2, layer3, layer4]`.
    pub fn taps(&self, x: &Var) -> Result<[Var; 4]> {
        let l1 = self.layer1.forward(x)?;
        let l2 = self.layer2.forward(&l1)?;
        let l3 = self.layer3.forward(&l2)?;
        let l4 = self.layer4.forward(&l3)?;
        Ok([l1, l2, l3, l4])
    }
}

impl Module for Encoder {
    fn children(&self, f: &mut dyn FnMut(&str, &dyn Module)) {
        f("layer1", &self.layer1);
        f("layer2", &self.layer2);
        f("layer3", &self.layer3);
        f("layer4", &self.layer4);
    }
}

/// `ResidualConvUnit_custom` without BatchNorm: `x + conv2(relu(conv1(relu(x))))`.
pub struct ResidualConvUnit {
    /// First 3×3 conv (bias).
    pub conv1: Conv2d,
    /// Second 3×3 conv (bias).
    pub conv2: Conv2d,
}

impl ResidualConvUnit {
    fn new(c: usize, rng: &mut Rng) -> Self {
        let o = || Conv2dOptions::new().padding(1);
        ResidualConvUnit {
            conv1: Conv2d::new(c, c, 3, o(), true, rng),
            conv2: Conv2d::new(c, c, 3, o(), true, rng),
        }
    }
}

impl Module for ResidualConvUnit {
    fn children(&self, f: &mut dyn FnMut(&str, &dyn Module)) {
        f("conv1", &self.conv1);
        f("conv2", &self.conv2);
    }
}

impl Forward for ResidualConvUnit {
    fn forward(&self, x: &Var) -> Result<Var> {
        let y = self.conv1.forward(&x.relu())?;
        self.conv2.forward(&y.relu())?.add(x)
    }
}

/// `FeatureFusionBlock_custom`: `out_conv(up2(rcu2(a + rcu1(b))))`, `up2` bilinear ×2 with
/// `align_corners = True`.
pub struct FusionBlock {
    /// `resConfUnit1`, applied to the skip input.
    pub res_conf_unit1: ResidualConvUnit,
    /// `resConfUnit2`, applied to the sum.
    pub res_conf_unit2: ResidualConvUnit,
    /// `out_conv`: 1×1 with bias, `c → c/2` (`expand`) or `c → c`.
    pub out_conv: Conv2d,
}

impl FusionBlock {
    fn new(c: usize, c_out: usize, rng: &mut Rng) -> Self {
        FusionBlock {
            res_conf_unit1: ResidualConvUnit::new(c, rng),
            res_conf_unit2: ResidualConvUnit::new(c, rng),
            out_conv: Conv2d::new(c, c_out, 1, Conv2dOptions::new(), true, rng),
        }
    }

    /// The block on the path `a` and, except for `refinenet4`, the skip `b`.
    pub fn forward2(&self, a: &Var, b: Option<&Var>) -> Result<Var> {
        let sum = match b {
            Some(b) => a.add(&self.res_conf_unit1.forward(b)?)?,
            None => a.clone(),
        };
        let y = self.res_conf_unit2.forward(&sum)?.interpolate(
            InterpTarget::Scale(2.0, 2.0),
            InterpMode::Bilinear {
                align_corners: true,
            },
        )?;
        self.out_conv.forward(&y)
    }
}

impl Module for FusionBlock {
    fn children(&self, f: &mut dyn FnMut(&str, &dyn Module)) {
        f("resConfUnit1", &self.res_conf_unit1);
        f("resConfUnit2", &self.res_conf_unit2);
        f("out_conv", &self.out_conv);
    }
}

/// `scratch.output_conv`: `0` 3×3 64→32, (`1` bilinear ×2), `2` 3×3 32→32, (`3` ReLU), `4` 1×1
/// 32→1, (`5` ReLU).
pub struct OutputHead {
    /// `0`: 3×3, 64 → 32.
    pub conv0: Conv2d,
    /// `2`: 3×3, 32 → 32.
    pub conv2: Conv2d,
    /// `4`: 1×1, 32 → 1.
    pub conv4: Conv2d,
}

impl Module for OutputHead {
    fn children(&self, f: &mut dyn FnMut(&str, &dyn Module)) {
        f("0", &self.conv0);
        f("2", &self.conv2);
        f("4", &self.conv4);
    }
}

impl Forward for OutputHead {
    fn forward(&self, x: &Var) -> Result<Var> {
        let y = self.conv0.forward(x)?.interpolate(
            InterpTarget::Scale(2.0, 2.0),
            InterpMode::Bilinear {
                align_corners: false,
            },
        )?;
        let y = self.conv2.forward(&y)?.relu();
        Ok(self.conv4.forward(&y)?.relu())
    }
}

/// `scratch`: the decoder.
pub struct Decoder {
    /// `layer1_rn` … `layer4_rn`: 3×3 convs without bias from the taps to 64, 128, 256, 512.
    pub layer_rn: [Conv2d; 4],
    /// `refinenet1` … `refinenet4`.
    pub refinenet: [FusionBlock; 4],
    /// `output_conv`.
    pub output_conv: OutputHead,
}

impl Decoder {
    fn new(rng: &mut Rng) -> Self {
        let o = || Conv2dOptions::new().padding(1);
        let layer_rn = std::array::from_fn(|i| {
            Conv2d::new(TAP_CHANNELS[i], DECODER_CHANNELS[i], 3, o(), false, rng)
        });
        // refinenet1 keeps its 64 channels; the others halve theirs.
        let refinenet = std::array::from_fn(|i| {
            let c = DECODER_CHANNELS[i];
            FusionBlock::new(c, if i == 0 { c } else { c / 2 }, rng)
        });
        let f = DECODER_CHANNELS[0];
        let output_conv = OutputHead {
            conv0: Conv2d::new(f, f / 2, 3, o(), true, rng),
            conv2: Conv2d::new(f / 2, 32, 3, o(), true, rng),
            conv4: Conv2d::new(32, 1, 1, Conv2dOptions::new(), true, rng),
        };
        Decoder {
            layer_rn,
            refinenet,
            output_conv,
        }
    }
}

impl Module for Decoder {
    fn children(&self, f: &mut dyn FnMut(&str, &dyn Module)) {
        for (i, c) in self.layer_rn.iter().enumerate() {
            f(&format!("layer{}_rn", i + 1), c);
        }
        // The original builds refinenet4 first: its state keys run 4, 3, 2, 1.
        for (i, r) in self.refinenet.iter().enumerate().rev() {
            f(&format!("refinenet{}", i + 1), r);
        }
        f("output_conv", &self.output_conv);
    }
}

/// MiDaS v2.1 small: [`Encoder`] (`pretrained`) and [`Decoder`] (`scratch`).
pub struct MidasSmall {
    /// `pretrained`: EfficientNet-Lite3 up to its last stage.
    pub pretrained: Encoder,
    /// `scratch`: the refinement decoder.
    pub scratch: Decoder,
}

impl MidasSmall {
    /// A randomly initialised network (PyTorch's default conv initialisation, fresh BatchNorms).
    pub fn new(rng: &mut Rng) -> Self {
        MidasSmall {
            pretrained: Encoder::new(rng),
            scratch: Decoder::new(rng),
        }
    }
}

/// Checks that `shape` is an N×3×H×W batch with H and W positive multiples of 32.
pub fn check_input(shape: &[usize]) -> Result<()> {
    check_size("midas-small", shape, 3, "RGB", MIDAS_SMALL_SIZE_MULTIPLE)
}

impl Module for MidasSmall {
    fn children(&self, f: &mut dyn FnMut(&str, &dyn Module)) {
        f("pretrained", &self.pretrained);
        f("scratch", &self.scratch);
    }
}

impl Forward for MidasSmall {
    /// N×3×H×W (ImageNet-normalised RGB) → N×1×H×W relative inverse depth.
    fn forward(&self, x: &Var) -> Result<Var> {
        check_input(x.shape())?;
        let taps = self.pretrained.taps(x)?;
        let s = &self.scratch;
        let rn: Vec<Var> = taps
            .iter()
            .zip(&s.layer_rn)
            .map(|(t, c)| c.forward(t))
            .collect::<Result<_>>()?;
        let p4 = s.refinenet[3].forward2(&rn[3], None)?;
        let p3 = s.refinenet[2].forward2(&p4, Some(&rn[2]))?;
        let p2 = s.refinenet[1].forward2(&p3, Some(&rn[1]))?;
        let p1 = s.refinenet[0].forward2(&p2, Some(&rn[0]))?;
        s.output_conv.forward(&p1)
    }
}
