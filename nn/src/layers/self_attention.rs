//! fastai's `SelfAttention` (SAGAN's attention block, Zhang et al. 2019, as fastai's `layers.py`
//! writes it): spectrally normalised 1×1 projections query, key (C → C/8) and value (C → C),
//! `β = softmax(fᵀg)` over the *key* positions' axis 1, `o = γ·(h β) + x`, γ starting at 0 so
//! the block starts as the identity. State names as fastai's: `gamma`, `query.0.weight_orig`,
//! `query.0.weight_u`, … (each projection is a one-layer `ConvLayer`, hence the `.0`).

use fathom_autograd::Var;
use fathom_tensor::{Error, Float, Result, Rng, Tensor};

use super::SpectralNormConv1d;
use crate::module::{Entry, Forward, Module};
use crate::param::Param;

/// Self-attention over the H·W positions of an `N × C × H × W` map.
pub struct SelfAttention<T: Float = f32> {
    /// The residual weight γ, `[1]`, initialised to 0.
    pub gamma: Param<T>,
    /// C → C/8.
    pub query: SpectralNormConv1d<T>,
    /// C → C/8.
    pub key: SpectralNormConv1d<T>,
    /// C → C.
    pub value: SpectralNormConv1d<T>,
}

impl<T: Float> SelfAttention<T> {
    /// `SelfAttention(c)`: the projections with PyTorch's default initialisation (callers that
    /// follow fastai's `apply_init` re-initialise them), γ = 0.
    pub fn new(c: usize, rng: &mut Rng) -> Self {
        SelfAttention {
            gamma: Param::new(Tensor::zeros(&[1])),
            query: SpectralNormConv1d::new(c, c / 8, rng),
            key: SpectralNormConv1d::new(c, c / 8, rng),
            value: SpectralNormConv1d::new(c, c, rng),
        }
    }
}

impl<T: Float> Module<T> for SelfAttention<T> {
    fn visit_own(&self, prefix: &str, f: &mut dyn FnMut(&str, Entry<'_, T>)) {
        f(&format!("{prefix}gamma"), Entry::Param(&self.gamma));
    }
    fn children(&self, f: &mut dyn FnMut(&str, &dyn Module<T>)) {
        f("query.0", &self.query);
        f("key.0", &self.key);
        f("value.0", &self.value);
    }
}

impl<T: Float> Forward<T> for SelfAttention<T> {
    fn forward(&self, x: &Var<T>) -> Result<Var<T>> {
        let s = x.shape().to_vec();
        let c = self.value.weight.shape()[0];
        if s.len() != 4 || s[1] != c {
            return Err(Error::invalid(
                "SelfAttention",
                format!("input must be N×{c}×H×W, got {s:?}"),
            ));
        }
        let flat = x.reshape(&[s[0], c, s[2] * s[3]])?;
        let (f, g, h) = (
            self.query.forward(&flat)?,
            self.key.forward(&flat)?,
            self.value.forward(&flat)?,
        );
        let beta = f.transpose(1, 2)?.matmul(&g)?.softmax(1)?;
        let o = self.gamma.var().mul(&h.matmul(&beta)?)?.add(&flat)?;
        o.reshape(&s)
    }
}
