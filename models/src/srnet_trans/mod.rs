//! SRNet-Trans (seed 004; facts and choices in docs/models/srnet_trans.md): two-stage depth
//! completion of transparent objects.
//!
//! - **Stage 1, semantic guidance** (§3.2.1): `cat(RGB, sparse depth)` → a 5×5 conv unit, ten
//!   bottleneck residual blocks (two per scale, the first of each pair with stride 2, down to
//!   1/32) whose convolutions are spectrally normalised gated convolutions, SAGAN
//!   self-attention at 1/32, and a decoder of five ×2 transposed convs with additive skips and a
//!   3×3 output conv: depth `D₁`.
//! - **Stage 2, depth guidance** (§3.2.2): `cat(sparse depth, D₁)` → the same encoder–decoder
//!   with plain convs, each block reading the XYZ position map of the min-pooled sparse depth at
//!   its scales (geometric convolution), and stage 1's decoder features concatenated into its
//!   encoder at ½ … 1/16 (decoder–encoder fusion): depth `D₂`.
//! - **Fusion** (§3.2.2): `D = (e^{C₁}D₁ + e^{C₂}D₂)/(e^{C₁} + e^{C₂} + ε)` with confidences
//!   `Cᵢ = σ(conv₁ₓ₁(·))` of each stage's last decoder features.
//!
//! [`SrnetTransConfig`] switches the ablation's variants (§4.3): without the attention
//! mechanism, stage 1 without the sparse depth, stage 2 without `D₁`, and M5's guidance map.
//!
//! Input sizes are multiples of 32. The layout of both stages follows PENet's ENet (Hu et al.,
//! ICRA 2021), the network the paper's description matches; every width and every placement
//! the paper leaves open is marked **[ours]** where it is made.

pub mod blocks;

use fathom_autograd::Var;
use fathom_nn::layers::{Activation, Conv2d, SelfAttention};
use fathom_nn::{Forward, Module};
use fathom_tensor::ops::nn::Conv2dOptions;
use fathom_tensor::{Error, Result, Rng, Tensor};

pub use blocks::{sparse_min_pool, xyz_map, xyz_pyramid, Bottleneck, ConvUnit, DeconvBnRelu};

/// Inputs must be multiples of this (five halvings).
pub const SIZE_MULTIPLE: usize = 32;

/// ε of the fusion's denominator.
pub const FUSION_EPS: f64 = 1e-6;

/// Settings of [`SrnetTrans::new`].
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct SrnetTransConfig {
    /// Width of the first conv; the block pairs have 2, 4, 8, 16 and 32 times it **[ours: 16;
    /// PENet's ENet has 32, too slow to train on a CPU budget]**.
    pub base: usize,
    /// The attention mechanism of stage 1 (gated convs with spectral norm, and the SAGAN block);
    /// off = plain convs, the ablation's backbone without "SA".
    pub attention: bool,
    /// Stage 1 reads the sparse depth beside the RGB image (`cat(RGB, sparse)`); off = RGB only.
    /// One of the two switches of the ablation's backbone variants M1–M4 (§4.3).
    pub stage1_sparse: bool,
    /// Stage 2 reads stage 1's depth `D₁` beside the sparse depth; off = the sparse depth only.
    /// The other switch of M1–M4.
    pub stage2_dense: bool,
    /// Variant M5 (§4.3, after FusionNet and DeepLiDAR): stage 1 also predicts a guidance map
    /// that stage 2 reads as one more input channel **[ours: a 3×3 conv `b → 1` of stage 1's
    /// last decoder features, no activation; the paper does not give its form]**.
    pub guidance: bool,
}

impl Default for SrnetTransConfig {
    fn default() -> Self {
        SrnetTransConfig {
            base: 16,
            attention: true,
            stage1_sparse: true,
            stage2_dense: true,
            guidance: false,
        }
    }
}

/// One encoder–decoder stage.
pub struct Stage {
    /// The 5×5 input unit.
    pub init: ConvUnit,
    /// Ten bottleneck blocks, two per scale.
    pub blocks: Vec<Bottleneck>,
    /// SAGAN self-attention at 1/32 (stage 1 with attention only) **[ours: one block, at the
    /// lowest resolution, where attention over all positions is affordable]**.
    pub attention: Option<SelfAttention>,
    /// Five ×2 transposed convs, 32b → 16b → … → b.
    pub decoder: Vec<DeconvBnRelu>,
    /// 3×3 conv `b → 1` (with bias): the stage's depth, through a softplus **[ours: keeps the
    /// depth positive for the scale-invariant log loss]**.
    pub out: Conv2d,
    /// 1×1 conv `b → 1` (with bias): the stage's confidence logit, through a sigmoid.
    pub confidence: Conv2d,
    /// Stage 1 of variant M5 only: the 3×3 conv `b → 1` of its guidance map.
    pub guidance: Option<Conv2d>,
}

/// The channel widths of the encoder: the input unit, then each block's output.
fn widths(base: usize) -> (usize, [usize; 10]) {
    let w = [2, 2, 4, 4, 8, 8, 16, 16, 32, 32].map(|m| m * base);
    (base, w)
}

impl Stage {
    /// A stage reading `c_in` channels; `semantic` (stage 1) or the depth stage (geometry,
    /// fused inputs).
    fn new(c_in: usize, cfg: &SrnetTransConfig, semantic: bool, rng: &mut Rng) -> Self {
        let gated = semantic && cfg.attention;
        let (b, w) = widths(cfg.base);
        let init = ConvUnit::new(c_in, b, 5, 1, gated, rng);
        let mut blocks = Vec::with_capacity(10);
        for i in 0..10 {
            let mut inp = if i == 0 { b } else { w[i - 1] };
            // Stage 2's blocks 3, 5, 7, 9 also read stage 1's decoder features (as wide).
            if !semantic && i >= 2 && i % 2 == 0 {
                inp *= 2;
            }
            let stride = if i % 2 == 0 { 2 } else { 1 };
            blocks.push(Bottleneck::new(inp, w[i], stride, gated, !semantic, rng));
        }
        let decoder = (0..5)
            .map(|j| DeconvBnRelu::new(w[9 - 2 * j], if j == 4 { b } else { w[7 - 2 * j] }, rng))
            .collect();
        let o3 = Conv2dOptions::new().padding(1);
        Stage {
            init,
            blocks,
            attention: (semantic && cfg.attention).then(|| SelfAttention::new(w[9], rng)),
            decoder,
            out: Conv2d::new(b, 1, 3, o3, true, rng),
            confidence: Conv2d::new(b, 1, 1, Conv2dOptions::new(), true, rng),
            guidance: (semantic && cfg.guidance).then(|| Conv2d::new(b, 1, 3, o3, true, rng)),
        }
    }
}

impl Module for Stage {
    fn children(&self, f: &mut dyn FnMut(&str, &dyn Module)) {
        f("init", &self.init);
        for (i, b) in self.blocks.iter().enumerate() {
            f(&format!("layer{}", i + 1), b);
        }
        if let Some(a) = &self.attention {
            f("attention", a);
        }
        for (j, d) in self.decoder.iter().enumerate() {
            f(&format!("decoder{}", j + 1), d);
        }
        f("out", &self.out);
        f("confidence", &self.confidence);
        if let Some(g) = &self.guidance {
            f("guidance", g);
        }
    }
}

/// Everything one forward pass gives.
pub struct SrnetTransOutput {
    /// Stage 1's depth `D₁`, `N×1×H×W`.
    pub semantic: Var,
    /// Stage 2's depth `D₂`.
    pub depth_guided: Var,
    /// The fused depth `D`.
    pub fused: Var,
    /// Stage 1's confidence `C₁ ∈ (0, 1)`.
    pub semantic_confidence: Var,
    /// Stage 2's confidence `C₂`.
    pub depth_confidence: Var,
}

/// SRNet-Trans; see the module documentation.
pub struct SrnetTrans {
    /// The semantic-guidance stage.
    pub stage1: Stage,
    /// The depth-guidance stage.
    pub stage2: Stage,
    /// Its settings.
    pub config: SrnetTransConfig,
}

/// Checks that `shape` is `N×C×H×W` with H and W positive multiples of 32.
pub fn check_input(shape: &[usize], what: &str) -> Result<()> {
    let ok = shape.len() == 4 && shape[2] > 0 && shape[3] > 0;
    if !ok || shape[2] % SIZE_MULTIPLE != 0 || shape[3] % SIZE_MULTIPLE != 0 {
        return Err(Error::invalid(
            "srnet-trans",
            format!(
                "{what} must be N×C×H×W with H and W multiples of {SIZE_MULTIPLE}, got {shape:?}"
            ),
        ));
    }
    Ok(())
}

impl SrnetTrans {
    /// A randomly initialised network (PyTorch's default initialisation everywhere).
    pub fn new(config: SrnetTransConfig, rng: &mut Rng) -> Self {
        SrnetTrans {
            stage1: Stage::new(3 + config.stage1_sparse as usize, &config, true, rng),
            stage2: Stage::new(
                1 + config.stage2_dense as usize + config.guidance as usize,
                &config,
                false,
                rng,
            ),
            config,
        }
    }

    /// The forward pass on `rgb` (`N×3×H×W`), the sparse depth (`N×1×H×W` metres, 0 =
    /// missing) and the camera rays of every pixel (`N×2×H×W`, `((u − c_x)/f_x, (v − c_y)/f_y)`).
    pub fn forward(
        &self,
        rgb: &Var,
        sparse: &Tensor<f32>,
        rays: &Tensor<f32>,
    ) -> Result<SrnetTransOutput> {
        check_input(rgb.shape(), "rgb")?;
        let s = rgb.shape();
        let map = [s[0], 1, s[2], s[3]];
        if sparse.shape() != map || rays.shape() != [s[0], 2, s[2], s[3]] {
            return Err(Error::invalid(
                "srnet-trans",
                format!(
                    "sparse depth {:?} and rays {:?} must be {map:?} and N×2×H×W for rgb {s:?}",
                    sparse.shape(),
                    rays.shape()
                ),
            ));
        }
        let d = Var::constant(sparse.clone());
        // Stage 1.
        let st = &self.stage1;
        let x1 = if self.config.stage1_sparse {
            Var::concat(&[rgb, &d], 1)?
        } else {
            rgb.clone()
        };
        let f0 = st.init.forward_act(&x1, Activation::Relu)?;
        let mut f = vec![f0];
        for b in &st.blocks {
            let x = b.forward_geo(f.last().expect("one feature"), None)?;
            f.push(x);
        }
        let mut top = f[10].clone();
        if let Some(a) = &st.attention {
            top = a.forward(&top)?;
        }
        // Decoder with additive skips: after decoder j the features match the encoder's at
        // block 8 − 2j (the input unit for the last).
        let mut dec1 = Vec::with_capacity(5);
        let mut h = top.clone();
        for (j, layer) in st.decoder.iter().enumerate() {
            h = layer.forward(&h)?.add(&f[8 - 2 * j])?;
            dec1.push(h.clone());
        }
        let d1 = st.out.forward(&h)?.softplus(1.0, 20.0);
        let c1 = st.confidence.forward(&h)?.sigmoid();
        // Stage 2 with geometry: XYZ at full resolution and at ½ … 1/32.
        let geo = xyz_pyramid(sparse, rays, 6)?;
        let st2 = &self.stage2;
        let mut x2 = vec![d.clone()];
        if self.config.stage2_dense {
            x2.push(d1.clone());
        }
        if let Some(g) = &st.guidance {
            x2.push(g.forward(&h)?);
        }
        let x2: Vec<&Var> = x2.iter().collect();
        let g0 = st2
            .init
            .forward_act(&Var::concat(&x2, 1)?, Activation::Relu)?;
        let mut e = vec![g0];
        for (i, b) in st2.blocks.iter().enumerate() {
            let (scale_in, scale_out) = (i.div_ceil(2), i / 2 + 1);
            let mut x = e.last().expect("one feature").clone();
            if i >= 2 && i % 2 == 0 {
                // Stage 1's decoder features at this block's input scale (½ for block 3, …).
                x = Var::concat(&[&dec1[4 - i / 2], &x], 1)?;
            }
            e.push(b.forward_geo(&x, Some((&geo[scale_in], &geo[scale_out])))?);
        }
        let mut h = top.add(&e[10])?;
        for (j, layer) in st2.decoder.iter().enumerate() {
            h = layer.forward(&h)?;
            if j < 4 {
                h = h.add(&e[8 - 2 * j])?;
            }
        }
        let d2 = st2.out.forward(&h)?.softplus(1.0, 20.0);
        let c2 = st2.confidence.forward(&h)?.sigmoid();
        let (w1, w2) = (c1.exp(), c2.exp());
        let fused = w1
            .mul(&d1)?
            .add(&w2.mul(&d2)?)?
            .div(&w1.add(&w2)?.add_scalar(FUSION_EPS as f32))?;
        Ok(SrnetTransOutput {
            semantic: d1,
            depth_guided: d2,
            fused,
            semantic_confidence: c1,
            depth_confidence: c2,
        })
    }
}

impl Module for SrnetTrans {
    fn children(&self, f: &mut dyn FnMut(&str, &dyn Module)) {
        f("stage1", &self.stage1);
        f("stage2", &self.stage2);
    }
}
