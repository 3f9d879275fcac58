//! The mini-ViT adaptive-bins head of UwDepth (docs/models/uwdepth.md; uw_depth `model/mViT.py`,
//! `model/layers.py` `PatchTransformerEncoder`, `PixelWiseDotProduct`), after AdaBins
//! (Bhat et al. 2021) with a predicted maximum depth.

use fathom_autograd::Var;
use fathom_nn::layers::{Activation, Conv2d, Dropout, Linear, Sequential, TransformerEncoderLayer};
use fathom_nn::{Entry, Forward, Module, Param};
use fathom_tensor::ops::nn::Conv2dOptions;
use fathom_tensor::{Error, Result, Rng, Tensor};

/// Length of the learned positional-encoding table (`torch.rand(embedding_dim, 500)`).
pub const MAX_TOKENS: usize = 500;

/// `nn.TransformerEncoderLayer(d_model, nhead, dim_feedforward, dropout=0.1)` as PyTorch runs
/// it: the post-norm layer of `fathom_nn` plus the **dropout on the attention weights** that
/// `nn.MultiheadAttention(dropout=0.1)` applies in training mode (docs/models/uwdepth.md). Same state names.
pub struct EncoderLayer {
    /// Parameters, norms and the three block dropouts.
    pub layer: TransformerEncoderLayer,
    /// Dropout of the softmax attention weights (training mode only).
    pub attn_dropout: Dropout,
}

impl EncoderLayer {
    /// A layer with `e` features, `heads` heads, a `ff`-wide feed-forward block and dropout `p`.
    pub fn new(e: usize, heads: usize, ff: usize, p: f64, rng: &mut Rng) -> Self {
        let layer = TransformerEncoderLayer::new(e, heads, ff, p, rng);
        EncoderLayer {
            layer,
            attn_dropout: Dropout::new(p, rng.next_u64()),
        }
    }

    /// Scaled dot-product self-attention (scale 1/√(E/heads)) with attention-weight dropout.
    fn self_attention(&self, x: &Var<f32>) -> Result<Var<f32>> {
        let a = &self.layer.self_attn;
        let (l, n, e) = (x.shape()[0], x.shape()[1], x.shape()[2]);
        let h = a.heads;
        let d = e / h;
        let qkv = x
            .matmul_nt(&a.in_proj_weight.var())?
            .add(&a.in_proj_bias.var())?;
        let parts = qkv.split(2, &[e, e, e])?;
        let heads = |t: &Var<f32>| t.reshape(&[l, n * h, d])?.permute(&[1, 0, 2]);
        let q = heads(&parts[0])?.mul_scalar(1.0 / (d as f32).sqrt());
        let (k, v) = (heads(&parts[1])?, heads(&parts[2])?);
        let attn = q.matmul(&k.transpose(1, 2)?)?.softmax(2)?;
        let attn = self.attn_dropout.forward(&attn)?;
        let o = attn.matmul(&v)?.permute(&[1, 0, 2])?.reshape(&[l, n, e])?;
        a.out_proj.forward(&o)
    }
}

impl Module for EncoderLayer {
    fn children(&self, f: &mut dyn FnMut(&str, &dyn Module)) {
        // PyTorch's layer is the TransformerEncoderLayer itself: its children, then the
        // attention's dropout.
        self.layer.children(f);
        f("self_attn.dropout", &self.attn_dropout);
    }
}

impl Forward for EncoderLayer {
    /// `x = norm1(x + drop1(attn(x)))`, `x = norm2(x + drop2(linear2(drop(relu(linear1(x))))))`
    /// on S×N×E.
    fn forward(&self, x: &Var<f32>) -> Result<Var<f32>> {
        let l = &self.layer;
        let a = l.dropout[0].forward(&self.self_attention(x)?)?;
        let x = l.norm1.forward(&x.add(&a)?)?;
        let h = l.dropout[1].forward(&l.linear1.forward(&x)?.relu())?;
        let h = l.dropout[2].forward(&l.linear2.forward(&h)?)?;
        l.norm2.forward(&x.add(&h)?)
    }
}

/// `PatchTransformerEncoder(in_channels, embedding_dim, patch_size, num_heads)`: a P×P stride-P
/// patch embedding, plus the first S columns of the positional table, through 4 post-norm
/// `nn.TransformerEncoderLayer(E, heads, dim_feedforward=1024)` (dropout 0.1, ReLU), sequence
/// first.
pub struct PatchTransformerEncoder {
    /// `[E, 500]`, initialised U[0, 1).
    pub positional_encodings: Param,
    /// Conv P×P, stride P, bias.
    pub embedding_conv: Conv2d,
    /// `transformer_encoder.layers.0` … `3`.
    pub layers: Vec<EncoderLayer>,
}

impl PatchTransformerEncoder {
    /// As in UwDepth. `nn.TransformerEncoder` deep-copies its layer, so all four layers start
    /// with the same weights, as here.
    pub fn new(c_in: usize, e: usize, patch: usize, heads: usize, rng: &mut Rng) -> Self {
        let embedding_conv = Conv2d::new(
            c_in,
            e,
            patch,
            Conv2dOptions::new().stride(patch),
            true,
            rng,
        );
        let positional_encodings =
            Param::new(Tensor::rand_uniform(&[e, MAX_TOKENS], 0.0, 1.0, rng));
        let first = EncoderLayer::new(e, heads, 1024, 0.1, rng);
        let mut layers = vec![];
        for _ in 1..4 {
            let l = EncoderLayer::new(e, heads, 1024, 0.1, rng);
            let src = fathom_nn::named_parameters(&first);
            for ((_, dst), (_, s)) in fathom_nn::named_parameters(&l).iter().zip(&src) {
                dst.set(s.value()).expect("same shape");
            }
            layers.push(l);
        }
        layers.insert(0, first);
        PatchTransformerEncoder {
            positional_encodings,
            embedding_conv,
            layers,
        }
    }

    /// N×C×h×w → S×N×E tokens (S = ⌊h/P⌋·⌊w/P⌋, at most 500).
    pub fn forward(&self, x: &Var<f32>) -> Result<Var<f32>> {
        let emb = self.embedding_conv.forward(x)?; // N×E×h'×w'
        let (n, e) = (emb.shape()[0], emb.shape()[1]);
        let s = emb.shape()[2] * emb.shape()[3];
        if s > MAX_TOKENS {
            return Err(Error::invalid(
                "UwDepth mViT",
                format!("{s} patches exceed the {MAX_TOKENS} positional encodings"),
            ));
        }
        let emb = emb.reshape(&[n, e, s])?;
        let pos = self
            .positional_encodings
            .var()
            .narrow(1, 0, s)?
            .unsqueeze(0)?;
        let mut t = emb.add(&pos)?.permute(&[2, 0, 1])?; // S×N×E
        for l in &self.layers {
            t = l.forward(&t)?;
        }
        Ok(t)
    }
}

impl Module for PatchTransformerEncoder {
    fn visit_own(&self, prefix: &str, f: &mut dyn FnMut(&str, Entry<'_, f32>)) {
        f(
            &format!("{prefix}positional_encodings"),
            Entry::Param(&self.positional_encodings),
        );
    }
    fn children(&self, f: &mut dyn FnMut(&str, &dyn Module)) {
        f("embedding_convPxP", &self.embedding_conv);
        for (i, l) in self.layers.iter().enumerate() {
            f(&format!("transformer_encoder.layers.{i}"), l);
        }
    }
}

/// The outputs of [`MViT::forward`].
pub struct MViTOutput {
    /// Predicted maximum depth `d_max`, N×1 (`mlp(token 0)[0] + 0.1`).
    pub max_depth: Var<f32>,
    /// Normalised bin widths, N×n_bins, summing to 1.
    pub bin_widths_normed: Var<f32>,
    /// Range-attention maps `R[k] = Σ_c M[c]·K[k,c]`, N×48×h×w.
    pub range_attention_maps: Var<f32>,
}

/// `mViT(in_channels=48, embedding_dim=48, patch_size=16, num_heads=4, num_query_kernels=48,
/// n_bins)`.
pub struct MViT {
    /// Patch transformer.
    pub patch_transformer_encoder: PatchTransformerEncoder,
    /// `Linear(E,256) · LeakyReLU · Linear(256,256) · LeakyReLU · Linear(256, n_bins+1) · Softplus`.
    pub mlp: Sequential,
    /// Number of query kernels (tokens 1 … 48).
    pub num_query_kernels: usize,
    /// Number of bins.
    pub n_bins: usize,
}

impl MViT {
    /// UwDepth's head: E = 48, P = 16, 4 heads, 48 kernels.
    pub fn new(c_in: usize, n_bins: usize, rng: &mut Rng) -> Self {
        let e = 48;
        MViT {
            patch_transformer_encoder: PatchTransformerEncoder::new(c_in, e, 16, 4, rng),
            mlp: Sequential::new()
                .push(Linear::new(e, 256, true, rng))
                .push(Activation::LeakyRelu(0.01))
                .push(Linear::new(256, 256, true, rng))
                .push(Activation::LeakyRelu(0.01))
                .push(Linear::new(256, n_bins + 1, true, rng))
                .push(Activation::Softplus),
            num_query_kernels: 48,
            n_bins,
        }
    }

    /// `mViT.forward(x)` on the head input M (N×48×h×w). Token 0 (a patch, not a CLS token)
    /// feeds the MLP; tokens 1 … 48 are the kernels applied to M itself.
    pub fn forward(&self, x: &Var<f32>) -> Result<MViTOutput> {
        let s = x.shape().to_vec();
        let (n, c, h, w) = (s[0], s[1], s[2], s[3]);
        let t = self.patch_transformer_encoder.forward(x)?;
        let nk = self.num_query_kernels;
        if t.shape()[0] < nk + 1 {
            return Err(Error::invalid(
                "UwDepth mViT",
                format!(
                    "{} patches of 16×16 in the {h}×{w} head input; at least {} are needed \
                     (token 0 for the bins and {nk} kernels)",
                    t.shape()[0],
                    nk + 1
                ),
            ));
        }
        let e = t.shape()[2];
        let head = t.narrow(0, 0, 1)?.reshape(&[n, e])?;
        let kernels = t.narrow(0, 1, nk)?.permute(&[1, 0, 2])?; // N×NK×E
        let y = self.mlp.forward(&head)?.add_scalar(0.1);
        let max_depth = y.narrow(1, 0, 1)?;
        let widths = y.narrow(1, 1, self.n_bins)?;
        let widths = widths.div(&widths.sum(&[1], true)?)?;
        if e != c {
            return Err(Error::invalid(
                "UwDepth mViT",
                format!("kernel length {e} must equal the head input's {c} channels"),
            ));
        }
        // PixelWiseDotProduct: r[n, k, p] = Σ_c x[n, c, p] · kernels[n, k, c]. The original
        // computes it as (N×hw×C) · (N×C×NK) and transposes the product back; as (N×NK×C) ·
        // (N×C×hw) it is the same sums with no transposed copy of the feature map or the product.
        let r = kernels
            .matmul(&x.reshape(&[n, c, h * w])?)?
            .reshape(&[n, nk, h, w])?;
        Ok(MViTOutput {
            max_depth,
            bin_widths_normed: widths,
            range_attention_maps: r,
        })
    }
}

impl Module for MViT {
    fn children(&self, f: &mut dyn FnMut(&str, &dyn Module)) {
        f("patch_transformer_encoder", &self.patch_transformer_encoder);
        f("mlp", &self.mlp);
    }
}
