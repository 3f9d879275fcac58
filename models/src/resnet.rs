//! torchvision's ResNet-34 and ResNet-50 (He et al. 2016, "Deep Residual Learning for Image
//! Recognition", Table 1; torchvision `models/resnet.py`), the encoders of seed 001's Dynamic
//! U-Net (docs/models/resnet.md).
//!
//! - stem: conv 7×7 stride 2 (64, no bias) · BN · ReLU · max-pool 3×3 stride 2 padding 1;
//! - `layer1`…`layer4`: [3, 4, 6, 3] blocks of 64, 128, 256, 512 planes, stride 2 at the first
//!   block of `layer2`…`layer4`; [`BasicBlock`] (expansion 1) for ResNet-34,
//!   [`Bottleneck::torchvision`] (expansion 4, the stride on its 3×3 conv: torchvision's "ResNet
//!   v1.5") for ResNet-50 (both blocks shared with DDRNet, `crate::ddrnet23_slim`); a
//!   `downsample` shortcut (1×1 conv with the stride · BN) where the stride or width changes;
//! - head: global average pool · `fc` (512·expansion → classes).
//!
//! State names are torchvision's (`conv1.weight`, `layer1.0.conv1.weight`,
//! `layer2.0.downsample.0.weight`, `layer4.2.bn3.running_var`, `fc.bias`, …), so a converted
//! torchvision checkpoint loads strictly. Initialisation as torchvision's: convs
//! `kaiming_normal_(mode='fan_out', nonlinearity='relu')`, BatchNorm γ = 1, β = 0, `fc` PyTorch's
//! default (`zero_init_residual=False`).

use fathom_autograd::Var;
use fathom_nn::layers::{conv_bn_act, BatchNorm2d, Conv2d, Linear, Sequential};
use fathom_nn::{Forward, Module};
use fathom_tensor::kernels::conv::Activation as Fused;
use fathom_tensor::ops::nn::Pool2dOptions;
use fathom_tensor::{Error, Result, Rng};

use crate::ddrnet23_slim::{BasicBlock, Bottleneck};
use crate::kd_blocks::{bn, check_input, conv, kaiming_fan_out_convs};

/// The two depths of seed 001.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ResNetDepth {
    /// ResNet-34: [`BasicBlock`] × [3, 4, 6, 3], 512 output channels (21,797,672 parameters with
    /// the 1000-class head).
    R34,
    /// ResNet-50: [`Bottleneck`] × [3, 4, 6, 3], 2048 output channels (25,557,032 parameters).
    R50,
}

impl ResNetDepth {
    /// Output channels of a block per plane: 1 (`BasicBlock`) or 4 (`Bottleneck`).
    pub fn expansion(self) -> usize {
        match self {
            ResNetDepth::R34 => 1,
            ResNetDepth::R50 => 4,
        }
    }

    /// Channels of `layer4`'s output (the input of `fc`).
    pub fn out_channels(self) -> usize {
        512 * self.expansion()
    }

    /// The model's name in errors and tables.
    pub fn name(self) -> &'static str {
        match self {
            ResNetDepth::R34 => "resnet34",
            ResNetDepth::R50 => "resnet50",
        }
    }
}

/// The feature maps a U-Net taps, each after its stage's last ReLU.
pub struct ResNetFeatures {
    /// Stem output (conv1 · bn1 · ReLU): 64 × H/2 × W/2.
    pub stem: Var<f32>,
    /// `layer1`…`layer4` outputs: H/4, H/8, H/16, H/32 (64/128/256/512 channels, ×4 for ResNet-50).
    pub layers: [Var<f32>; 4],
}

/// torchvision's `ResNet` at depth 34 or 50.
pub struct ResNet {
    /// Which ResNet.
    pub depth: ResNetDepth,
    /// 7×7 stride 2, 3 → 64, no bias.
    pub conv1: Conv2d,
    /// After `conv1`.
    pub bn1: BatchNorm2d,
    /// `layer1`…`layer4`, blocks named `0`, `1`, ….
    pub layers: [Sequential; 4],
    /// The classifier, `out_channels → classes`; `None` in a [`ResNet::body`].
    pub fc: Option<Linear>,
}

/// Blocks per stage of both depths (Table 1 of the paper).
const BLOCKS: [usize; 4] = [3, 4, 6, 3];
/// Planes per stage.
const PLANES: [usize; 4] = [64, 128, 256, 512];

impl ResNet {
    /// `torchvision.models.resnet34(num_classes=classes)` / `resnet50(…)` with torchvision's
    /// initialisation.
    pub fn new(depth: ResNetDepth, classes: usize, rng: &mut Rng) -> Self {
        Self::build(depth, Some(classes), rng)
    }

    /// The body a U-Net keeps (fastai's `create_body(resnet, cut=-2)`: no average pool, no
    /// `fc`), with torchvision's initialisation and the random draws of `ResNet::new` but the
    /// classifier's.
    pub fn body(depth: ResNetDepth, rng: &mut Rng) -> Self {
        Self::build(depth, None, rng)
    }

    fn build(depth: ResNetDepth, classes: Option<usize>, rng: &mut Rng) -> Self {
        let conv1 = conv(3, 64, 7, 2, 3, false, rng);
        let mut c_in = 64;
        let layers = std::array::from_fn(|i| {
            let mut layer = Sequential::new();
            for b in 0..BLOCKS[i] {
                let stride = if i > 0 && b == 0 { 2 } else { 1 };
                layer = match depth {
                    ResNetDepth::R34 => {
                        layer.push(BasicBlock::new(c_in, PLANES[i], stride, false, rng))
                    }
                    ResNetDepth::R50 => {
                        layer.push(Bottleneck::torchvision(c_in, PLANES[i], stride, rng))
                    }
                };
                c_in = PLANES[i] * depth.expansion();
            }
            layer
        });
        let fc = classes.map(|c| Linear::new(depth.out_channels(), c, true, rng));
        let net = ResNet {
            depth,
            conv1,
            bn1: bn(64),
            layers,
            fc,
        };
        kaiming_fan_out_convs(&net, "", rng);
        net
    }

    /// The stem and the four stages' outputs of an N×3×H×W image batch (no pooling, no `fc`).
    pub fn features(&self, x: &Var<f32>) -> Result<ResNetFeatures> {
        check_input(self.depth.name(), x, 3)?;
        let stem = conv_bn_act(&self.conv1, &self.bn1, x, Fused::Relu)?;
        let pooled = stem.max_pool2d(&Pool2dOptions::new(3).stride(2).padding(1))?;
        let l1 = self.layers[0].forward(&pooled)?;
        let l2 = self.layers[1].forward(&l1)?;
        let l3 = self.layers[2].forward(&l2)?;
        let l4 = self.layers[3].forward(&l3)?;
        Ok(ResNetFeatures {
            stem,
            layers: [l1, l2, l3, l4],
        })
    }

    /// Class logits (N × classes) from [`ResNet::features`]: global average pool of `layer4`,
    /// then `fc` (an error for a [`ResNet::body`]).
    pub fn head(&self, f: &ResNetFeatures) -> Result<Var<f32>> {
        let Some(fc) = &self.fc else {
            return Err(Error::invalid(
                self.depth.name(),
                "this ResNet is a body without the classifier (ResNet::body)",
            ));
        };
        let pooled = f.layers[3].adaptive_avg_pool2d(1, 1)?.flatten_from(1)?;
        fc.forward(&pooled)
    }
}

impl Module for ResNet {
    fn children(&self, f: &mut dyn FnMut(&str, &dyn Module)) {
        f("conv1", &self.conv1);
        f("bn1", &self.bn1);
        for (i, l) in self.layers.iter().enumerate() {
            f(&format!("layer{}", i + 1), l);
        }
        if let Some(fc) = &self.fc {
            f("fc", fc);
        }
    }
}

impl Forward for ResNet {
    /// Class logits, N × classes.
    fn forward(&self, x: &Var<f32>) -> Result<Var<f32>> {
        self.head(&self.features(x)?)
    }
}
