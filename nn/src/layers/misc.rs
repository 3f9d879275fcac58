//! `ConvTranspose2d`, `PReLU`, the squeeze-excitation block and gated convolution.

use fathom_autograd::Var;
use fathom_tensor::ops::nn::{Conv2dOptions, ConvTranspose2dOptions};
use fathom_tensor::{Float, Result, Rng, Tensor};

use super::{Conv2d, Linear, SpectralNormConv2d};
use crate::init;
use crate::module::{Entry, Forward, Module};
use crate::param::Param;

/// `nn.ConvTranspose2d`: weight `[C_in, C_out/groups, kh, kw]`; PyTorch's default init (fan_in is
/// computed from the weight's dim 1, as `torch.nn.init` does for this layout).
pub struct ConvTranspose2d<T: Float = f32> {
    /// `[C_in, C_out/groups, kh, kw]`.
    pub weight: Param<T>,
    /// `[C_out]`.
    pub bias: Option<Param<T>>,
    /// Stride, padding, output padding, dilation, groups.
    pub options: ConvTranspose2dOptions,
}

impl<T: Float> ConvTranspose2d<T> {
    /// `nn.ConvTranspose2d(c_in, c_out, k, …)` with a square kernel.
    pub fn new(
        c_in: usize,
        c_out: usize,
        k: usize,
        options: ConvTranspose2dOptions,
        bias: bool,
        rng: &mut Rng,
    ) -> Self {
        let shape = [c_in, c_out / options.groups.max(1), k, k];
        let weight = Param::new(init::torch_default_weight(&shape, rng));
        let fan_in = init::fans(&shape).0;
        let bias = bias.then(|| Param::new(init::torch_default_bias(c_out, fan_in, rng)));
        ConvTranspose2d {
            weight,
            bias,
            options,
        }
    }
}

impl<T: Float> Module<T> for ConvTranspose2d<T> {
    fn visit_own(&self, prefix: &str, f: &mut dyn FnMut(&str, Entry<'_, T>)) {
        f(&format!("{prefix}weight"), Entry::Param(&self.weight));
        if let Some(b) = &self.bias {
            f(&format!("{prefix}bias"), Entry::Param(b));
        }
    }
}

impl<T: Float> Forward<T> for ConvTranspose2d<T> {
    fn forward(&self, x: &Var<T>) -> Result<Var<T>> {
        let b = self.bias.as_ref().map(|b| b.var());
        x.conv_transpose2d(&self.weight.var(), b.as_ref(), &self.options)
    }
}

/// `nn.PReLU(num_parameters)`: `max(0, x) + a·min(0, x)` with a learned slope per channel
/// (or one shared slope), initialised to 0.25.
pub struct PRelu<T: Float = f32> {
    /// `[num_parameters]`.
    pub weight: Param<T>,
}

impl<T: Float> PRelu<T> {
    /// `nn.PReLU(n)`.
    pub fn new(n: usize) -> Self {
        PRelu {
            weight: Param::new(Tensor::full(&[n], T::from_f64(0.25))),
        }
    }
}

impl<T: Float> Module<T> for PRelu<T> {
    fn visit_own(&self, prefix: &str, f: &mut dyn FnMut(&str, Entry<'_, T>)) {
        f(&format!("{prefix}weight"), Entry::Param(&self.weight));
    }
}

impl<T: Float> Forward<T> for PRelu<T> {
    fn forward(&self, x: &Var<T>) -> Result<Var<T>> {
        let n = self.weight.shape()[0];
        let mut s = vec![1; x.shape().len().max(1)];
        if n > 1 {
            let channel_dim = 1.min(s.len() - 1);
            s[channel_dim] = n;
        }
        let a = self.weight.var().reshape(&s)?;
        let zero = Var::constant(Tensor::zeros(&[]));
        x.maximum(&zero)?.add(&a.mul(&x.minimum(&zero)?)?)
    }
}

/// The squeeze-excitation block of GuideDepth (reduction 1, no biases): global mean → Linear ·
/// ReLU · Linear · Sigmoid → per-channel scale of the input. Children `fc.0`, `fc.2` as in the
/// original `nn.Sequential`.
pub struct SqueezeExcitation<T: Float = f32> {
    /// First linear layer (`fc.0`).
    pub fc1: Linear<T>,
    /// Second linear layer (`fc.2`).
    pub fc2: Linear<T>,
}

impl<T: Float> SqueezeExcitation<T> {
    /// An SE block over `c` channels with hidden width `c / reduction`.
    pub fn new(c: usize, reduction: usize, rng: &mut Rng) -> Self {
        let h = (c / reduction.max(1)).max(1);
        SqueezeExcitation {
            fc1: Linear::new(c, h, false, rng),
            fc2: Linear::new(h, c, false, rng),
        }
    }
}

impl<T: Float> Module<T> for SqueezeExcitation<T> {
    fn children(&self, f: &mut dyn FnMut(&str, &dyn Module<T>)) {
        f("fc.0", &self.fc1);
        f("fc.2", &self.fc2);
    }
}

impl<T: Float> Forward<T> for SqueezeExcitation<T> {
    fn forward(&self, x: &Var<T>) -> Result<Var<T>> {
        let (n, c) = (x.shape()[0], x.shape()[1]);
        let s = x.mean(&[2, 3], false)?;
        let w = self.fc2.forward(&self.fc1.forward(&s)?.relu())?.sigmoid();
        x.mul(&w.reshape(&[n, c, 1, 1])?)
    }
}

/// Gated convolution (Yu et al., free-form inpainting; used by SRNet-Trans): `φ(conv_f(x)) ·
/// σ(conv_g(x))` with φ = ELU (the usual choice; configurable by composing your own).
pub struct GatedConv2d<T: Float = f32> {
    /// The feature branch.
    pub feature: Conv2d<T>,
    /// The gating branch.
    pub gate: Conv2d<T>,
}

impl<T: Float> GatedConv2d<T> {
    /// A gated conv `c_in → c_out` with a square kernel.
    pub fn new(c_in: usize, c_out: usize, k: usize, options: Conv2dOptions, rng: &mut Rng) -> Self {
        GatedConv2d {
            feature: Conv2d::new(c_in, c_out, k, options, true, rng),
            gate: Conv2d::new(c_in, c_out, k, options, true, rng),
        }
    }
}

impl<T: Float> Module<T> for GatedConv2d<T> {
    fn children(&self, f: &mut dyn FnMut(&str, &dyn Module<T>)) {
        f("feature", &self.feature);
        f("gate", &self.gate);
    }
}

/// [`GatedConv2d`] with both branches spectrally normalised (SRNet-Trans's eq. for its stage-1
/// convolutions: `ELU(SN(conv_f)(x)) ⊙ σ(SN(conv_g)(x))`); state names `feature.weight_orig`,
/// `feature.weight_u`, …, as `spectral_norm(nn.Conv2d(…))` children named `feature` and `gate`.
pub struct SpectralGatedConv2d<T: Float = f32> {
    /// The feature branch.
    pub feature: SpectralNormConv2d<T>,
    /// The gating branch.
    pub gate: SpectralNormConv2d<T>,
}

impl<T: Float> SpectralGatedConv2d<T> {
    /// A spectrally normalised gated conv `c_in → c_out` with a square kernel and biases.
    pub fn new(c_in: usize, c_out: usize, k: usize, options: Conv2dOptions, rng: &mut Rng) -> Self {
        let feature = Conv2d::new(c_in, c_out, k, options, true, rng);
        let feature = SpectralNormConv2d::new(feature, rng);
        let gate = Conv2d::new(c_in, c_out, k, options, true, rng);
        let gate = SpectralNormConv2d::new(gate, rng);
        SpectralGatedConv2d { feature, gate }
    }
}

impl<T: Float> Module<T> for SpectralGatedConv2d<T> {
    fn children(&self, f: &mut dyn FnMut(&str, &dyn Module<T>)) {
        f("feature", &self.feature);
        f("gate", &self.gate);
    }
}

impl<T: Float> Forward<T> for SpectralGatedConv2d<T> {
    fn forward(&self, x: &Var<T>) -> Result<Var<T>> {
        let (f, g) = (&self.feature.conv, &self.gate.conv);
        gated_forward(
            x,
            (&self.feature.weight()?, &self.gate.weight()?),
            (f.bias.as_ref(), g.bias.as_ref()),
            (&f.options, &g.options),
        )
    }
}

impl<T: Float> Forward<T> for GatedConv2d<T> {
    fn forward(&self, x: &Var<T>) -> Result<Var<T>> {
        let (f, g) = (&self.feature, &self.gate);
        gated_forward(
            x,
            (&f.weight.var(), &g.weight.var()),
            (f.bias.as_ref(), g.bias.as_ref()),
            (&f.options, &g.options),
        )
    }
}

/// `ELU(conv_f(x)) ⊙ σ(conv_g(x))`. Ungrouped branches of one geometry run as one convolution
/// with both weights stacked (one im2col of `x`, one GEMM), followed by the fused gated
/// activation ([`Var::gated_elu`]); otherwise as two convolutions.
fn gated_forward<T: Float>(
    x: &Var<T>,
    (wf, wg): (&Var<T>, &Var<T>),
    (bf, bg): (Option<&Param<T>>, Option<&Param<T>>),
    (of, og): (&Conv2dOptions, &Conv2dOptions),
) -> Result<Var<T>> {
    let (bf, bg) = (bf.map(|b| b.var()), bg.map(|b| b.var()));
    if of == og && of.groups == 1 && wf.shape() == wg.shape() && bf.is_some() == bg.is_some() {
        let w = Var::concat(&[wf, wg], 0)?;
        let b = match (&bf, &bg) {
            (Some(f), Some(g)) => Some(Var::concat(&[f, g], 0)?),
            _ => None,
        };
        return x.conv2d(&w, b.as_ref(), of)?.gated_elu(T::ONE);
    }
    let f = x.conv2d(wf, bf.as_ref(), of)?.elu(T::ONE);
    f.mul(&x.conv2d(wg, bg.as_ref(), og)?.sigmoid())
}
