//! Matrix products: `dA = dY·Bᵀ`, `dB = Aᵀ·dY`, each summed back over broadcast batch dimensions;
//! and `X·Wᵀ` with W read transposed in place (a fully connected layer), `dX = dY·W`, `dW = dYᵀ·X`.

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

/// `X·Wᵀ` for `X` of shape `[…, k]` and a 2-D `W` of shape `[n, k]`, computed on `X` viewed
/// as `[m, k]`; which of the two operands need a gradient.
struct MatmulNtOp([bool; 2]);

impl<T: Float> Op<T> for MatmulNtOp {
    fn name(&self) -> &'static str {
        "matmul"
    }
    fn saves_input(&self, i: usize) -> bool {
        self.0[1 - i]
    }
    fn saves_output(&self) -> bool {
        false
    }
    fn backward(&self, ctx: &BackwardCtx<T>, g: &Tensor<T>) -> Result<Vec<Option<Tensor<T>>>> {
        let n = g.shape()[g.ndim() - 1];
        let g2 = g.reshape(&[g.numel() / n.max(1), n])?;
        let gx = if ctx.needs(0) {
            Some(matmul_t(&g2, false, ctx.input(1), false)?.reshape(ctx.input_shape(0))?)
        } else {
            None
        };
        let gw = if ctx.needs(1) {
            let x = ctx.input(0);
            let k = x.shape()[x.ndim() - 1];
            let x2 = x.reshape(&[x.numel() / k.max(1), k])?;
            Some(matmul_t(&g2, true, &x2, false)?)
        } else {
            None
        };
        Ok(vec![gx, gw])
    }
}

impl<T: Float> Var<T> {
    /// `self · weightᵀ` for `self` of shape `[…, k]` and a 2-D `weight` of shape `[n, k]` —
    /// PyTorch's `F.linear` without the bias — reading `weight` transposed in place instead of
    /// copying `weightᵀ` (a fully connected layer's weight can be hundreds of MB). Output
    /// `[…, n]`.
    pub fn matmul_nt(&self, weight: &Var<T>) -> Result<Var<T>> {
        let (xs, ws) = (self.shape(), weight.shape());
        if xs.is_empty() || ws.len() != 2 || xs[xs.len() - 1] != ws[1] {
            return Err(Error::mismatch(
                "matmul_nt",
                xs,
                ws,
                "needs x of shape [..., k] and a 2-D weight [n, k]",
            ));
        }
        let k = ws[1];
        let x2 = self
            .value()
            .reshape(&[self.value().numel() / k.max(1), k])?;
        let y = matmul_t(&x2, false, weight.value(), true)?;
        let mut shape = xs.to_vec();
        *shape.last_mut().unwrap() = ws[0];
        Ok(Var::from_op(
            MatmulNtOp([self.requires_grad(), weight.requires_grad()]),
            &[self, weight],
            y.reshape(&shape)?,
        ))
    }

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
