//! Weight normalisation of a convolution (`torch.nn.utils.weight_norm`, dim 0; Salimans & Kingma
//! 2016), as fastai's `ConvLayer(norm_type=NormType.Weight)` uses it: `w = g · v / ‖v‖`, the
//! norm taken per output channel over the other dimensions. State names as PyTorch: `bias`,
//! `weight_g` (`[C_out, 1, 1, 1]`), `weight_v`.

use fathom_autograd::Var;
use fathom_tensor::kernels::weight_norm;
use fathom_tensor::{Float, Result, Tensor};

use super::Conv2d;
use crate::module::{Entry, Forward, Module};
use crate::param::Param;

/// A `Conv2d` with a weight-normalised kernel.
pub struct WeightNormConv2d<T: Float = f32> {
    /// The wrapped convolution; its `weight` is PyTorch's `weight_v` (the direction).
    pub conv: Conv2d<T>,
    /// The per-output-channel magnitude `g`, `[C_out, 1, 1, 1]`.
    pub g: Param<T>,
}

/// `‖v‖` per output channel of a `[C_out, …]` kernel, shaped `[C_out, 1, 1, 1]`.
fn channel_norms<T: Float>(v: &Tensor<T>) -> Tensor<T> {
    let s = v.shape();
    let mut shape = vec![1; s.len()];
    shape[0] = s[0];
    let k = v.numel() / s[0].max(1);
    Tensor::from_vec(weight_norm::norms(v.data(), k), &shape).expect("one norm per channel")
}

impl<T: Float> WeightNormConv2d<T> {
    /// Wraps `conv`; `g` starts at `‖v‖`, so the effective weight starts as `conv`'s (as
    /// PyTorch's `weight_norm` does).
    pub fn new(conv: Conv2d<T>) -> Self {
        let g = Param::new(channel_norms(&conv.weight.value()));
        WeightNormConv2d { conv, g }
    }

    /// Sets `g` to `‖v‖` per channel (after `v` was re-initialised: fastai's ICNR does this).
    pub fn reset_magnitude(&self) -> Result<()> {
        self.g.set(channel_norms(&self.conv.weight.value()))
    }

    /// The effective weight `g · v / ‖v‖` as a graph value (gradients flow to `g` and `v`;
    /// one fused op, `Var::weight_norm`).
    pub fn weight(&self) -> Result<Var<T>> {
        self.conv.weight.var().weight_norm(&self.g.var())
    }
}

impl<T: Float> Module<T> for WeightNormConv2d<T> {
    fn visit_own(&self, prefix: &str, f: &mut dyn FnMut(&str, Entry<'_, T>)) {
        if let Some(b) = &self.conv.bias {
            f(&format!("{prefix}bias"), Entry::Param(b));
        }
        f(&format!("{prefix}weight_g"), Entry::Param(&self.g));
        f(
            &format!("{prefix}weight_v"),
            Entry::Param(&self.conv.weight),
        );
    }
}

impl<T: Float> Forward<T> for WeightNormConv2d<T> {
    fn forward(&self, x: &Var<T>) -> Result<Var<T>> {
        let b = self.conv.bias.as_ref().map(|b| b.var());
        x.conv2d(&self.weight()?, b.as_ref(), &self.conv.options)
    }
}
