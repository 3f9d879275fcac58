//! `BatchNorm2d` (PyTorch's `nn.BatchNorm2d`, also serving as `BatchNorm1d` on N×C input):
//! batch statistics and a running-average update (momentum 0.1, unbiased variance) in training
//! mode, the running statistics in evaluation mode.

use std::cell::Cell;

use super::activation::{activate, Activation};
use fathom_autograd::Var;
use fathom_tensor::kernels::batch_norm::update_running_stats;
use fathom_tensor::{Float, Result, Tensor};

use super::conv::Conv2d;
use super::conv_bn::{folded_forward, FoldCache};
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
    /// This layer folded into the conv before it, for inference ([`conv_bn_act`](super::conv_bn_act)).
    pub(crate) fold_cache: FoldCache<T>,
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
            fold_cache: FoldCache::default(),
        }
    }
}

impl<T: Float> Module<T> for BatchNorm2d<T> {
    fn visit_own(&self, prefix: &str, f: &mut dyn FnMut(&str, Entry<'_, T>)) {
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
    fn set_own_training(&self, on: bool) {
        self.training.set(on);
        if on {
            // The fold keeps the tensors it came from alive; training replaces them.
            self.fold_cache.clear();
        }
    }
    fn training(&self) -> Option<bool> {
        Some(self.training.get())
    }
}

thread_local! {
    static FUSION: Cell<bool> = const { Cell::new(true) };
}

/// Runs `f` with the batch-norm fusions off on this thread: batch norm and the activation after it
/// run as separate ops, evaluation mode as the elementwise ops `(x − μ)·(1/√(σ² + ε))·γ + β`, and
/// no BatchNorm is folded into the conv before it.
/// This is the plain path the fused one is tested against (every model's training step and
/// prediction agree to float tolerance).
pub fn unfused<R>(f: impl FnOnce() -> R) -> R {
    struct Restore(bool);
    impl Drop for Restore {
        fn drop(&mut self) {
            FUSION.with(|g| g.set(self.0));
        }
    }
    let _restore = Restore(FUSION.with(|g| g.replace(false)));
    f()
}

/// False inside [`unfused`].
pub(crate) fn fusion_enabled() -> bool {
    FUSION.with(|f| f.get())
}

impl<T: Float> BatchNorm2d<T> {
    /// The layer followed by `act` (ReLU or ReLU6) as one fused op, with the same values as
    /// `BatchNorm2d` then the activation: PyTorch's `Sequential(BatchNorm2d, ReLU)`.
    ///
    /// Training mode normalises with the batch statistics and updates the running ones (momentum,
    /// unbiased variance); evaluation mode uses the running statistics. Inside [`unfused`] the
    /// same result comes from separate ops.
    pub fn forward_act(&self, x: &Var<T>, act: Activation) -> Result<Var<T>> {
        if !act.fusable() {
            return Ok(activate(&self.forward_act(x, Activation::None)?, act));
        }
        let (g, b) = (self.weight.var(), self.bias.var());
        let fused = fusion_enabled();
        if !self.training.get() {
            if !fused {
                return Ok(activate(&self.eval_unfused(x, &g, &b)?, act));
            }
            return x.batch_norm_eval(
                self.running_mean.value().data(),
                self.running_var.value().data(),
                Some((&g, &b)),
                self.eps,
                act,
            );
        }
        let (y, stats) = if fused {
            x.batch_norm_train_act(Some((&g, &b)), self.eps, act)?
        } else {
            let (y, stats) = x.batch_norm_train(Some((&g, &b)), self.eps)?;
            (activate(&y, act), stats)
        };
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
    }

    /// `y = (x − μ)·γ/√(σ² + ε) + β` with the running statistics, as separate elementwise ops.
    fn eval_unfused(&self, x: &Var<T>, g: &Var<T>, b: &Var<T>) -> Result<Var<T>> {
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

impl<T: Float> Forward<T> for BatchNorm2d<T> {
    fn forward(&self, x: &Var<T>) -> Result<Var<T>> {
        self.forward_act(x, Activation::None)
    }
    fn forward_fused(&self, x: &Var<T>, act: Activation) -> Option<Result<Var<T>>> {
        act.fusable().then(|| self.forward_act(x, act))
    }
    fn forward_folded(
        &self,
        conv: &Conv2d<T>,
        x: &Var<T>,
        act: Activation,
    ) -> Option<Result<Var<T>>> {
        folded_forward(conv, self, x, act)
    }
}

/// `nn.BatchNorm1d` on N×C (or N×C×L) input: the same computation over dimension 1.
pub type BatchNorm1d<T = f32> = BatchNorm2d<T>;
