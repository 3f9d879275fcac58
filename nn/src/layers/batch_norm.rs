//! `BatchNorm2d` (PyTorch's `nn.BatchNorm2d`, also serving as `BatchNorm1d` on N×C input):
//! batch statistics and a running-average update (momentum 0.1, unbiased variance) in training
//! mode, the running statistics in evaluation mode.

use fathom_autograd::Var;
use fathom_tensor::kernels::batch_norm::update_running_stats;
use fathom_tensor::{Float, Result, Tensor};

use crate::module::{Entry, Forward, Module, Training};
use crate::param::{Buffer, Counter, Param};

/// Batch normalisation over the channel dimension (dim 1) of N×C×… input.
pub struct BatchNorm2d<T: Float = f32> {
    /// γ, `[C]` (ones at init).
    pub weight: Param<T>,
    /// β, `[C]` (zeros at init).
    pub bias: Param<T>,
    /// Running mean, `[C]`.
    pub running_mean: Buffer<T>,
    /// Running (unbiased) variance, `[C]`.
    pub running_var: Buffer<T>,
    /// Training-mode calls so far.
    pub num_batches_tracked: Counter,
    /// Running-average momentum (PyTorch default 0.1).
    pub momentum: f64,
    /// Added to the variance (PyTorch default 1e-5).
    pub eps: f64,
    /// Training (batch statistics) or evaluation (running statistics).
    pub training: Training,
}

impl<T: Float> BatchNorm2d<T> {
    /// `nn.BatchNorm2d(c)` with PyTorch's defaults.
    pub fn new(c: usize) -> Self {
        BatchNorm2d {
            weight: Param::new(Tensor::ones(&[c])),
            bias: Param::new(Tensor::zeros(&[c])),
            running_mean: Buffer::new(Tensor::zeros(&[c])),
            running_var: Buffer::new(Tensor::ones(&[c])),
            num_batches_tracked: Counter::default(),
            momentum: 0.1,
            eps: 1e-5,
            training: Training::default(),
        }
    }
}

impl<T: Float> Module<T> for BatchNorm2d<T> {
    fn visit(&self, prefix: &str, f: &mut dyn FnMut(&str, Entry<'_, T>)) {
        f(&format!("{prefix}weight"), Entry::Param(&self.weight));
        f(&format!("{prefix}bias"), Entry::Param(&self.bias));
        f(
            &format!("{prefix}running_mean"),
            Entry::Buffer(&self.running_mean),
        );
        f(
            &format!("{prefix}running_var"),
            Entry::Buffer(&self.running_var),
        );
        f(
            &format!("{prefix}num_batches_tracked"),
            Entry::Counter(&self.num_batches_tracked),
        );
    }
    fn set_training(&self, on: bool) {
        self.training.set(on);
    }
}

impl<T: Float> Forward<T> for BatchNorm2d<T> {
    fn forward(&self, x: &Var<T>) -> Result<Var<T>> {
        let (g, b) = (self.weight.var(), self.bias.var());
        if self.training.get() {
            let (y, stats) = x.batch_norm_train(Some((&g, &b)), self.eps)?;
            let (mut rm, mut rv) = (
                self.running_mean.value().to_vec(),
                self.running_var.value().to_vec(),
            );
            update_running_stats(
                &mut rm,
                &mut rv,
                &stats.mean,
                &stats.var,
                stats.count,
                self.momentum,
            )?;
            let c = rm.len();
            self.running_mean.set(Tensor::from_vec(rm, &[c])?)?;
            self.running_var.set(Tensor::from_vec(rv, &[c])?)?;
            self.num_batches_tracked.incr();
            Ok(y)
        } else {
            // y = (x − μ)·γ/√(σ² + ε) + β with the running statistics, as differentiable ops.
            let c = self.weight.shape()[0];
            let mut shape = vec![1; x.shape().len()];
            shape[1] = c;
            let mean = Var::constant(self.running_mean.value().reshape(&shape)?);
            let inv = Var::constant(
                self.running_var
                    .value()
                    .add_scalar(T::from_f64(self.eps))
                    .rsqrt()
                    .reshape(&shape)?,
            );
            x.sub(&mean)?
                .mul(&inv)?
                .mul(&g.reshape(&shape)?)?
                .add(&b.reshape(&shape)?)
        }
    }
}

/// `nn.BatchNorm1d` on N×C (or N×C×L) input: the same computation over dimension 1.
pub type BatchNorm1d<T = f32> = BatchNorm2d<T>;
