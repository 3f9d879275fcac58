//! `nn.MultiheadAttention` (sequence-first, `batch_first=False`) and the post-norm
//! `nn.TransformerEncoderLayer` of the mViT head of UwDepth / AdaBins, with PyTorch's parameter
//! names (`self_attn.in_proj_weight`, `linear1.weight`, `norm1.weight`, …).

use fathom_autograd::Var;
use fathom_tensor::{ensure, Float, Result, Rng, Tensor};

use super::{Dropout, LayerNorm, Linear};
use crate::init;
use crate::module::{Entry, Forward, Module};
use crate::param::Param;

/// Scaled dot-product multi-head self-attention over `[L, N, E]` input.
pub struct MultiheadAttention<T: Float = f32> {
    /// `[3E, E]`: the query, key and value projections stacked.
    pub in_proj_weight: Param<T>,
    /// `[3E]`.
    pub in_proj_bias: Param<T>,
    /// `[E, E]` output projection with bias.
    pub out_proj: Linear<T>,
    /// Number of heads.
    pub heads: usize,
}

impl<T: Float> MultiheadAttention<T> {
    /// `nn.MultiheadAttention(e, heads)` with PyTorch's init: xavier-uniform in-projection, zero
    /// biases, the output projection's default Linear init with a zero bias.
    pub fn new(e: usize, heads: usize, rng: &mut Rng) -> Self {
        let out_proj = Linear::new(e, e, true, rng);
        if let Some(b) = &out_proj.bias {
            b.set(Tensor::zeros(&[e])).expect("same shape");
        }
        MultiheadAttention {
            in_proj_weight: Param::new(init::xavier_uniform(&[3 * e, e], 1.0, rng)),
            in_proj_bias: Param::new(Tensor::zeros(&[3 * e])),
            out_proj,
            heads,
        }
    }

    /// Self-attention of `x` (`[L, N, E]`), returning `[L, N, E]`.
    pub fn forward(&self, x: &Var<T>) -> Result<Var<T>> {
        let s = x.shape().to_vec();
        ensure!(
            s.len() == 3,
            "MultiheadAttention",
            "input must be [L, N, E], got {s:?}"
        );
        let (l, n, e) = (s[0], s[1], s[2]);
        let h = self.heads;
        ensure!(
            e % h == 0,
            "MultiheadAttention",
            "embedding {e} is not divisible by {h} heads"
        );
        let d = e / h;
        let qkv = x
            .matmul_nt(&self.in_proj_weight.var())?
            .add(&self.in_proj_bias.var())?;
        let parts = qkv.split(2, &[e, e, e])?;
        let heads =
            |t: &Var<T>| -> Result<Var<T>> { t.reshape(&[l, n * h, d])?.permute(&[1, 0, 2]) };
        let q = heads(&parts[0])?.mul_scalar(T::from_f64(1.0 / (d as f64).sqrt()));
        let (k, v) = (heads(&parts[1])?, heads(&parts[2])?);
        let attn = q.matmul(&k.transpose(1, 2)?)?.softmax(2)?;
        let o = attn.matmul(&v)?.permute(&[1, 0, 2])?.reshape(&[l, n, e])?;
        self.out_proj.forward(&o)
    }
}

impl<T: Float> Module<T> for MultiheadAttention<T> {
    fn visit_own(&self, prefix: &str, f: &mut dyn FnMut(&str, Entry<'_, T>)) {
        f(
            &format!("{prefix}in_proj_weight"),
            Entry::Param(&self.in_proj_weight),
        );
        f(
            &format!("{prefix}in_proj_bias"),
            Entry::Param(&self.in_proj_bias),
        );
    }
    fn children(&self, f: &mut dyn FnMut(&str, &dyn Module<T>)) {
        f("out_proj", &self.out_proj);
    }
}

/// Post-norm Transformer encoder layer (PyTorch's default `norm_first=False`, ReLU):
/// `x = norm1(x + drop(attn(x)))`, `x = norm2(x + drop(linear2(drop(relu(linear1(x))))))`.
pub struct TransformerEncoderLayer<T: Float = f32> {
    /// Self-attention.
    pub self_attn: MultiheadAttention<T>,
    /// `E → dim_feedforward`.
    pub linear1: Linear<T>,
    /// `dim_feedforward → E`.
    pub linear2: Linear<T>,
    /// After attention.
    pub norm1: LayerNorm<T>,
    /// After the feed-forward block.
    pub norm2: LayerNorm<T>,
    /// Dropouts (PyTorch default p = 0.1), active in training mode only.
    pub dropout: [Dropout; 3],
}

impl<T: Float> TransformerEncoderLayer<T> {
    /// `nn.TransformerEncoderLayer(e, heads, dim_feedforward, dropout)`.
    pub fn new(
        e: usize,
        heads: usize,
        dim_feedforward: usize,
        dropout: f64,
        rng: &mut Rng,
    ) -> Self {
        let seed = rng.next_u64();
        TransformerEncoderLayer {
            self_attn: MultiheadAttention::new(e, heads, rng),
            linear1: Linear::new(e, dim_feedforward, true, rng),
            linear2: Linear::new(dim_feedforward, e, true, rng),
            norm1: LayerNorm::new(&[e]),
            norm2: LayerNorm::new(&[e]),
            dropout: [
                Dropout::new(dropout, seed),
                Dropout::new(dropout, seed + 1),
                Dropout::new(dropout, seed + 2),
            ],
        }
    }
}

impl<T: Float> Module<T> for TransformerEncoderLayer<T> {
    fn children(&self, f: &mut dyn FnMut(&str, &dyn Module<T>)) {
        f("self_attn", &self.self_attn);
        f("linear1", &self.linear1);
        f("linear2", &self.linear2);
        f("norm1", &self.norm1);
        f("norm2", &self.norm2);
        // PyTorch names the three dropouts `dropout1`, `dropout`, `dropout2`; they have no weights.
        for (d, name) in self.dropout.iter().zip(["dropout1", "dropout", "dropout2"]) {
            f(name, d);
        }
    }
}

impl<T: Float> Forward<T> for TransformerEncoderLayer<T> {
    fn forward(&self, x: &Var<T>) -> Result<Var<T>> {
        let a = self.dropout[0].forward(&self.self_attn.forward(x)?)?;
        let x = self.norm1.forward(&x.add(&a)?)?;
        let h = self.dropout[1].forward(&self.linear1.forward(&x)?.relu())?;
        let h = self.dropout[2].forward(&self.linear2.forward(&h)?)?;
        self.norm2.forward(&x.add(&h)?)
    }
}
