//! `Conv2d` (PyTorch's `nn.Conv2d`): weight `[C_out, C_in/groups, kh, kw]`, optional bias `[C_out]`.

use fathom_autograd::{grad_enabled, Var};
use fathom_tensor::kernels::conv::Activation;
use fathom_tensor::ops::nn::Conv2dOptions;
use fathom_tensor::{Float, Result, Rng};

use crate::init;
use crate::module::{Entry, Forward, Module};
use crate::param::Param;

/// A 2-D convolution layer with PyTorch's default initialisation.
pub struct Conv2d<T: Float = f32> {
    /// `[C_out, C_in/groups, kh, kw]`.
    pub weight: Param<T>,
    /// `[C_out]`, if the layer has a bias.
    pub bias: Option<Param<T>>,
    /// Stride, padding, dilation, groups.
    pub options: Conv2dOptions,
}

impl<T: Float> Conv2d<T> {
    /// `nn.Conv2d(c_in, c_out, k, …)` with a square kernel; `options` carries stride, padding,
    /// dilation and groups.
    pub fn new(
        c_in: usize,
        c_out: usize,
        k: usize,
        options: Conv2dOptions,
        bias: bool,
        rng: &mut Rng,
    ) -> Self {
        let shape = [c_out, c_in / options.groups.max(1), k, k];
        let weight = Param::new(init::torch_default_weight(&shape, rng));
        let fan_in = init::fans(&shape).0;
        let bias = bias.then(|| Param::new(init::torch_default_bias(c_out, fan_in, rng)));
        Conv2d {
            weight,
            bias,
            options,
        }
    }
}

impl<T: Float> Conv2d<T> {
    /// `act(conv(x))`: PyTorch's `Sequential(Conv2d, act)`. With no graph being recorded (inside
    /// [`no_grad`](fathom_autograd::no_grad), fusion not switched off by
    /// [`unfused`](super::unfused)) the activation runs in the conv's output epilogue, one pass
    /// over the output; otherwise the conv, then the activation as its own op. Both give the same
    /// values to float rounding.
    pub fn forward_act(&self, x: &Var<T>, act: Activation) -> Result<Var<T>> {
        if !grad_enabled() && super::batch_norm::fusion_enabled() {
            let bias = self.bias.as_ref().map(|b| b.value());
            return x.conv2d_act_inference(&self.weight.value(), bias.as_ref(), &self.options, act);
        }
        Ok(super::activation::activate(&self.forward(x)?, act))
    }
}

impl<T: Float> Module<T> for Conv2d<T> {
    fn visit_own(&self, prefix: &str, f: &mut dyn FnMut(&str, Entry<'_, T>)) {
        f(&format!("{prefix}weight"), Entry::Param(&self.weight));
        if let Some(b) = &self.bias {
            f(&format!("{prefix}bias"), Entry::Param(b));
        }
    }
}

impl<T: Float> Forward<T> for Conv2d<T> {
    fn forward(&self, x: &Var<T>) -> Result<Var<T>> {
        let b = self.bias.as_ref().map(|b| b.var());
        x.conv2d(&self.weight.var(), b.as_ref(), &self.options)
    }
    fn as_conv2d(&self) -> Option<&Conv2d<T>> {
        Some(self)
    }
    /// The conv and the ReLU or ReLU6 after it ([`Conv2d::forward_act`]: one op at inference).
    fn forward_fused(&self, x: &Var<T>, act: Activation) -> Option<Result<Var<T>>> {
        Some(self.forward_act(x, act))
    }
}
