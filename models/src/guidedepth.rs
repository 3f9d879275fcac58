//! GuideDepth and GuideDepth-S (Rudolph et al., ICRA 2022; docs/models/guidedepth.md; GuidedDecoding
//! `model/GuideDepth.py`, `model/modules.py`): a DDRNet-23-slim encoder at H/8 and three Guided
//! Upsampling Blocks that refine the depth features with the RGB image at H/4, H/2 and H.
//!
//! **Output convention** (docs/models/guidedepth.md): the network predicts *normalised inverse depth*
//! `D/d ∈ [1, 100]` (D = 10 m for NYU, 80 m for KITTI) with no output activation; use
//! [`inverse_depth_to_metres`] to get metres and [`metres_to_inverse_depth`] to build targets.

use fathom_autograd::Var;
use fathom_nn::layers::{Activation, Conv2d, Linear, Sequential};
use fathom_nn::{Forward, Module};
use fathom_tensor::ops::nn::{InterpMode, InterpTarget};
use fathom_tensor::{Error, Result, Rng, Tensor};

use crate::ddrnet23_slim::Ddrnet23Slim;
use crate::kd_blocks::{bn, check_input, conv};

/// `SELayer(channel, reduction)` of GuidedDecoding `modules.py`: `x · sigmoid(fc(mean_hw(x)))`
/// with `fc = Linear(c, c/r, no bias) · ReLU · Linear(c/r, c, no bias) · Sigmoid`.
pub struct SeLayer {
    /// `fc.0` and `fc.2` (no biases).
    pub fc: Sequential,
}

impl SeLayer {
    /// `SELayer(c, reduction)`.
    pub fn new(c: usize, reduction: usize, rng: &mut Rng) -> Self {
        let mid = c / reduction;
        SeLayer {
            fc: Sequential::new()
                .push(Linear::new(c, mid, false, rng))
                .push(Activation::Relu)
                .push(Linear::new(mid, c, false, rng))
                .push(Activation::Sigmoid),
        }
    }
}

impl Module for SeLayer {
    fn children(&self, f: &mut dyn FnMut(&str, &dyn Module)) {
        f("fc", &self.fc);
    }
}

impl Forward for SeLayer {
    fn forward(&self, x: &Var<f32>) -> Result<Var<f32>> {
        let (n, c) = (x.shape()[0], x.shape()[1]);
        let y = x.mean(&[2, 3], false)?;
        let y = self.fc.forward(&y)?.reshape(&[n, c, 1, 1])?;
        x.mul(&y)
    }
}

/// `Conv3×3 c_in→e · BN · ReLU · Conv1×1 e→c_out · BN · ReLU` (all convs with bias), the
/// `feature_conv`, `guide_conv` and `comb_conv` stages of the GUB.
fn conv_stage(c_in: usize, e: usize, c_out: usize, rng: &mut Rng) -> Sequential {
    Sequential::new()
        .push(conv(c_in, e, 3, 1, 1, true, rng))
        .push(bn(e))
        .push(Activation::Relu)
        .push(conv(e, c_out, 1, 1, 0, true, rng))
        .push(bn(c_out))
        .push(Activation::Relu)
}

/// Guided Upsampling Block `Guided_Upsampling_Block(in_features=Ci, expand_features=E,
/// out_features=Co, kernel_size=3, channel_attention=True, guidance_type='full',
/// guide_features=3)` (docs/models/guidedepth.md, paper Fig. 2 of GuideDepth):
/// `reduce(comb_conv(SE(cat[feature_conv(depth), guide_conv(guide)])) + depth)`.
pub struct GuidedUpsamplingBlock {
    /// On the depth features: Ci → E → E/2.
    pub feature_conv: Sequential,
    /// On the RGB guide: 3 → E → E/2.
    pub guide_conv: Sequential,
    /// E → E → Ci.
    pub comb_conv: Sequential,
    /// 1×1 Ci → Co with bias.
    pub reduce: Conv2d,
    /// Channel attention on the E concatenated channels (reduction 1).
    pub se_block: SeLayer,
}

impl GuidedUpsamplingBlock {
    /// `GUB(in=c_in, expand=e, out=c_out)` with PyTorch's default initialisation.
    pub fn new(c_in: usize, e: usize, c_out: usize, rng: &mut Rng) -> Self {
        let half = e / 2;
        GuidedUpsamplingBlock {
            feature_conv: conv_stage(c_in, e, half, rng),
            guide_conv: conv_stage(3, e, half, rng),
            comb_conv: conv_stage(2 * half, e, c_in, rng),
            reduce: conv(c_in, c_out, 1, 1, 0, true, rng),
            se_block: SeLayer::new(2 * half, 1, rng),
        }
    }

    /// `forward(guide, depth)`: `guide` N×3×H×W, `depth` N×Ci×H×W → N×Co×H×W.
    pub fn forward(&self, guide: &Var<f32>, depth: &Var<f32>) -> Result<Var<f32>> {
        if guide.shape()[2..] != depth.shape()[2..] {
            return Err(Error::mismatch(
                "GuidedUpsamplingBlock",
                guide.shape(),
                depth.shape(),
                "the guide and the depth features must have the same height and width",
            ));
        }
        let x = self.feature_conv.forward(depth)?;
        let y = self.guide_conv.forward(guide)?;
        let xy = self.se_block.forward(&Var::concat(&[&x, &y], 1)?)?;
        let residual = self.comb_conv.forward(&xy)?;
        self.reduce.forward(&residual.add(depth)?)
    }
}

impl Module for GuidedUpsamplingBlock {
    fn children(&self, f: &mut dyn FnMut(&str, &dyn Module)) {
        f("feature_conv", &self.feature_conv);
        f("guide_conv", &self.guide_conv);
        f("comb_conv", &self.comb_conv);
        f("reduce", &self.reduce);
        f("SE_block", &self.se_block);
    }
}

/// GuideDepth (docs/models/guidedepth.md): `feature_extractor` (DDRNet-23-slim) and `up_1`, `up_2`, `up_3`.
pub struct GuideDepth {
    /// DDRNet-23-slim with C0 = `up_features[0]` outputs.
    pub feature_extractor: Ddrnet23Slim,
    /// Refines at H/4 with the nearest-downsampled image x/4.
    pub up_1: GuidedUpsamplingBlock,
    /// Refines at H/2 with x/2.
    pub up_2: GuidedUpsamplingBlock,
    /// Refines at H with x; outputs 1 channel.
    pub up_3: GuidedUpsamplingBlock,
}

/// The activations of one GuideDepth pass, for the KD student's taps.
pub struct GuideDepthTaps {
    /// `up_1` output, N×up_features[1]×H/4×W/4.
    pub up_1: Var<f32>,
    /// `up_2` output, N×up_features[2]×H/2×W/2.
    pub up_2: Var<f32>,
    /// `up_3` output, N×1×H×W (the network output).
    pub up_3: Var<f32>,
}

impl GuideDepth {
    /// `GuideDepth(pretrained=False, up_features, inner_features)`.
    pub fn with_features(up: [usize; 3], inner: [usize; 3], rng: &mut Rng) -> Self {
        GuideDepth {
            feature_extractor: Ddrnet23Slim::new(up[0], rng),
            up_1: GuidedUpsamplingBlock::new(up[0], inner[0], up[1], rng),
            up_2: GuidedUpsamplingBlock::new(up[1], inner[1], up[2], rng),
            up_3: GuidedUpsamplingBlock::new(up[2], inner[2], 1, rng),
        }
    }

    /// GuideDepth: `up_features = inner_features = [64, 32, 16]` (5,824,513 parameters).
    pub fn new(rng: &mut Rng) -> Self {
        Self::with_features([64, 32, 16], [64, 32, 16], rng)
    }

    /// GuideDepth-S: `up_features = inner_features = [32, 8, 4]` (5,723,273 parameters).
    pub fn small(rng: &mut Rng) -> Self {
        Self::with_features([32, 8, 4], [32, 8, 4], rng)
    }

    /// The forward pass returning the `up_1`, `up_2` and `up_3` activations (docs/models/guidedepth.md):
    /// `y = E(x)`, `y = up_1(x/4, bilinear×2(y))`, `up_2(x/2, bilinear×2(y))`,
    /// `up_3(x, bilinear×2(y))`, with the guides `F.interpolate(x, scale_factor=0.5 / 0.25)`
    /// in the default *nearest* mode.
    pub fn forward_taps(&self, x: &Var<f32>) -> Result<GuideDepthTaps> {
        let (_, h, w) = check_input("GuideDepth", x, 3)?;
        if h == 0 || w == 0 || h % 8 != 0 || w % 8 != 0 {
            return Err(Error::invalid(
                "GuideDepth",
                format!("input height and width must be positive multiples of 8, got {h}×{w}"),
            ));
        }
        let up2 = |t: &Var<f32>| {
            t.interpolate(
                InterpTarget::Scale(2.0, 2.0),
                InterpMode::Bilinear {
                    align_corners: false,
                },
            )
        };
        let y = self.feature_extractor.forward(x)?;
        let x_half = x.interpolate(InterpTarget::Scale(0.5, 0.5), InterpMode::Nearest)?;
        let x_quarter = x.interpolate(InterpTarget::Scale(0.25, 0.25), InterpMode::Nearest)?;
        let y1 = self.up_1.forward(&x_quarter, &up2(&y)?)?;
        let y2 = self.up_2.forward(&x_half, &up2(&y1)?)?;
        let y3 = self.up_3.forward(x, &up2(&y2)?)?;
        Ok(GuideDepthTaps {
            up_1: y1,
            up_2: y2,
            up_3: y3,
        })
    }
}

impl Module for GuideDepth {
    fn children(&self, f: &mut dyn FnMut(&str, &dyn Module)) {
        f("feature_extractor", &self.feature_extractor);
        f("up_1", &self.up_1);
        f("up_2", &self.up_2);
        f("up_3", &self.up_3);
    }
}

impl Forward for GuideDepth {
    /// N×3×H×W RGB in [0, 1] (no mean/std normalisation; H, W multiples of 8) → N×1×H×W
    /// normalised inverse depth (see the module docs).
    fn forward(&self, x: &Var<f32>) -> Result<Var<f32>> {
        Ok(self.forward_taps(x)?.up_3)
    }
}

/// GuidedDecoding's output to metres (docs/models/guidedepth.md, `inference.py`):
/// `d = clamp(D / out, D/100, D)`.
pub fn inverse_depth_to_metres(out: &Tensor<f32>, max_depth: f32) -> Tensor<f32> {
    let lo = max_depth / 100.0;
    out.map(move |v| (max_depth / v).clamp(lo, max_depth))
}

/// GuidedDecoding's training target (docs/models/guidedepth.md, `data/transforms.py`): `D / clamp(d, D/100, D)`,
/// normalised inverse depth in [1, 100]; zeros (missing depth) stay 0.
pub fn metres_to_inverse_depth(depth: &Tensor<f32>, max_depth: f32) -> Tensor<f32> {
    let lo = max_depth / 100.0;
    depth.map(move |d| {
        if d == 0.0 {
            0.0
        } else {
            max_depth / d.clamp(lo, max_depth)
        }
    })
}
