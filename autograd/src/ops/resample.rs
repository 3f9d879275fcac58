//! Interpolation (nearest, bilinear) and pixel shuffle / unshuffle.

use fathom_tensor::kernels::interp::{self, InterpGeometry};
use fathom_tensor::kernels::pixel_shuffle::{self as ps, PixelShuffleGeometry};
use fathom_tensor::ops::nn::{InterpMode, InterpTarget};
use fathom_tensor::{Float, Result, Tensor};

use crate::op::{BackwardCtx, Op};
use crate::Var;

struct InterpOp {
    g: InterpGeometry,
    mode: InterpMode,
}

impl<T: Float> Op<T> for InterpOp {
    fn name(&self) -> &'static str {
        "interpolate"
    }
    fn saves_input(&self, _: usize) -> bool {
        false
    }
    fn saves_output(&self) -> bool {
        false
    }
    fn backward(&self, ctx: &BackwardCtx<T>, dy: &Tensor<T>) -> Result<Vec<Option<Tensor<T>>>> {
        let dx = match self.mode {
            InterpMode::Nearest => interp::upsample_nearest2d_backward(&self.g, dy.data())?,
            InterpMode::Bilinear { align_corners } => {
                interp::upsample_bilinear2d_backward(&self.g, dy.data(), align_corners)?
            }
        };
        Ok(vec![Some(Tensor::from_vec(dx, ctx.input_shape(0))?)])
    }
}

struct ShuffleOp {
    r: usize,
    unshuffle: bool,
}

impl<T: Float> Op<T> for ShuffleOp {
    fn name(&self) -> &'static str {
        if self.unshuffle {
            "pixel_unshuffle"
        } else {
            "pixel_shuffle"
        }
    }
    fn saves_input(&self, _: usize) -> bool {
        false
    }
    fn saves_output(&self) -> bool {
        false
    }
    fn backward(&self, ctx: &BackwardCtx<T>, dy: &Tensor<T>) -> Result<Vec<Option<Tensor<T>>>> {
        let shape = ctx.input_shape(0);
        let [n, c, h, w] = super::nchw_shape(Op::<T>::name(self), shape)?;
        let dx = if self.unshuffle {
            ps::pixel_unshuffle_backward(&PixelShuffleGeometry::new(n, c, h, w, self.r), dy.data())?
        } else {
            ps::pixel_shuffle_backward(&PixelShuffleGeometry::new(n, c, h, w, self.r), dy.data())?
        };
        Ok(vec![Some(Tensor::from_vec(dx, shape)?)])
    }
}

impl<T: Float> Var<T> {
    /// Resampling (`F.interpolate`).
    pub fn interpolate(&self, target: InterpTarget, mode: InterpMode) -> Result<Var<T>> {
        let g = self.value().interp_geometry(target)?;
        let y = self.value().interpolate(target, mode)?;
        Ok(Var::from_op(InterpOp { g, mode }, &[self], y))
    }
    /// `F.pixel_shuffle`.
    pub fn pixel_shuffle(&self, r: usize) -> Result<Var<T>> {
        let y = self.value().pixel_shuffle(r)?;
        Ok(Var::from_op(
            ShuffleOp {
                r,
                unshuffle: false,
            },
            &[self],
            y,
        ))
    }
    /// `F.pixel_unshuffle`.
    pub fn pixel_unshuffle(&self, r: usize) -> Result<Var<T>> {
        let y = self.value().pixel_unshuffle(r)?;
        Ok(Var::from_op(ShuffleOp { r, unshuffle: true }, &[self], y))
    }
}
