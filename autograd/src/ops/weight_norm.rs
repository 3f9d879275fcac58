//! Weight normalisation `w = g · v / ‖v‖` (norms per slice of dimension 0), as one op: PyTorch's
//! fused `_weight_norm`. Composed of square, sum, sqrt, div and mul, the normalised direction
//! `v / ‖v‖` would stay alive for the backward pass beside `w`; this op keeps only the norms.
//!
//! The kernels (and the gradient formulas) are in `fathom_tensor::kernels::weight_norm`.

use fathom_tensor::kernels::weight_norm;
use fathom_tensor::{Error, Float, Result, Tensor};

use crate::op::{BackwardCtx, Op};
use crate::Var;

/// Inputs `(v, g)`; the per-slice norms of `v` from the forward pass.
struct WeightNormOp<T: Float> {
    norms: Vec<T>,
}

impl<T: Float> Op<T> for WeightNormOp<T> {
    fn name(&self) -> &'static str {
        "weight_norm"
    }
    /// `v` for both gradients, `g` for `v`'s.
    fn saves_input(&self, _: usize) -> bool {
        true
    }
    fn saves_output(&self) -> bool {
        false
    }
    fn backward(&self, ctx: &BackwardCtx<T>, dw: &Tensor<T>) -> Result<Vec<Option<Tensor<T>>>> {
        let (v, g) = (ctx.input(0), ctx.input(1));
        let k = v.numel() / self.norms.len().max(1);
        let (dv, dg) =
            weight_norm::backward(dw.data(), v.data(), g.data(), &self.norms, k, ctx.needs(0));
        let dv = dv.map(|d| Tensor::from_vec(d, v.shape())).transpose()?;
        let dg = ctx
            .needs(1)
            .then(|| Tensor::from_vec(dg, g.shape()))
            .transpose()?;
        Ok(vec![dv, dg])
    }
}

impl<T: Float> Var<T> {
    /// `g · self / ‖self‖` with the norm over every dimension but the first (`torch._weight_norm`
    /// with `dim=0`): `self` is the direction `v` (`[C, …]`), `g` the magnitudes, `C` elements
    /// (any shape, e.g. `[C, 1, 1, 1]`). A zero slice of `v` gives non-finite values, as in
    /// PyTorch.
    pub fn weight_norm(&self, g: &Var<T>) -> Result<Var<T>> {
        let v = self.value();
        let c = v.shape().first().copied().unwrap_or(0);
        if v.shape().len() < 2 || g.value().numel() != c {
            return Err(Error::mismatch(
                "weight_norm",
                v.shape(),
                g.shape(),
                "v must be [C, …] and g hold C magnitudes",
            ));
        }
        let k = v.numel() / c.max(1);
        let (w, norms) = weight_norm::forward(v.data(), g.value().data(), k);
        let w = Tensor::from_vec(w, v.shape())?;
        Ok(Var::from_op(WeightNormOp { norms }, &[self, g], w))
    }
}
