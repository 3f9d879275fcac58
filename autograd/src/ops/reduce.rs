//! Reductions (sum, mean, max, min, var over axes) and softmax / log-softmax.

use fathom_tensor::{Float, Result, Tensor};

use crate::op::{BackwardCtx, Op};
use crate::Var;

/// The input's shape with the reduced axes kept as 1 (empty axes = all).
fn kept_shape(shape: &[usize], axes: &[usize]) -> Vec<usize> {
    shape
        .iter()
        .enumerate()
        .map(|(d, &n)| {
            if axes.is_empty() || axes.contains(&d) {
                1
            } else {
                n
            }
        })
        .collect()
}

fn count(shape: &[usize], axes: &[usize]) -> usize {
    shape
        .iter()
        .enumerate()
        .filter(|(d, _)| axes.is_empty() || axes.contains(d))
        .map(|(_, &n)| n)
        .product()
}

#[derive(Clone, Copy, PartialEq)]
enum Kind {
    Sum,
    Mean,
    Extreme,
    Var(usize),
}

struct ReduceOp {
    kind: Kind,
    axes: Vec<usize>,
}

impl<T: Float> Op<T> for ReduceOp {
    fn name(&self) -> &'static str {
        match self.kind {
            Kind::Sum => "sum",
            Kind::Mean => "mean",
            Kind::Extreme => "max/min",
            Kind::Var(_) => "var",
        }
    }
    /// Sums and means need only the input's shape; max/min and the variance need its values.
    fn saves_input(&self, _: usize) -> bool {
        matches!(self.kind, Kind::Extreme | Kind::Var(_))
    }
    fn saves_output(&self) -> bool {
        self.kind == Kind::Extreme
    }
    fn backward(&self, ctx: &BackwardCtx<T>, g: &Tensor<T>) -> Result<Vec<Option<Tensor<T>>>> {
        let shape = ctx.input_shape(0);
        let keep = kept_shape(shape, &self.axes);
        let g = g.reshape(&keep)?;
        let n = count(shape, &self.axes);
        let gx = match self.kind {
            Kind::Sum => g.broadcast_to(shape)?,
            Kind::Mean => g
                .mul_scalar(T::ONE / T::from_usize(n))
                .broadcast_to(shape)?,
            Kind::Extreme => {
                let x = ctx.input(0);
                // Split evenly among the positions that attain the extreme (PyTorch's amax/amin rule).
                let y = ctx.output().reshape(&keep)?;
                let hit = x.eq(&y)?;
                let ties = hit.sum(&self.axes, true)?;
                hit.mul(&g.div(&ties)?)?
            }
            Kind::Var(c) => {
                let x = ctx.input(0);
                let mean = x.mean(&self.axes, true)?;
                let scale = T::from_f64(2.0 / (n as f64 - c as f64));
                x.sub(&mean)?.mul(&g)?.mul_scalar(scale)
            }
        };
        Ok(vec![Some(gx)])
    }
}

struct SoftmaxOp {
    axis: usize,
    log: bool,
}

impl<T: Float> Op<T> for SoftmaxOp {
    fn name(&self) -> &'static str {
        if self.log {
            "log_softmax"
        } else {
            "softmax"
        }
    }
    fn saves_input(&self, _: usize) -> bool {
        false
    }
    fn backward(&self, ctx: &BackwardCtx<T>, g: &Tensor<T>) -> Result<Vec<Option<Tensor<T>>>> {
        let y = ctx.output();
        let gx = if self.log {
            // y = log p: dx = g - p·Σg
            g.sub(&y.exp().mul(&g.sum(&[self.axis], true)?)?)?
        } else {
            // dx = y ⊙ (g - Σ g⊙y)
            y.mul(&g.sub(&g.mul(y)?.sum(&[self.axis], true)?)?)?
        };
        Ok(vec![Some(gx)])
    }
}

impl<T: Float> Var<T> {
    fn reduce(&self, kind: Kind, axes: &[usize], value: Tensor<T>) -> Var<T> {
        let mut axes = axes.to_vec();
        axes.sort_unstable();
        axes.dedup();
        Var::from_op(ReduceOp { kind, axes }, &[self], value)
    }

    /// Sum over `axes` (empty = all).
    pub fn sum(&self, axes: &[usize], keepdim: bool) -> Result<Var<T>> {
        Ok(self.reduce(Kind::Sum, axes, self.value().sum(axes, keepdim)?))
    }
    /// Mean over `axes` (empty = all).
    pub fn mean(&self, axes: &[usize], keepdim: bool) -> Result<Var<T>> {
        Ok(self.reduce(Kind::Mean, axes, self.value().mean(axes, keepdim)?))
    }
    /// Maximum over `axes` (empty = all); the gradient is split evenly among ties.
    pub fn max(&self, axes: &[usize], keepdim: bool) -> Result<Var<T>> {
        Ok(self.reduce(Kind::Extreme, axes, self.value().max(axes, keepdim)?))
    }
    /// Minimum over `axes` (empty = all); the gradient is split evenly among ties.
    pub fn min(&self, axes: &[usize], keepdim: bool) -> Result<Var<T>> {
        Ok(self.reduce(Kind::Extreme, axes, self.value().min(axes, keepdim)?))
    }
    /// Variance over `axes` with `correction` (1 unbiased, 0 biased).
    pub fn var(&self, axes: &[usize], correction: usize, keepdim: bool) -> Result<Var<T>> {
        Ok(self.reduce(
            Kind::Var(correction),
            axes,
            self.value().var(axes, correction, keepdim)?,
        ))
    }
    /// Sum of every element, as a 0-d value.
    pub fn sum_all(&self) -> Var<T> {
        let v = Tensor::scalar(self.value().sum_all());
        self.reduce(Kind::Sum, &[], v)
    }
    /// Mean of every element, as a 0-d value.
    pub fn mean_all(&self) -> Var<T> {
        let v = Tensor::scalar(self.value().mean_all());
        self.reduce(Kind::Mean, &[], v)
    }
    /// Softmax along `axis`.
    pub fn softmax(&self, axis: usize) -> Result<Var<T>> {
        Ok(Var::from_op(
            SoftmaxOp { axis, log: false },
            &[self],
            self.value().softmax(axis)?,
        ))
    }
    /// Log-softmax along `axis`.
    pub fn log_softmax(&self, axis: usize) -> Result<Var<T>> {
        Ok(Var::from_op(
            SoftmaxOp { axis, log: true },
            &[self],
            self.value().log_softmax(axis)?,
        ))
    }
}
