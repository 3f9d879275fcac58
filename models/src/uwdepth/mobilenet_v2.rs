//! torchvision's `mobilenet_v2()` as UwDepth's encoder (docs/models/uwdepth.md; uw_depth
//! `model/encoder_decoder.py` `Encoder`, torchvision `models/mobilenetv2.py`), classifier
//! included so a torchvision / UwDepth checkpoint loads strictly.
//!
//! Names: `features.0.{0,1}` (stem), `features.1.conv.{0.0,0.1,1,2}` (t = 1),
//! `features.k.conv.{0.0,0.1,1.0,1.1,2,3}` (t = 6), `features.18.{0,1}`, `classifier.1`.

use fathom_autograd::Var;
use fathom_nn::layers::{Activation, Conv2d, Dropout, Linear, Sequential};
use fathom_nn::{Forward, Module};
use fathom_tensor::ops::nn::Conv2dOptions;
use fathom_tensor::{Result, Rng, Tensor};

use crate::kd_blocks::{bn, kaiming_fan_out_convs};

/// The inverted-residual configuration (t, c, n, s) of MobileNetV2 (Sandler et al. 2018, Table 2).
pub const INVERTED_RESIDUAL_SETTING: [(usize, usize, usize, usize); 7] = [
    (1, 16, 1, 1),
    (6, 24, 2, 2),
    (6, 32, 3, 2),
    (6, 64, 4, 2),
    (6, 96, 3, 1),
    (6, 160, 3, 2),
    (6, 320, 1, 1),
];

/// torchvision's `Conv2dNormActivation(c_in, c_out, k, stride, groups)`: Conv (no bias,
/// padding (k−1)/2) · BN · ReLU6, named 0, 1, 2.
fn conv_bn_relu6(
    c_in: usize,
    c_out: usize,
    k: usize,
    stride: usize,
    groups: usize,
    rng: &mut Rng,
) -> Sequential {
    let o = Conv2dOptions::new()
        .stride(stride)
        .padding((k - 1) / 2)
        .groups(groups);
    Sequential::new()
        .push(Conv2d::new(c_in, c_out, k, o, false, rng))
        .push(bn(c_out))
        .push(Activation::Relu6)
}

/// torchvision's `InvertedResidual(inp, oup, stride, expand_ratio)`: [1×1 expansion · BN ·
/// ReLU6] · depthwise 3×3(s) · BN · ReLU6 · 1×1 projection (linear) · BN, plus the input when
/// `stride == 1 and inp == oup`.
pub struct InvertedResidual {
    /// The `conv` sequential.
    pub conv: Sequential,
    /// Residual connection.
    pub use_res_connect: bool,
}

impl InvertedResidual {
    /// `InvertedResidual(c_in, c_out, stride, t)`.
    pub fn new(c_in: usize, c_out: usize, stride: usize, t: usize, rng: &mut Rng) -> Self {
        let hidden = c_in * t;
        let mut conv = Sequential::new();
        if t != 1 {
            conv = conv.push(conv_bn_relu6(c_in, hidden, 1, 1, 1, rng));
        }
        let conv = conv
            .push(conv_bn_relu6(hidden, hidden, 3, stride, hidden, rng))
            .push(Conv2d::new(
                hidden,
                c_out,
                1,
                Conv2dOptions::new(),
                false,
                rng,
            ))
            .push(bn(c_out));
        InvertedResidual {
            conv,
            use_res_connect: stride == 1 && c_in == c_out,
        }
    }
}

impl Module for InvertedResidual {
    fn children(&self, f: &mut dyn FnMut(&str, &dyn Module)) {
        f("conv", &self.conv);
    }
}

impl Forward for InvertedResidual {
    fn forward(&self, x: &Var<f32>) -> Result<Var<f32>> {
        let y = self.conv.forward(x)?;
        if self.use_res_connect {
            x.add(&y)
        } else {
            Ok(y)
        }
    }
}

/// torchvision `MobileNetV2(num_classes=1000, width_mult=1.0)` (`original_model` in UwDepth).
pub struct MobileNetV2 {
    /// `features.0` … `features.18`.
    pub features: Vec<Box<dyn Forward>>,
    /// `Dropout(0.2) · Linear(1280, 1000)`; unused by UwDepth but part of its state_dict.
    pub classifier: Sequential,
}

impl MobileNetV2 {
    /// torchvision's initialisation: convs kaiming-normal (fan_out), BN 1/0, the classifier
    /// Linear N(0, 0.01) with a zero bias.
    pub fn new(rng: &mut Rng) -> Self {
        let mut features: Vec<Box<dyn Forward>> =
            vec![Box::new(conv_bn_relu6(3, 32, 3, 2, 1, rng))];
        let mut c_in = 32;
        for (t, c, n, s) in INVERTED_RESIDUAL_SETTING {
            for i in 0..n {
                let stride = if i == 0 { s } else { 1 };
                features.push(Box::new(InvertedResidual::new(c_in, c, stride, t, rng)));
                c_in = c;
            }
        }
        features.push(Box::new(conv_bn_relu6(c_in, 1280, 1, 1, 1, rng)));
        let linear = Linear::new(1280, 1000, true, rng);
        linear
            .weight
            .set(fathom_nn::init::normal(&[1000, 1280], 0.0, 0.01, rng))
            .expect("same shape");
        if let Some(b) = &linear.bias {
            b.set(Tensor::zeros(&[1000])).expect("same shape");
        }
        let classifier = Sequential::new()
            .push(Dropout::new(0.2, rng.next_u64()))
            .push(linear);
        let m = MobileNetV2 {
            features,
            classifier,
        };
        kaiming_fan_out_convs(&m, "features.", rng);
        m
    }

    /// The UwDepth `Encoder.forward` feature list: `f[0]` is the input and `f[i]` the output of
    /// `features[i−1]` (20 maps; the decoder taps f[2], f[4], f[6], f[9], f[15], f[18], f[19]).
    pub fn feature_list(&self, x: &Var<f32>) -> Result<Vec<Var<f32>>> {
        let mut fs = vec![x.clone()];
        for layer in &self.features {
            let y = layer.forward(fs.last().expect("input"))?;
            fs.push(y);
        }
        Ok(fs)
    }
}

impl Module for MobileNetV2 {
    fn children(&self, f: &mut dyn FnMut(&str, &dyn Module)) {
        for (i, l) in self.features.iter().enumerate() {
            f(&format!("features.{i}"), l);
        }
        f("classifier", &self.classifier);
    }
}

impl Forward for MobileNetV2 {
    /// torchvision's classification forward: features → global mean → classifier (N×1000 logits).
    fn forward(&self, x: &Var<f32>) -> Result<Var<f32>> {
        let f = self.feature_list(x)?;
        let pooled = f.last().expect("features").mean(&[2, 3], false)?;
        self.classifier.forward(&pooled)
    }
}
