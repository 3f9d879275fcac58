//! SRNet-Trans's building blocks (docs/models/srnet_trans.md): the conv unit of its stage-1
//! blocks (a spectrally normalised gated convolution, or a plain one without the attention
//! mechanism), the bottleneck residual block with optional geometric inputs (PENet's
//! `BasicBlockGeo` idea on the paper's 1×1–3×3–1×1 bottleneck), PENet's transposed-conv decoder
//! layer, and the geometric maps (the sparse-aware min pooling and the XYZ position map).

use fathom_autograd::Var;
use fathom_nn::layers::{
    activate, Activation, BatchNorm2d, Conv2d, ConvTranspose2d, SpectralGatedConv2d,
};
use fathom_nn::{Forward, Module};
use fathom_tensor::ops::nn::{Conv2dOptions, ConvTranspose2dOptions, Pool2dOptions};
use fathom_tensor::{Result, Rng, Tensor};

/// The convolution of a [`ConvUnit`].
pub enum UnitConv {
    /// `ELU(SN(conv_f)(x)) ⊙ σ(SN(conv_g)(x))` (the paper's attention mechanism, eq. of §3.2.1).
    Gated(SpectralGatedConv2d),
    /// A bias-free convolution (the variant without the attention mechanism, and stage 2).
    Plain(Conv2d),
}

/// A convolution followed by BatchNorm (and ReLU when asked): every convolutional layer of the
/// paper's blocks. State names `conv.…` (`conv.feature.weight_orig`, … when gated) and `bn.…`.
pub struct ConvUnit {
    /// The convolution.
    pub conv: UnitConv,
    /// Its BatchNorm.
    pub bn: BatchNorm2d,
}

impl ConvUnit {
    /// A `k×k` unit `c_in → c_out` with `stride` and padding `(k−1)/2`; gated (with biases, as
    /// DeepFill's gated convs) or plain (bias-free).
    pub fn new(
        c_in: usize,
        c_out: usize,
        k: usize,
        stride: usize,
        gated: bool,
        rng: &mut Rng,
    ) -> Self {
        let options = Conv2dOptions::new().stride(stride).padding((k - 1) / 2);
        let conv = if gated {
            UnitConv::Gated(SpectralGatedConv2d::new(c_in, c_out, k, options, rng))
        } else {
            UnitConv::Plain(Conv2d::new(c_in, c_out, k, options, false, rng))
        };
        ConvUnit {
            conv,
            bn: BatchNorm2d::new(c_out),
        }
    }

    /// `act(BN(conv(x)))`.
    pub fn forward_act(&self, x: &Var, act: Activation) -> Result<Var> {
        let y = match &self.conv {
            UnitConv::Gated(g) => g.forward(x)?,
            UnitConv::Plain(c) => return fathom_nn::layers::conv_bn_act(c, &self.bn, x, act),
        };
        self.bn.forward_act(&y, act)
    }
}

impl Module for ConvUnit {
    fn children(&self, f: &mut dyn FnMut(&str, &dyn Module)) {
        match &self.conv {
            UnitConv::Gated(g) => f("conv", g),
            UnitConv::Plain(c) => f("conv", c),
        }
        f("bn", &self.bn);
    }
}

/// The bottleneck residual block: `conv1` 1×1 (`c_in [+ 3] → mid`), `conv2` 3×3 with the stride
/// (`mid → mid`), `conv3` 1×1 (`mid [+ 3] → c_out`), each with BatchNorm and ReLU except the
/// last, whose ReLU follows the residual sum; the shortcut is a 1×1 conv + BN (of the input with
/// its geometry) when the stride or the width changes. With geometry (stage 2) the XYZ map at
/// the input scale is concatenated before `conv1` and the shortcut, the one at the output scale
/// before `conv3` — PENet's `BasicBlockGeo` places them before its two convs the same way.
pub struct Bottleneck {
    /// 1×1 reduction.
    pub conv1: ConvUnit,
    /// 3×3, strided.
    pub conv2: ConvUnit,
    /// 1×1 expansion.
    pub conv3: ConvUnit,
    /// The projection shortcut (plain conv + BN), when shapes change.
    pub downsample: Option<(Conv2d, BatchNorm2d)>,
}

impl Bottleneck {
    /// A block `c_in → c_out` with `stride`; `gated` convs (stage 1) or plain ones; `geo`: the
    /// block reads XYZ maps (3 channels each). The middle width is `c_out/2` **[ours]**.
    pub fn new(
        c_in: usize,
        c_out: usize,
        stride: usize,
        gated: bool,
        geo: bool,
        rng: &mut Rng,
    ) -> Self {
        let g = if geo { 3 } else { 0 };
        let mid = (c_out / 2).max(1);
        let downsample = (stride != 1 || c_in != c_out).then(|| {
            let o = Conv2dOptions::new().stride(stride);
            (
                Conv2d::new(c_in + g, c_out, 1, o, false, rng),
                BatchNorm2d::new(c_out),
            )
        });
        Bottleneck {
            conv1: ConvUnit::new(c_in + g, mid, 1, 1, gated, rng),
            conv2: ConvUnit::new(mid, mid, 3, stride, gated, rng),
            conv3: ConvUnit::new(mid + g, c_out, 1, 1, gated, rng),
            downsample,
        }
    }

    /// The block on `x`, with the XYZ maps at the input and output scales when it has geometry.
    pub fn forward_geo(&self, x: &Var, geo: Option<(&Var, &Var)>) -> Result<Var> {
        let input = match geo {
            Some((g_in, _)) => Var::concat(&[x, g_in], 1)?,
            None => x.clone(),
        };
        let h = self.conv1.forward_act(&input, Activation::Relu)?;
        let h = self.conv2.forward_act(&h, Activation::Relu)?;
        let h = match geo {
            Some((_, g_out)) => Var::concat(&[&h, g_out], 1)?,
            None => h,
        };
        let h = self.conv3.forward_act(&h, Activation::None)?;
        let identity = match &self.downsample {
            Some((conv, bn)) => fathom_nn::layers::conv_bn_act(conv, bn, &input, Activation::None)?,
            None => x.clone(),
        };
        Ok(activate(&h.add(&identity)?, Activation::Relu))
    }
}

impl Module for Bottleneck {
    fn children(&self, f: &mut dyn FnMut(&str, &dyn Module)) {
        f("conv1", &self.conv1);
        f("conv2", &self.conv2);
        f("conv3", &self.conv3);
        if let Some((conv, bn)) = &self.downsample {
            f("downsample.0", conv);
            f("downsample.1", bn);
        }
    }
}

/// PENet's `deconvbnrelu`: a bias-free 5×5 transposed conv with stride 2, padding 2, output
/// padding 1 (exactly doubling the size), BatchNorm and ReLU. State names `0.weight`, `1.…`.
pub struct DeconvBnRelu {
    /// The transposed convolution.
    pub deconv: ConvTranspose2d,
    /// Its BatchNorm.
    pub bn: BatchNorm2d,
}

impl DeconvBnRelu {
    /// `c_in → c_out`, ×2.
    pub fn new(c_in: usize, c_out: usize, rng: &mut Rng) -> Self {
        let o = ConvTranspose2dOptions::new()
            .stride(2)
            .padding(2)
            .output_padding(1);
        DeconvBnRelu {
            deconv: ConvTranspose2d::new(c_in, c_out, 5, o, false, rng),
            bn: BatchNorm2d::new(c_out),
        }
    }
}

impl Module for DeconvBnRelu {
    fn children(&self, f: &mut dyn FnMut(&str, &dyn Module)) {
        f("0", &self.deconv);
        f("1", &self.bn);
    }
}

impl Forward for DeconvBnRelu {
    fn forward(&self, x: &Var) -> Result<Var> {
        self.bn
            .forward_act(&self.deconv.forward(x)?, Activation::Relu)
    }
}

/// PENet's `SparseDownSampleClose` on a sparse depth map (`N×1×H×W`, 0 = missing): each 2×2
/// window keeps its **smallest** valid depth (the nearest surface; the paper's minimum pooling),
/// 0 when it has none. Odd trailing rows and columns are dropped, as `MaxPool2d(2, 2)`.
pub fn sparse_min_pool(depth: &Tensor<f32>) -> Result<Tensor<f32>> {
    // max(−d − 600·missing) over the window, negated; PENet's encoding with its 600 m cap.
    const LARGE: f32 = 600.0;
    let encoded = depth.map(|d| if d > 0.0 { -d } else { -LARGE });
    let (pooled, _) = encoded.max_pool2d(&Pool2dOptions::new(2).stride(2))?;
    Ok(pooled.map(|v| if v <= -LARGE { 0.0 } else { -v }))
}

/// The XYZ position map `(Z·r_x, Z·r_y, Z)` (`N×3×H×W`) of depth `z` (`N×1×H×W`) and camera
/// rays `r` (`N×2×H×W`, `((u − c_x)/f_x, (v − c_y)/f_y)` at the pixels' full-resolution
/// coordinates): the paper's `X = (u − u₀)Z/f_x`, `Y = (v − v₀)Z/f_y`.
pub fn xyz_map(z: &Tensor<f32>, rays: &Tensor<f32>) -> Result<Tensor<f32>> {
    let x = z.mul(&rays.narrow(1, 0, 1)?)?;
    let y = z.mul(&rays.narrow(1, 1, 1)?)?;
    Tensor::concat(&[&x, &y, z], 1)
}

/// The XYZ maps at full resolution and at ½ … 1/32: depth by [`sparse_min_pool`], rays by 2×2
/// average pooling (the rays of each window's centre, PENet's pooled `u`, `v`).
pub fn xyz_pyramid(sparse: &Tensor<f32>, rays: &Tensor<f32>, levels: usize) -> Result<Vec<Var>> {
    let mut out = Vec::with_capacity(levels);
    let (mut z, mut r) = (sparse.clone(), rays.clone());
    for level in 0..levels {
        if level > 0 {
            z = sparse_min_pool(&z)?;
            r = r.avg_pool2d(&Pool2dOptions::new(2).stride(2), true)?;
        }
        out.push(Var::constant(xyz_map(&z, &r)?));
    }
    Ok(out)
}
