//! DFNet, the depth filler network of TransCG (Fang et al., "TransCG: A Large-Scale Real-World
//! Dataset for Transparent Object Depth Completion and a Grasping Baseline", RA-L 2022;
//! `Galaxies99/TransCG`, `models/DFNet.py`): the depth-completion baseline of seed 004's
//! comparison. Facts and choices: docs/models/dfnet.md.
//!
//! An encoder–decoder of dense blocks over cat(RGB, raw depth), every stage re-reading the raw
//! depth at its own scale (nearest ×½ pyramid):
//! - `first`: 3×3 stride-2 conv 4 → 64 + BN + ReLU (every conv of the network has a bias; every
//!   "conv" below is 3×3 + BN + ReLU unless said);
//! - `dense{j}s` and `dense{j}` (j = 1, 2, 3): two branches of conv → [`DenseBlock`] on
//!   cat(h, depth_j) → conv 12 → 64; the skip branch keeps the scale, the main branch's last conv
//!   has stride 2;
//! - `dense4`: the same at H/16 with a stride-1 last conv;
//! - `updense{j}` (j = 1 … 4): cat(h, skip) (j > 1) → conv to 64 → dense block on
//!   cat(h, depth) → [`Duc`] (conv 12 → 256 + BN + ReLU, pixel shuffle ×2);
//! - `final`: conv 64 → 64 + BN + ReLU, then a 1×1 conv 64 → 1 with bias and no activation.
//!
//! The input is `N×4×H×W` (RGB in [0, 1], then the normalised depth) with H and W multiples of 16;
//! the output `N×1×H×W`. 1,251,197 parameters, the original's state keys.

use fathom_autograd::Var;
use fathom_nn::init;
use fathom_nn::layers::{conv_bn_act, BatchNorm2d, Conv2d};
use fathom_nn::{Forward, Module};
use fathom_tensor::kernels::conv::Activation;
use fathom_tensor::ops::nn::Conv2dOptions;
use fathom_tensor::{Result, Rng, Tensor};

use crate::fastdepth::ConvBnAct;
use crate::kd_blocks::check_size;

/// The parameter count of the default DFNet (64 hidden channels, L = 5, k = 12).
pub const DFNET_PARAMETERS: usize = 1_251_197;

/// Height and width of a DFNet input must be multiples of this (four halvings, four doublings,
/// skips concatenated).
pub const DFNET_SIZE_MULTIPLE: usize = 16;

/// Hidden channels of every stage.
pub const HIDDEN: usize = 64;
/// Layers of a dense block (L).
pub const DENSE_LAYERS: usize = 5;
/// Growth rate of a dense block (k): each layer adds k channels; the block returns the last k.
pub const GROWTH: usize = 12;

/// One layer of a [`DenseBlock`]: 1×1 conv to 4k + BN + ReLU, 3×3 conv to k + BN + ReLU
/// (`nn.Sequential` indices 0, 1, 3, 4; both convs Xavier-normal with zero bias, as the
/// original's `xavier_init`).
pub struct DenseLayer {
    /// 1×1 bottleneck conv + BN (indices 0, 1).
    pub bottleneck: (Conv2d, BatchNorm2d),
    /// 3×3 conv + BN (indices 3, 4).
    pub conv: (Conv2d, BatchNorm2d),
}

impl DenseLayer {
    fn new(c_in: usize, k: usize, rng: &mut Rng) -> Result<Self> {
        let xavier = |c: &Conv2d, rng: &mut Rng| -> Result<()> {
            c.weight
                .set(init::xavier_normal(&c.weight.shape(), 1.0, rng))?;
            if let Some(b) = &c.bias {
                b.set(Tensor::zeros(&b.shape()))?;
            }
            Ok(())
        };
        let c1 = Conv2d::new(c_in, 4 * k, 1, Conv2dOptions::new(), true, rng);
        let c2 = Conv2d::new(4 * k, k, 3, Conv2dOptions::new().padding(1), true, rng);
        xavier(&c1, rng)?;
        xavier(&c2, rng)?;
        Ok(DenseLayer {
            bottleneck: (c1, BatchNorm2d::new(4 * k)),
            conv: (c2, BatchNorm2d::new(k)),
        })
    }
}

impl Module for DenseLayer {
    fn children(&self, f: &mut dyn FnMut(&str, &dyn Module)) {
        f("0", &self.bottleneck.0);
        f("1", &self.bottleneck.1);
        f("3", &self.conv.0);
        f("4", &self.conv.1);
    }
}

impl Forward for DenseLayer {
    fn forward(&self, x: &Var) -> Result<Var> {
        let h = conv_bn_act(&self.bottleneck.0, &self.bottleneck.1, x, Activation::Relu)?;
        conv_bn_act(&self.conv.0, &self.conv.1, &h, Activation::Relu)
    }
}

/// TransCG's dense block (`models/dense.py`): layer i reads the concatenation of the block's
/// input and the outputs of layers 1 … i (`c + 1 + i·k` channels: the input is cat(h, depth));
/// the block returns only the last layer's k channels.
pub struct DenseBlock {
    /// `layers.0` … `layers.{L-1}`.
    pub layers: Vec<DenseLayer>,
}

impl DenseBlock {
    /// A block over `c + 1` input channels with `l` layers of growth `k`.
    pub fn new(c: usize, l: usize, k: usize, rng: &mut Rng) -> Result<Self> {
        let layers = (0..l)
            .map(|i| DenseLayer::new(c + 1 + i * k, k, rng))
            .collect::<Result<_>>()?;
        Ok(DenseBlock { layers })
    }
}

impl Module for DenseBlock {
    fn children(&self, f: &mut dyn FnMut(&str, &dyn Module)) {
        for (i, l) in self.layers.iter().enumerate() {
            f(&format!("layers.{i}"), l);
        }
    }
}

impl Forward for DenseBlock {
    fn forward(&self, x: &Var) -> Result<Var> {
        let mut features = vec![x.clone()];
        for layer in &self.layers {
            let input = if features.len() == 1 {
                features[0].clone()
            } else {
                Var::concat(&features.iter().collect::<Vec<_>>(), 1)?
            };
            features.push(layer.forward(&input)?);
        }
        Ok(features.pop().expect("at least one layer"))
    }
}

/// Dense upsampling convolution (`models/duc.py`): 3×3 conv to `c·r²` + BN + ReLU (`layer`),
/// then a pixel shuffle by r = 2.
pub struct Duc {
    /// `layer.{0,1}`.
    pub layer: ConvBnAct,
}

impl Module for Duc {
    fn children(&self, f: &mut dyn FnMut(&str, &dyn Module)) {
        f("layer", &self.layer);
    }
}

impl Forward for Duc {
    fn forward(&self, x: &Var) -> Result<Var> {
        self.layer.forward(x)?.pixel_shuffle(2)
    }
}

/// conv → dense block on cat(h, depth) → conv: one encoder branch (`dense{j}s`, `dense{j}`,
/// `dense4`), with its three modules' names.
pub struct DenseStage {
    /// `{name}_conv1`.
    pub conv1: ConvBnAct,
    /// `{name}`.
    pub dense: DenseBlock,
    /// `{name}_conv2` (stride 2 on the main branch of j = 1, 2, 3).
    pub conv2: ConvBnAct,
}

impl DenseStage {
    fn new(stride: usize, rng: &mut Rng) -> Result<Self> {
        Ok(DenseStage {
            conv1: ConvBnAct::biased(HIDDEN, HIDDEN, 3, 1, Activation::Relu, rng),
            dense: DenseBlock::new(HIDDEN, DENSE_LAYERS, GROWTH, rng)?,
            conv2: ConvBnAct::biased(GROWTH, HIDDEN, 3, stride, Activation::Relu, rng),
        })
    }

    fn forward(&self, h: &Var, depth: &Var) -> Result<Var> {
        let h = self.conv1.forward(h)?;
        let h = self.dense.forward(&Var::concat(&[&h, depth], 1)?)?;
        self.conv2.forward(&h)
    }

    fn children(&self, name: &str, f: &mut dyn FnMut(&str, &dyn Module)) {
        f(&format!("{name}_conv1"), &self.conv1);
        f(name, &self.dense);
        f(&format!("{name}_conv2"), &self.conv2);
    }
}

/// conv (on cat(h, skip) for j > 1) → dense block on cat(h, depth) → [`Duc`]: one decoder stage
/// `updense{j}`.
pub struct UpStage {
    /// `updense{j}_conv`.
    pub conv: ConvBnAct,
    /// `updense{j}`.
    pub dense: DenseBlock,
    /// `updense{j}_duc`.
    pub duc: Duc,
}

/// The final head: conv 64 → 64 + BN + ReLU (`final.0`, `final.1`), 1×1 conv 64 → 1 (`final.3`).
pub struct FinalHead {
    /// `final.0`, `final.1`.
    pub conv: ConvBnAct,
    /// `final.3`: no activation after it.
    pub out: Conv2d,
}

/// DFNet; see the module documentation.
pub struct DfNet {
    /// `first`.
    pub first: ConvBnAct,
    /// `dense1s`, `dense2s`, `dense3s`: the skip branches.
    pub skips: Vec<DenseStage>,
    /// `dense1`, `dense2`, `dense3`, `dense4`: the main branch.
    pub main: Vec<DenseStage>,
    /// `updense1` … `updense4`.
    pub up: Vec<UpStage>,
    /// `final`.
    pub head: FinalHead,
}

impl DfNet {
    /// A randomly initialised DFNet (PyTorch's default conv initialisation, Xavier-normal in the
    /// dense blocks, fresh BatchNorms).
    pub fn new(rng: &mut Rng) -> Result<Self> {
        let cbr = |c_in: usize, stride: usize, rng: &mut Rng| {
            ConvBnAct::biased(c_in, HIDDEN, 3, stride, Activation::Relu, rng)
        };
        let first = ConvBnAct::biased(4, HIDDEN, 3, 2, Activation::Relu, rng);
        let mut skips = vec![];
        let mut main = vec![];
        for _ in 0..3 {
            skips.push(DenseStage::new(1, rng)?);
            main.push(DenseStage::new(2, rng)?);
        }
        main.push(DenseStage::new(1, rng)?);
        let mut up = vec![];
        for j in 0..4 {
            up.push(UpStage {
                conv: cbr(if j == 0 { HIDDEN } else { 2 * HIDDEN }, 1, rng),
                dense: DenseBlock::new(HIDDEN, DENSE_LAYERS, GROWTH, rng)?,
                duc: Duc {
                    layer: ConvBnAct::biased(GROWTH, 4 * HIDDEN, 3, 1, Activation::Relu, rng),
                },
            });
        }
        let head = FinalHead {
            conv: cbr(HIDDEN, 1, rng),
            out: Conv2d::new(HIDDEN, 1, 1, Conv2dOptions::new(), true, rng),
        };
        Ok(DfNet {
            first,
            skips,
            main,
            up,
            head,
        })
    }
}

/// Checks that `shape` is an N×4×H×W batch with H and W positive multiples of 16.
pub fn check_input(shape: &[usize]) -> Result<()> {
    check_size("dfnet", shape, 4, "RGB and depth", DFNET_SIZE_MULTIPLE)
}

/// Every other row and column: `F.interpolate(x, scale_factor=0.5, mode="nearest")`, which reads
/// source index `2·i` (the sizes are even here).
fn half_nearest(x: &Var) -> Result<Var> {
    let (h, w) = (x.shape()[2], x.shape()[3]);
    x.slice(2, 0, h, 2)?.slice(3, 0, w, 2)
}

impl Module for DfNet {
    fn children(&self, f: &mut dyn FnMut(&str, &dyn Module)) {
        f("first", &self.first);
        for j in 0..3 {
            self.skips[j].children(&format!("dense{}s", j + 1), f);
            self.main[j].children(&format!("dense{}", j + 1), f);
        }
        self.main[3].children("dense4", f);
        for (j, u) in self.up.iter().enumerate() {
            f(&format!("updense{}_conv", j + 1), &u.conv);
            f(&format!("updense{}", j + 1), &u.dense);
            f(&format!("updense{}_duc", j + 1), &u.duc);
        }
        f("final.0", &self.head.conv.conv);
        f("final.1", &self.head.conv.bn);
        f("final.3", &self.head.out);
    }
}

impl Forward for DfNet {
    /// `N×4×H×W` (RGB, depth) → `N×1×H×W` depth in the input depth's units.
    fn forward(&self, x: &Var) -> Result<Var> {
        check_input(x.shape())?;
        let depth = x.narrow(1, 3, 1)?;
        let mut h = self.first.forward(x)?;
        let mut pyramid = vec![depth];
        for _ in 0..4 {
            let next = half_nearest(pyramid.last().expect("non-empty"))?;
            pyramid.push(next);
        }
        let mut skips = vec![];
        for j in 0..3 {
            skips.push(self.skips[j].forward(&h, &pyramid[j + 1])?);
            h = self.main[j].forward(&h, &pyramid[j + 1])?;
        }
        h = self.main[3].forward(&h, &pyramid[4])?;
        for (j, u) in self.up.iter().enumerate() {
            if j > 0 {
                h = Var::concat(&[&h, &skips[3 - j]], 1)?;
            }
            h = u.conv.forward(&h)?;
            h = u.dense.forward(&Var::concat(&[&h, &pyramid[4 - j]], 1)?)?;
            h = u.duc.forward(&h)?;
        }
        let h = self.head.conv.forward(&h)?;
        self.head.out.forward(&h)
    }
}
