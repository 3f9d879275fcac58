//! Conv → BatchNorm → activation, with the BatchNorm folded into the conv for inference.
//!
//! In evaluation mode a BatchNorm is a per-channel affine map, `y = (z − μ)·s + β` with
//! `s = γ/√(σ² + ε)`, so after a conv `z = w ⊛ x + b` it folds into the conv's weights:
//! `w' = w·s` (per output channel) and `b' = (b − μ)·s + β` — PyTorch's
//! `torch.nn.utils.fusion.fuse_conv_bn_weights`. The folded conv then applies the ReLU or ReLU6
//! in its output epilogue, so the three layers become one pass over the activation instead of
//! three. [`conv_bn_act`] takes this path whenever it computes the same function and no graph is
//! recorded: the BatchNorm in evaluation mode, inside [`no_grad`](fathom_autograd::no_grad), fusion
//! not switched off by [`unfused`](super::unfused). Otherwise it runs the layers as they are.
//!
//! The folded weights are computed once (in f64, rounded once to the element type) and cached in
//! the BatchNorm next to the tensors they came from; any new value of the conv weight or bias, γ,
//! β, the running statistics or ε is seen by comparing storages and recomputes them.

use std::sync::Mutex;

use fathom_autograd::{grad_enabled, Var};
use fathom_tensor::kernels::conv::Activation;
use fathom_tensor::{Float, Result, Tensor};

use super::batch_norm::{fusion_enabled, BatchNorm2d};
use super::conv::Conv2d;
use crate::module::Forward;

/// What a fold is computed from: the conv's weight and bias, the BatchNorm's γ, β, running
/// statistics and ε.
struct Sources<T: Float> {
    weight: Tensor<T>,
    conv_bias: Option<Tensor<T>>,
    gamma: Tensor<T>,
    beta: Tensor<T>,
    mean: Tensor<T>,
    var: Tensor<T>,
    eps: f64,
}

impl<T: Float> Sources<T> {
    /// The current values of `conv` and `bn` (shared storages, no copy).
    fn read(conv: &Conv2d<T>, bn: &BatchNorm2d<T>) -> Self {
        Sources {
            weight: conv.weight.value(),
            conv_bias: conv.bias.as_ref().map(|b| b.value()),
            gamma: bn.weight.value(),
            beta: bn.bias.value(),
            mean: bn.running_mean.value(),
            var: bn.running_var.value(),
            eps: bn.eps,
        }
    }

    /// True when both hold the same tensors (same storages and shapes) and the same ε.
    fn same(&self, other: &Self) -> bool {
        let same = |a: &Tensor<T>, b: &Tensor<T>| a.shares_storage(b) && a.shape() == b.shape();
        let bias = match (&self.conv_bias, &other.conv_bias) {
            (Some(a), Some(b)) => same(a, b),
            (a, b) => a.is_none() && b.is_none(),
        };
        self.eps == other.eps
            && bias
            && same(&self.weight, &other.weight)
            && same(&self.gamma, &other.gamma)
            && same(&self.beta, &other.beta)
            && same(&self.mean, &other.mean)
            && same(&self.var, &other.var)
    }
}

/// A fold and the tensors it was computed from (kept, so that a change is seen).
struct Folded<T: Float> {
    sources: Sources<T>,
    weight: Tensor<T>,
    bias: Tensor<T>,
}

/// The cache of a BatchNorm's fold into the conv before it (empty until the first inference).
pub struct FoldCache<T: Float> {
    folded: Mutex<Option<Folded<T>>>,
}

impl<T: Float> FoldCache<T> {
    /// Drops the cached fold (and the tensors it holds).
    pub(crate) fn clear(&self) {
        *self.folded.lock().unwrap() = None;
    }
}

impl<T: Float> Default for FoldCache<T> {
    fn default() -> Self {
        FoldCache {
            folded: Mutex::new(None),
        }
    }
}

/// `w' = w·s`, `b' = (b − μ)·s + β`, `s = γ/√(σ² + ε)`, per output channel, in f64.
fn fold<T: Float>(src: Sources<T>) -> Result<Folded<T>> {
    let w = &src.weight;
    let c_out = w.shape()[0];
    let per = w.numel() / c_out.max(1);
    let mut weight = Vec::with_capacity(w.numel());
    let mut bias = Vec::with_capacity(c_out);
    for o in 0..c_out {
        let s = src.gamma.data()[o].to_f64() / (src.var.data()[o].to_f64() + src.eps).sqrt();
        let b0 = src.conv_bias.as_ref().map_or(0.0, |b| b.data()[o].to_f64());
        let b = (b0 - src.mean.data()[o].to_f64()) * s + src.beta.data()[o].to_f64();
        bias.push(T::from_f64(b));
        let row = &w.data()[o * per..(o + 1) * per];
        weight.extend(row.iter().map(|&v| T::from_f64(v.to_f64() * s)));
    }
    Ok(Folded {
        weight: Tensor::from_vec(weight, w.shape())?,
        bias: Tensor::from_vec(bias, &[c_out])?,
        sources: src,
    })
}

/// `act(bn(conv(x)))`: PyTorch's `Sequential(Conv2d, BatchNorm2d, ReLU)` (or ReLU6, or no
/// activation with [`Activation::None`]).
///
/// With the BatchNorm in evaluation mode and no graph being recorded, this is one convolution
/// with the BatchNorm folded into its weights and the activation in its epilogue (see the module
/// documentation); otherwise the conv, then [`BatchNorm2d::forward_act`]. Both give the same values
/// to float rounding.
pub fn conv_bn_act<T: Float>(
    conv: &Conv2d<T>,
    bn: &BatchNorm2d<T>,
    x: &Var<T>,
    act: Activation,
) -> Result<Var<T>> {
    match folded_forward(conv, bn, x, act) {
        Some(y) => y,
        None => bn.forward_act(&conv.forward(x)?, act),
    }
}

/// The folded path of [`conv_bn_act`], or `None` when it does not apply.
pub(crate) fn folded_forward<T: Float>(
    conv: &Conv2d<T>,
    bn: &BatchNorm2d<T>,
    x: &Var<T>,
    act: Activation,
) -> Option<Result<Var<T>>> {
    let c_out = conv.weight.shape()[0];
    if bn.training.get() || grad_enabled() || !fusion_enabled() || bn.weight.shape() != [c_out] {
        return None;
    }
    let sources = Sources::read(conv, bn);
    let mut cache = bn.fold_cache.folded.lock().unwrap();
    if !cache.as_ref().is_some_and(|f| f.sources.same(&sources)) {
        match fold(sources) {
            Ok(f) => *cache = Some(f),
            Err(e) => return Some(Err(e)),
        }
    }
    let f = cache.as_ref().expect("fold cached above");
    Some(x.conv2d_inference(&f.weight, &f.bias, &conv.options, act))
}
