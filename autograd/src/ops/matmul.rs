//! Matrix products: `dA = dY·Bᵀ`, `dB = Aᵀ·dY`, each summed back over broadcast batch dimensions.

use fathom_tensor::ops::matmul::matmul_t;
use fathom_tensor::{Error, Float, Result, Tensor};

use crate::op::{BackwardCtx, Op};
use crate::Var;

/// A matrix product, and which of its two operands need a gradient.
struct MatmulOp([bool; 2]);

impl<T: Float> Op<T> for MatmulOp {
    fn name(&self) -> &'static str {
        "matmul"
    }
    /// `dA` needs `B` and `dB` needs `A`, so an operand is kept only when the other one needs a
    /// gradient; the product itself is not read.
    fn saves_input(&self, i: usize) -> bool {
        self.0[1 - i]
    }
    fn saves_output(&self) -> bool {
        false
    }
    fn backward(&self, ctx: &BackwardCtx<T>, g: &Tensor<T>) -> Result<Vec<Option<Tensor<T>>>> {
        let ga = if ctx.needs(0) {
            Some(matmul_t(g, false, ctx.input(1), true)?.sum_to(ctx.input_shape(0))?)
        } else {
            None
        };
        let gb = if ctx.needs(1) {
            Some(matmul_t(ctx.input(0), true, g, false)?.sum_to(ctx.input_shape(1))?)
        } else {
            None
        };
        Ok(vec![ga, gb])
    }
}

impl<T: Float> Var<T> {
    /// Matrix product (`torch.matmul` semantics; 1-D operands are treated as row/column vectors).
    pub fn matmul(&self, other: &Var<T>) -> Result<Var<T>> {
        match (self.shape().len(), other.shape().len()) {
            (0, _) | (_, 0) => Err(Error::mismatch(
                "matmul",
                self.shape(),
                other.shape(),
                "0-d operands are not allowed",
            )),
            (1, _) => {
                let r = self.unsqueeze(0)?.matmul(other)?;
                let d = r.shape().len() - 2;
                r.squeeze(d)
            }
            (_, 1) => {
                let r = self.matmul(&other.unsqueeze(1)?)?;
                let d = r.shape().len() - 1;
                r.squeeze(d)
            }
            _ => Ok(Var::from_op(
                MatmulOp([self.requires_grad(), other.requires_grad()]),
                &[self, other],
                matmul_t(self.value(), false, other.value(), false)?,
            )),
        }
    }
}
