//! The gated activation `ELU(feature) ⊙ σ(gate)` of a gated convolution, as one op over the
//! conv's `[N, 2C, …]` output (both branches computed by one convolution): forward and backward
//! in `fathom_tensor::kernels::gated`.

use fathom_tensor::kernels::gated::{gated_elu_backward, gated_elu_forward};
use fathom_tensor::{Error, Float, Result, Tensor};

use crate::op::{BackwardCtx, Op};
use crate::Var;

struct GatedEluOp<T> {
    alpha: T,
}

/// `(images, elements per half)` of an `[N, 2C, …]` shape.
fn halves(shape: &[usize]) -> (usize, usize) {
    let n = shape[0];
    let half = shape[1] / 2 * shape[2..].iter().product::<usize>();
    (n, half)
}

impl<T: Float> Op<T> for GatedEluOp<T> {
    fn name(&self) -> &'static str {
        "gated_elu"
    }
    fn saves_output(&self) -> bool {
        false
    }
    fn backward(&self, ctx: &BackwardCtx<T>, g: &Tensor<T>) -> Result<Vec<Option<Tensor<T>>>> {
        if !ctx.needs(0) {
            return Ok(vec![None]);
        }
        let x = ctx.input(0);
        let (n, half) = halves(x.shape());
        let dx = gated_elu_backward(x.data(), g.data(), n, half, self.alpha);
        Ok(vec![Some(Tensor::from_vec(dx, x.shape())?)])
    }
}

impl<T: Float> Var<T> {
    /// `ELU_α(self[:, :C]) ⊙ σ(self[:, C:])` for `self` of shape `[N, 2C, …]`: the gated
    /// activation of a gated convolution whose feature and gate convs ran as one conv with `2C`
    /// output channels. The result is `[N, C, …]`.
    pub fn gated_elu(&self, alpha: T) -> Result<Var<T>> {
        let s = self.shape().to_vec();
        if s.len() < 2 || s[1] % 2 != 0 {
            return Err(Error::invalid(
                "gated_elu",
                format!("input must be N×2C×… (feature, then gate channels), got {s:?}"),
            ));
        }
        let (n, half) = halves(&s);
        let y = gated_elu_forward(self.value().data(), n, half, alpha);
        let mut out = s;
        out[1] /= 2;
        Ok(Var::from_op(
            GatedEluOp { alpha },
            &[self],
            Tensor::from_vec(y, &out)?,
        ))
    }
}
