//! Pooling: max (backward scatters through the saved argmax indices), min (as −max(−x)), average,
//! adaptive average and global average, each backward a hand-written kernel.

use fathom_tensor::kernels::pool::{self, AdaptivePool2dGeometry, Pool2dGeometry};
use fathom_tensor::ops::nn::Pool2dOptions;
use fathom_tensor::{Float, Result, Tensor};

use crate::op::{BackwardCtx, Op};
use crate::Var;

enum Pool {
    Max(Pool2dGeometry, Vec<u32>),
    Min(Pool2dGeometry, Vec<u32>),
    Avg(Pool2dGeometry, bool),
    Adaptive(usize, usize),
    Global,
}

struct PoolOp(Pool);

impl<T: Float> Op<T> for PoolOp {
    fn name(&self) -> &'static str {
        match self.0 {
            Pool::Max(..) => "max_pool2d",
            Pool::Min(..) => "min_pool2d",
            Pool::Avg(..) => "avg_pool2d",
            Pool::Adaptive(..) => "adaptive_avg_pool2d",
            Pool::Global => "global_avg_pool2d",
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
        let [n, c, h, w] = super::nchw_shape("pool backward", shape)?;
        let dx = match &self.0 {
            Pool::Max(g, idx) => pool::max_pool2d_backward(g, dy.data(), idx)?,
            Pool::Min(g, idx) => pool::min_pool2d_backward(g, dy.data(), idx)?,
            Pool::Avg(g, cip) => pool::avg_pool2d_backward(g, dy.data(), *cip)?,
            Pool::Adaptive(oh, ow) => pool::adaptive_avg_pool2d_backward(
                &AdaptivePool2dGeometry::new(n, c, h, w, *oh, *ow),
                dy.data(),
            )?,
            Pool::Global => pool::global_avg_pool2d_backward(
                &AdaptivePool2dGeometry::global(n, c, h, w),
                dy.data(),
            )?,
        };
        Ok(vec![Some(Tensor::from_vec(dx, shape)?)])
    }
}

impl<T: Float> Var<T> {
    /// Max pooling (`F.max_pool2d`).
    pub fn max_pool2d(&self, o: &Pool2dOptions) -> Result<Var<T>> {
        let g = self.value().pool2d_geometry("max_pool2d", o)?;
        let (y, idx) = self.value().max_pool2d(o)?;
        Ok(Var::from_op(PoolOp(Pool::Max(g, idx)), &[self], y))
    }
    /// Min pooling, `-max_pool2d(-x)`.
    pub fn min_pool2d(&self, o: &Pool2dOptions) -> Result<Var<T>> {
        let g = self.value().pool2d_geometry("min_pool2d", o)?;
        let (y, idx) = self.value().min_pool2d(o)?;
        Ok(Var::from_op(PoolOp(Pool::Min(g, idx)), &[self], y))
    }
    /// Average pooling (`F.avg_pool2d`).
    pub fn avg_pool2d(&self, o: &Pool2dOptions, count_include_pad: bool) -> Result<Var<T>> {
        let g = self.value().pool2d_geometry("avg_pool2d", o)?;
        let y = self.value().avg_pool2d(o, count_include_pad)?;
        Ok(Var::from_op(
            PoolOp(Pool::Avg(g, count_include_pad)),
            &[self],
            y,
        ))
    }
    /// Adaptive average pooling to `oh × ow`.
    pub fn adaptive_avg_pool2d(&self, oh: usize, ow: usize) -> Result<Var<T>> {
        let y = self.value().adaptive_avg_pool2d(oh, ow)?;
        Ok(Var::from_op(PoolOp(Pool::Adaptive(oh, ow)), &[self], y))
    }
    /// Global average pooling to N×C×1×1.
    pub fn global_avg_pool2d(&self) -> Result<Var<T>> {
        let y = self.value().global_avg_pool2d()?;
        Ok(Var::from_op(PoolOp(Pool::Global), &[self], y))
    }
}
