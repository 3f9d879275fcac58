//! Convolution and transposed convolution. The backward passes call the tensor core's hand-written
//! input- and weight-gradient kernels (GEMM + col2im, GEMM with per-thread accumulation), not a
//! composition of small ops.

use fathom_tensor::kernels::conv::{self, Conv2dGeometry, ConvTranspose2dGeometry};
use fathom_tensor::ops::nn::{Conv2dOptions, ConvTranspose2dOptions};
use fathom_tensor::{Float, Result, Tensor};

use crate::op::{BackwardCtx, Op};
use crate::Var;

struct Conv2dOp {
    g: Conv2dGeometry,
}

impl<T: Float> Op<T> for Conv2dOp {
    fn name(&self) -> &'static str {
        "conv2d"
    }
    fn backward(&self, ctx: &BackwardCtx<T>, dy: &Tensor<T>) -> Result<Vec<Option<Tensor<T>>>> {
        let (x, w) = (ctx.input(0), ctx.input(1));
        let dx = if ctx.needs(0) {
            Some(Tensor::from_vec(
                conv::conv2d_backward_input(&self.g, dy.data(), w.data())?,
                x.shape(),
            )?)
        } else {
            None
        };
        let dw = if ctx.needs(1) {
            Some(Tensor::from_vec(
                conv::conv2d_backward_weight(&self.g, x.data(), dy.data())?,
                w.shape(),
            )?)
        } else {
            None
        };
        let mut out = vec![dx, dw];
        if ctx.len() == 3 {
            out.push(if ctx.needs(2) {
                Some(Tensor::from_vec(
                    conv::conv2d_backward_bias(&self.g, dy.data()),
                    &[self.g.c_out],
                )?)
            } else {
                None
            });
        }
        Ok(out)
    }
}

struct ConvTranspose2dOp {
    g: ConvTranspose2dGeometry,
}

impl<T: Float> Op<T> for ConvTranspose2dOp {
    fn name(&self) -> &'static str {
        "conv_transpose2d"
    }
    fn backward(&self, ctx: &BackwardCtx<T>, dy: &Tensor<T>) -> Result<Vec<Option<Tensor<T>>>> {
        let (x, w) = (ctx.input(0), ctx.input(1));
        let dx = if ctx.needs(0) {
            Some(Tensor::from_vec(
                conv::conv_transpose2d_backward_input(&self.g, dy.data(), w.data())?,
                x.shape(),
            )?)
        } else {
            None
        };
        let dw = if ctx.needs(1) {
            Some(Tensor::from_vec(
                conv::conv_transpose2d_backward_weight(&self.g, x.data(), dy.data())?,
                w.shape(),
            )?)
        } else {
            None
        };
        let mut out = vec![dx, dw];
        if ctx.len() == 3 {
            out.push(if ctx.needs(2) {
                Some(Tensor::from_vec(
                    conv::conv_transpose2d_backward_bias(&self.g, dy.data()),
                    &[self.g.c_out],
                )?)
            } else {
                None
            });
        }
        Ok(out)
    }
}

impl<T: Float> Var<T> {
    /// 2-D convolution (`F.conv2d`); `bias` has C_out elements.
    pub fn conv2d(&self, w: &Var<T>, bias: Option<&Var<T>>, o: &Conv2dOptions) -> Result<Var<T>> {
        let g = self.value().conv2d_geometry(w.value(), o)?;
        let y = self.value().conv2d(w.value(), bias.map(|b| b.value()), o)?;
        let mut inputs = vec![self, w];
        inputs.extend(bias);
        Ok(Var::from_op(Conv2dOp { g }, &inputs, y))
    }

    /// Transposed 2-D convolution (`F.conv_transpose2d`); weight C_in×(C_out/groups)×kh×kw.
    pub fn conv_transpose2d(
        &self,
        w: &Var<T>,
        bias: Option<&Var<T>>,
        o: &ConvTranspose2dOptions,
    ) -> Result<Var<T>> {
        let g = self.value().conv_transpose2d_geometry(w.value(), o)?;
        let y = self
            .value()
            .conv_transpose2d(w.value(), bias.map(|b| b.value()), o)?;
        let mut inputs = vec![self, w];
        inputs.extend(bias);
        Ok(Var::from_op(ConvTranspose2dOp { g }, &inputs, y))
    }
}
