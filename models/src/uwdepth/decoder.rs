//! UwDepth's decoder (docs/models/uwdepth.md; uw_depth `model/encoder_decoder.py` `Decoder`,
//! `model/layers.py` `CombinedUpsample`), width 0.6 (1280 → 768 channels).

use fathom_autograd::Var;
use fathom_nn::layers::{Activation, Conv2d};
use fathom_nn::{Forward, Module};
use fathom_tensor::ops::nn::{InterpMode, InterpTarget};
use fathom_tensor::{Error, Result, Rng};

use crate::kd_blocks::conv;

/// `F.interpolate(x, size, mode='bilinear', align_corners=True)` as UwDepth resizes.
pub fn resize_ac(x: &Var<f32>, h: usize, w: usize) -> Result<Var<f32>> {
    x.interpolate(
        InterpTarget::Size(h, w),
        InterpMode::Bilinear {
            align_corners: true,
        },
    )
}

/// `CombinedUpsample(in, out)`: x and the prior are resized (bilinear, align_corners=True) to the
/// skip's size; `cat[x, skip, prior] → convA 3×3 · LeakyReLU(0.2) · convB 3×3 · LeakyReLU(0.2)`.
pub struct CombinedUpsample {
    /// 3×3 in → out, bias.
    pub conv_a: Conv2d,
    /// 3×3 out → out, bias.
    pub conv_b: Conv2d,
}

impl CombinedUpsample {
    /// `CombinedUpsample(c_in, c_out)`.
    pub fn new(c_in: usize, c_out: usize, rng: &mut Rng) -> Self {
        CombinedUpsample {
            conv_a: conv(c_in, c_out, 3, 1, 1, true, rng),
            conv_b: conv(c_out, c_out, 3, 1, 1, true, rng),
        }
    }

    /// `forward(x, skip_input, additional_input)`.
    pub fn forward(&self, x: &Var<f32>, skip: &Var<f32>, prior: &Var<f32>) -> Result<Var<f32>> {
        let (h, w) = (skip.shape()[2], skip.shape()[3]);
        let up = resize_ac(x, h, w)?;
        let p = resize_ac(prior, h, w)?;
        let out = Var::concat(&[&up, skip, &p], 1)?;
        let out = self.conv_a.forward_act(&out, Activation::LeakyRelu(0.2))?;
        self.conv_b.forward_act(&out, Activation::LeakyRelu(0.2))
    }
}

impl Module for CombinedUpsample {
    fn children(&self, f: &mut dyn FnMut(&str, &dyn Module)) {
        f("convA", &self.conv_a);
        f("convB", &self.conv_b);
    }
}

/// `Decoder(in_channels=1280, out_channels=46, prior_channels=2, decoder_width=0.6)`.
pub struct UwDecoder {
    /// 1×1 1280 → 768 with bias and **padding 1** (the original's quirk: 15×20 → 17×22).
    pub conv1x1: Conv2d,
    /// `up0` … `up5`.
    pub ups: Vec<CombinedUpsample>,
}

/// Encoder taps of the six `CombinedUpsample` blocks, innermost first (docs/models/uwdepth.md).
pub const SKIP_TAPS: [usize; 6] = [18, 15, 9, 6, 4, 2];

impl UwDecoder {
    /// The UwDepth decoder: 1090→384, 546→384, 450→192, 226→96, 122→96, 114→46.
    pub fn new(rng: &mut Rng) -> Self {
        let (c_in, prior, out) = (1280usize, 2usize, 46usize);
        let d = c_in * 6 / 10; // int(1280 · 0.6) = 768
        let dims = [
            (d + 320 + prior, d / 2),
            (d / 2 + 160 + prior, d / 2),
            (d / 2 + 64 + prior, d / 4),
            (d / 4 + 32 + prior, d / 8),
            (d / 8 + 24 + prior, d / 8),
            (d / 8 + 16 + prior, out),
        ];
        UwDecoder {
            conv1x1: conv(c_in, d, 1, 1, 1, true, rng),
            ups: dims
                .iter()
                .map(|&(i, o)| CombinedUpsample::new(i, o, rng))
                .collect(),
        }
    }

    /// `Decoder.forward(features, depth_prior)`: `features` is the encoder's 20-map list,
    /// `prior` N×2×h×w; the output is N×46×(size of f[2]).
    pub fn forward(&self, features: &[Var<f32>], prior: &Var<f32>) -> Result<Var<f32>> {
        if features.len() != 20 {
            return Err(Error::invalid(
                "UwDecoder",
                format!("expected 20 encoder maps, got {}", features.len()),
            ));
        }
        let mut out = self.conv1x1.forward(&features[19])?;
        for (up, &tap) in self.ups.iter().zip(&SKIP_TAPS) {
            out = up.forward(&out, &features[tap], prior)?;
        }
        Ok(out)
    }
}

impl Module for UwDecoder {
    fn children(&self, f: &mut dyn FnMut(&str, &dyn Module)) {
        f("conv1x1", &self.conv1x1);
        for (i, u) in self.ups.iter().enumerate() {
            f(&format!("up{i}"), u);
        }
    }
}
