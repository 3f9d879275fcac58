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

/// The tensors a fold was computed from and its result.
struct Folded<T: Float> {
    sources: Vec<Tensor<T>>,
    eps: f64,
    weight: Tensor<T>,
    bias: Tensor<T>,
}

impl<T: Float> Folded<T> {
    /// True when `sources` and `eps` are the ones this fold was made from (same storages).
    fn matches(&self, sources: &[Tensor<T>], eps: f64) -> bool {
        self.eps == eps
            && self.sources.len() == sources.len()
            && self
                .sources
                .iter()
                .zip(sources)
                .all(|(a, b)| a.shares_storage(b) && a.shape() == b.shape())
    }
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
fn fold<T: Float>(
    conv: &Conv2d<T>,
    bn: &BatchNorm2d<T>,
    sources: Vec<Tensor<T>>,
) -> Result<Folded<T>> {
    let w = conv.weight.value();
    let c_out = w.shape()[0];
    let per = w.numel() / c_out.max(1);
    let [gamma, beta, mean, var] = [
        bn.weight.value(),
        bn.bias.value(),
        bn.running_mean.value(),
        bn.running_var.value(),
    ];
    let conv_bias = conv.bias.as_ref().map(|b| b.value());
    let mut weight = Vec::with_capacity(w.numel());
    let mut bias = Vec::with_capacity(c_out);
    for o in 0..c_out {
        let s = gamma.data()[o].to_f64() / (var.data()[o].to_f64() + bn.eps).sqrt();
        let b0 = conv_bias.as_ref().map_or(0.0, |b| b.data()[o].to_f64());
        bias.push(T::from_f64(
            (b0 - mean.data()[o].to_f64()) * s + beta.data()[o].to_f64(),
        ));
        weight.extend(
            w.data()[o * per..(o + 1) * per]
                .iter()
                .map(|&v| T::from_f64(v.to_f64() * s)),
        );
    }
    Ok(Folded {
        sources,
        eps: bn.eps,
        weight: Tensor::from_vec(weight, w.shape())?,
        bias: Tensor::from_vec(bias, &[c_out])?,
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
    let mut sources = vec![
        conv.weight.value(),
        bn.weight.value(),
        bn.bias.value(),
        bn.running_mean.value(),
        bn.running_var.value(),
    ];
    sources.extend(conv.bias.as_ref().map(|b| b.value()));
    let mut cache = bn.fold_cache.folded.lock().unwrap();
    if !cache.as_ref().is_some_and(|f| f.matches(&sources, bn.eps)) {
        match fold(conv, bn, sources) {
            Ok(f) => *cache = Some(f),
            Err(e) => return Some(Err(e)),
        }
    }
    let f = cache.as_ref().expect("fold cached above");
    Some(x.conv2d_inference(&f.weight, &f.bias, &conv.options, act))
}
