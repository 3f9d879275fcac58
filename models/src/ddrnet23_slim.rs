//! DDRNet-23-slim, the encoder of GuideDepth (docs/models/guidedepth.md; GuidedDecoding
//! `model/DDRNet_23_slim.py`, adopted from ydhongHIT/DDRNet): a dual-resolution ResNet with
//! bilateral fusions, a DAPPM context module on the low-resolution branch and a segmentation-style
//! head. `DualResNet_Backbone(features)` = `DualResNet(BasicBlock, [2,2,2,2], planes=32,
//! spp_planes=128, head_planes=64)`; the output is `features`×H/8×W/8.
//!
//! State names follow the PyTorch module (`conv1.0.weight`, `layer3_.1.bn2.running_var`,
//! `spp.scale1.3.weight`, `final_layer.conv2.bias`, …).

use fathom_autograd::Var;
use fathom_nn::layers::{conv_bn_act, Activation, BatchNorm2d, Conv2d, Sequential, Spatial};
use fathom_nn::{Forward, Module};
use fathom_tensor::kernels::conv::Activation as Fused;
use fathom_tensor::ops::nn::{InterpMode, InterpTarget, Pool2dOptions};
use fathom_tensor::{Error, Result, Rng};

use crate::kd_blocks::{bn, check_input, conv, kaiming_fan_out_convs};

const BILINEAR: InterpMode = InterpMode::Bilinear {
    align_corners: false,
};

/// `F.interpolate(x, size=(h, w), mode='bilinear')` (align_corners=False).
fn resize(x: &Var<f32>, h: usize, w: usize) -> Result<Var<f32>> {
    x.interpolate(InterpTarget::Size(h, w), BILINEAR)
}

/// `downsample = Sequential(Conv1×1(stride, no bias), BN)` of `_make_layer`.
fn downsample(c_in: usize, c_out: usize, stride: usize, rng: &mut Rng) -> Sequential {
    Sequential::new()
        .push(conv(c_in, c_out, 1, stride, 0, false, rng))
        .push(bn(c_out))
}

/// `BasicBlock` (expansion 1): conv3×3(s)·BN·ReLU·conv3×3·BN + shortcut, then ReLU unless
/// `no_relu` (the last block of every layer skips it).
pub struct BasicBlock {
    /// 3×3, stride s, no bias.
    pub conv1: Conv2d,
    /// After `conv1`.
    pub bn1: BatchNorm2d,
    /// 3×3, no bias.
    pub conv2: Conv2d,
    /// After `conv2`.
    pub bn2: BatchNorm2d,
    /// 1×1 conv (stride s) + BN when the stride or the width changes.
    pub downsample: Option<Sequential>,
    /// Skip the final ReLU.
    pub no_relu: bool,
}

impl BasicBlock {
    /// `BasicBlock(inplanes, planes, stride, downsample, no_relu)`.
    pub fn new(c_in: usize, c: usize, stride: usize, no_relu: bool, rng: &mut Rng) -> Self {
        let ds = (stride != 1 || c_in != c).then(|| downsample(c_in, c, stride, rng));
        BasicBlock {
            conv1: conv(c_in, c, 3, stride, 1, false, rng),
            bn1: bn(c),
            conv2: conv(c, c, 3, 1, 1, false, rng),
            bn2: bn(c),
            downsample: ds,
            no_relu,
        }
    }
}

impl Module for BasicBlock {
    fn children(&self, f: &mut dyn FnMut(&str, &dyn Module)) {
        f("conv1", &self.conv1);
        f("bn1", &self.bn1);
        f("conv2", &self.conv2);
        f("bn2", &self.bn2);
        if let Some(d) = &self.downsample {
            f("downsample", d);
        }
    }
}

impl Forward for BasicBlock {
    fn forward(&self, x: &Var<f32>) -> Result<Var<f32>> {
        let out = conv_bn_act(&self.conv1, &self.bn1, x, Fused::Relu)?;
        let out = conv_bn_act(&self.conv2, &self.bn2, &out, Fused::None)?;
        let residual = match &self.downsample {
            Some(d) => d.forward(x)?,
            None => x.clone(),
        };
        if self.no_relu {
            out.add(&residual)
        } else {
            out.add_relu(&residual)
        }
    }
}

/// The ResNet bottleneck: 1×1·BN·ReLU · 3×3(s)·BN·ReLU · 1×1→e·c·BN + shortcut, optionally
/// followed by a ReLU. DDRNet's (`new`) has expansion 2 and no final ReLU (`no_relu=True` is its
/// default and DDRNet never overrides it); torchvision's ResNet-50 block
/// ([`Bottleneck::torchvision`]) has expansion 4 and the ReLU. Both put the stride on the 3×3.
pub struct Bottleneck {
    /// 1×1, no bias.
    pub conv1: Conv2d,
    /// After `conv1`.
    pub bn1: BatchNorm2d,
    /// 3×3, stride s, no bias.
    pub conv2: Conv2d,
    /// After `conv2`.
    pub bn2: BatchNorm2d,
    /// 1×1 → e·c, no bias.
    pub conv3: Conv2d,
    /// After `conv3`.
    pub bn3: BatchNorm2d,
    /// 1×1 conv (stride s) + BN when the stride or the width changes.
    pub downsample: Option<Sequential>,
    /// A ReLU after the shortcut's addition.
    pub final_relu: bool,
}

impl Bottleneck {
    /// DDRNet's `Bottleneck(inplanes, planes, stride, downsample)`; the output has `2·planes`
    /// channels.
    pub fn new(c_in: usize, c: usize, stride: usize, rng: &mut Rng) -> Self {
        Bottleneck::with(c_in, c, stride, 2, false, rng)
    }

    /// torchvision's `Bottleneck(inplanes, planes, stride, downsample)` ("ResNet v1.5"); the
    /// output has `4·planes` channels.
    pub fn torchvision(c_in: usize, c: usize, stride: usize, rng: &mut Rng) -> Self {
        Bottleneck::with(c_in, c, stride, 4, true, rng)
    }

    fn with(c_in: usize, c: usize, stride: usize, e: usize, relu: bool, rng: &mut Rng) -> Self {
        let ds = (stride != 1 || c_in != e * c).then(|| downsample(c_in, e * c, stride, rng));
        Bottleneck {
            conv1: conv(c_in, c, 1, 1, 0, false, rng),
            bn1: bn(c),
            conv2: conv(c, c, 3, stride, 1, false, rng),
            bn2: bn(c),
            conv3: conv(c, e * c, 1, 1, 0, false, rng),
            bn3: bn(e * c),
            downsample: ds,
            final_relu: relu,
        }
    }
}

impl Module for Bottleneck {
    fn children(&self, f: &mut dyn FnMut(&str, &dyn Module)) {
        f("conv1", &self.conv1);
        f("bn1", &self.bn1);
        f("conv2", &self.conv2);
        f("bn2", &self.bn2);
        f("conv3", &self.conv3);
        f("bn3", &self.bn3);
        if let Some(d) = &self.downsample {
            f("downsample", d);
        }
    }
}

impl Forward for Bottleneck {
    fn forward(&self, x: &Var<f32>) -> Result<Var<f32>> {
        let out = conv_bn_act(&self.conv1, &self.bn1, x, Fused::Relu)?;
        let out = conv_bn_act(&self.conv2, &self.bn2, &out, Fused::Relu)?;
        let out = conv_bn_act(&self.conv3, &self.bn3, &out, Fused::None)?;
        let residual = match &self.downsample {
            Some(d) => d.forward(x)?,
            None => x.clone(),
        };
        if self.final_relu {
            out.add_relu(&residual)
        } else {
            out.add(&residual)
        }
    }
}

/// `_make_layer(BasicBlock, inplanes, planes, 2, stride)`: block 0 (with the shortcut) ends with
/// a ReLU, block 1 (the last) does not.
fn basic_layer(c_in: usize, c: usize, stride: usize, rng: &mut Rng) -> Sequential {
    Sequential::new()
        .push(BasicBlock::new(c_in, c, stride, false, rng))
        .push(BasicBlock::new(c, c, 1, true, rng))
}

/// `BN · ReLU · Conv(k, no bias)` as a `Sequential` named 0, 1, 2, optionally behind a pool
/// (then named 1, 2, 3), as DAPPM's branches are.
fn bn_relu_conv(
    pool: Option<Spatial>,
    c_in: usize,
    c_out: usize,
    k: usize,
    rng: &mut Rng,
) -> Sequential {
    let mut s = Sequential::new();
    if let Some(p) = pool {
        s = s.push(p);
    }
    s.push(bn(c_in))
        .push(Activation::Relu)
        .push(conv(c_in, c_out, k, 1, k / 2, false, rng))
}

/// Deep Aggregation Pyramid Pooling Module `DAPPM(inplanes, branch_planes, outplanes)`.
///
/// `y0 = scale0(x)`, `y_k = process_k(up(scale_k(x)) + y_{k−1})` (k = 1…4, bilinear up to x's
/// size), `out = compression(cat[y0…y4]) + shortcut(x)`. The average pools (5,2,2), (9,4,4),
/// (17,8,8) count the padding (`count_include_pad=True`); scale4 is a global average pool.
pub struct Dappm {
    /// `scale1` … `scale4`: pool · BN · ReLU · 1×1.
    pub scales: [Sequential; 4],
    /// `scale0`: BN · ReLU · 1×1.
    pub scale0: Sequential,
    /// `process1` … `process4`: BN · ReLU · 3×3.
    pub process: [Sequential; 4],
    /// BN(5·branch) · ReLU · 1×1 → outplanes.
    pub compression: Sequential,
    /// BN(inplanes) · ReLU · 1×1 → outplanes.
    pub shortcut: Sequential,
}

impl Dappm {
    /// `DAPPM(c_in, branch, c_out)`.
    pub fn new(c_in: usize, branch: usize, c_out: usize, rng: &mut Rng) -> Self {
        let avg = |k: usize, s: usize, p: usize| {
            Spatial::AvgPool2d(Pool2dOptions::new(k).stride(s).padding(p), true)
        };
        let scales = [
            bn_relu_conv(Some(avg(5, 2, 2)), c_in, branch, 1, rng),
            bn_relu_conv(Some(avg(9, 4, 4)), c_in, branch, 1, rng),
            bn_relu_conv(Some(avg(17, 8, 8)), c_in, branch, 1, rng),
            bn_relu_conv(Some(Spatial::AdaptiveAvgPool2d(1, 1)), c_in, branch, 1, rng),
        ];
        let scale0 = bn_relu_conv(None, c_in, branch, 1, rng);
        let process = [0, 1, 2, 3].map(|_| bn_relu_conv(None, branch, branch, 3, rng));
        Dappm {
            scales,
            scale0,
            process,
            compression: bn_relu_conv(None, 5 * branch, c_out, 1, rng),
            shortcut: bn_relu_conv(None, c_in, c_out, 1, rng),
        }
    }
}

impl Module for Dappm {
    fn children(&self, f: &mut dyn FnMut(&str, &dyn Module)) {
        for (i, s) in self.scales.iter().enumerate() {
            f(&format!("scale{}", i + 1), s);
        }
        f("scale0", &self.scale0);
        for (i, p) in self.process.iter().enumerate() {
            f(&format!("process{}", i + 1), p);
        }
        f("compression", &self.compression);
        f("shortcut", &self.shortcut);
    }
}

impl Forward for Dappm {
    fn forward(&self, x: &Var<f32>) -> Result<Var<f32>> {
        let (h, w) = (x.shape()[2], x.shape()[3]);
        let mut ys = vec![self.scale0.forward(x)?];
        for (scale, process) in self.scales.iter().zip(&self.process) {
            let up = resize(&scale.forward(x)?, h, w)?;
            let y = process.forward(&up.add(ys.last().expect("y0"))?)?;
            ys.push(y);
        }
        let refs: Vec<&Var<f32>> = ys.iter().collect();
        self.compression
            .forward(&Var::concat(&refs, 1)?)?
            .add(&self.shortcut.forward(x)?)
    }
}

/// DDRNet's `segmenthead(inplanes, interplanes, outplanes)` used as `final_layer`:
/// `conv2(relu(bn2(conv1(relu(bn1(x))))))`, conv1 3×3 without bias, conv2 1×1 with bias.
pub struct SegmentHead {
    /// BN(inplanes).
    pub bn1: BatchNorm2d,
    /// 3×3, no bias.
    pub conv1: Conv2d,
    /// BN(interplanes).
    pub bn2: BatchNorm2d,
    /// 1×1 with bias.
    pub conv2: Conv2d,
}

impl SegmentHead {
    /// `segmenthead(c_in, c_mid, c_out)`.
    pub fn new(c_in: usize, c_mid: usize, c_out: usize, rng: &mut Rng) -> Self {
        SegmentHead {
            bn1: bn(c_in),
            conv1: conv(c_in, c_mid, 3, 1, 1, false, rng),
            bn2: bn(c_mid),
            conv2: conv(c_mid, c_out, 1, 1, 0, true, rng),
        }
    }
}

impl Module for SegmentHead {
    fn children(&self, f: &mut dyn FnMut(&str, &dyn Module)) {
        f("bn1", &self.bn1);
        f("conv1", &self.conv1);
        f("bn2", &self.bn2);
        f("conv2", &self.conv2);
    }
}

impl Forward for SegmentHead {
    fn forward(&self, x: &Var<f32>) -> Result<Var<f32>> {
        let h = self.conv1.forward(&self.bn1.forward_act(x, Fused::Relu)?)?;
        self.conv2.forward(&self.bn2.forward_act(&h, Fused::Relu)?)
    }
}

/// DDRNet-23-slim (`DualResNet_Backbone(features)`, docs/models/guidedepth.md).
///
/// Input N×3×H×W with H and W multiples of 8 (the high-resolution branch is resized to exactly
/// H/8×W/8 and added to stride-2 outputs, which are ceil(n/2)); output N×`features`×H/8×W/8.
pub struct Ddrnet23Slim {
    /// Conv3×3 s2 3→32 (bias) · BN · ReLU · Conv3×3 s2 32→32 (bias) · BN · ReLU.
    pub conv1: Sequential,
    /// `layer1` … `layer4`: 2 BasicBlocks each (32, 32→64 s2, 64→128 s2, 128→256 s2).
    pub layers: [Sequential; 4],
    /// 1×1 128→64 · BN.
    pub compression3: Sequential,
    /// 1×1 256→64 · BN.
    pub compression4: Sequential,
    /// Conv3×3 s2 64→128 · BN.
    pub down3: Sequential,
    /// Conv3×3 s2 64→128 · BN · ReLU · Conv3×3 s2 128→256 · BN.
    pub down4: Sequential,
    /// High-resolution branch `layer3_`: 2 BasicBlocks(64).
    pub layer3_: Sequential,
    /// High-resolution branch `layer4_`: 2 BasicBlocks(64).
    pub layer4_: Sequential,
    /// Bottleneck 64→128.
    pub layer5_: Sequential,
    /// Bottleneck 256→512, stride 2.
    pub layer5: Sequential,
    /// DAPPM(512, 128, 128).
    pub spp: Dappm,
    /// segmenthead(128, 64, features).
    pub final_layer: SegmentHead,
}

impl Ddrnet23Slim {
    /// `DualResNet_Backbone(pretrained=False, features)`: convolutions kaiming-normal (fan_out,
    /// ReLU), BN weight 1 and bias 0, the two stem biases PyTorch's default.
    pub fn new(features: usize, rng: &mut Rng) -> Self {
        let planes = 32;
        let high = 2 * planes;
        let conv1 = Sequential::new()
            .push(conv(3, planes, 3, 2, 1, true, rng))
            .push(bn(planes))
            .push(Activation::Relu)
            .push(conv(planes, planes, 3, 2, 1, true, rng))
            .push(bn(planes))
            .push(Activation::Relu);
        let layers = [
            basic_layer(planes, planes, 1, rng),
            basic_layer(planes, 2 * planes, 2, rng),
            basic_layer(2 * planes, 4 * planes, 2, rng),
            basic_layer(4 * planes, 8 * planes, 2, rng),
        ];
        let compression3 = Sequential::new()
            .push(conv(4 * planes, high, 1, 1, 0, false, rng))
            .push(bn(high));
        let compression4 = Sequential::new()
            .push(conv(8 * planes, high, 1, 1, 0, false, rng))
            .push(bn(high));
        let down3 = Sequential::new()
            .push(conv(high, 4 * planes, 3, 2, 1, false, rng))
            .push(bn(4 * planes));
        let down4 = Sequential::new()
            .push(conv(high, 4 * planes, 3, 2, 1, false, rng))
            .push(bn(4 * planes))
            .push(Activation::Relu)
            .push(conv(4 * planes, 8 * planes, 3, 2, 1, false, rng))
            .push(bn(8 * planes));
        let layer3_ = basic_layer(2 * planes, high, 1, rng);
        let layer4_ = basic_layer(high, high, 1, rng);
        let layer5_ = Sequential::new().push(Bottleneck::new(high, high, 1, rng));
        let layer5 = Sequential::new().push(Bottleneck::new(8 * planes, 8 * planes, 2, rng));
        let spp = Dappm::new(16 * planes, 128, 4 * planes, rng);
        let final_layer = SegmentHead::new(4 * planes, 64, features, rng);
        let m = Ddrnet23Slim {
            conv1,
            layers,
            compression3,
            compression4,
            down3,
            down4,
            layer3_,
            layer4_,
            layer5_,
            layer5,
            spp,
            final_layer,
        };
        kaiming_fan_out_convs(&m, "", rng);
        m
    }

    /// Number of output channels (`features`, C0).
    pub fn out_channels(&self) -> usize {
        self.final_layer.conv2.weight.shape()[0]
    }
}

impl Module for Ddrnet23Slim {
    fn children(&self, f: &mut dyn FnMut(&str, &dyn Module)) {
        f("conv1", &self.conv1);
        for (i, l) in self.layers.iter().enumerate() {
            f(&format!("layer{}", i + 1), l);
        }
        f("compression3", &self.compression3);
        f("compression4", &self.compression4);
        f("down3", &self.down3);
        f("down4", &self.down4);
        f("layer3_", &self.layer3_);
        f("layer4_", &self.layer4_);
        f("layer5_", &self.layer5_);
        f("layer5", &self.layer5);
        f("spp", &self.spp);
        f("final_layer", &self.final_layer);
    }
}

impl Forward for Ddrnet23Slim {
    /// `DualResNet.forward` (docs/models/guidedepth.md): the compressions read L3 and L4 before the fusions add
    /// to them; every stage input is `relu(·)` of the previous (no-ReLU) block output.
    fn forward(&self, x: &Var<f32>) -> Result<Var<f32>> {
        let (_, h, w) = check_input("DDRNet23slim", x, 3)?;
        if h == 0 || w == 0 || h % 8 != 0 || w % 8 != 0 {
            return Err(Error::invalid(
                "DDRNet23slim",
                format!("input height and width must be positive multiples of 8, got {h}×{w}"),
            ));
        }
        let (ho, wo) = (h / 8, w / 8);
        let x = self.conv1.forward(x)?;
        let l1 = self.layers[0].forward(&x)?;
        let l2 = self.layers[1].forward(&l1.relu())?;
        let l2 = l2.relu();
        let l3 = self.layers[2].forward(&l2)?;
        let x_ = self.layer3_.forward(&l2)?;
        // Each fusion's sum is only ever read through a ReLU: `add_relu` makes both in one pass.
        let x = l3.add_relu(&self.down3.forward(&x_.relu())?)?;
        let x_ = x_.add_relu(&resize(&self.compression3.forward(&l3.relu())?, ho, wo)?)?;
        let l4 = self.layers[3].forward(&x)?;
        let x_ = self.layer4_.forward(&x_)?;
        let x = l4.add_relu(&self.down4.forward(&x_.relu())?)?;
        let x_ = x_.add_relu(&resize(&self.compression4.forward(&l4.relu())?, ho, wo)?)?;
        let x_ = self.layer5_.forward(&x_)?;
        let x = resize(&self.spp.forward(&self.layer5.forward(&x)?)?, ho, wo)?;
        self.final_layer.forward(&x.add(&x_)?)
    }
}
