//! Batch normalisation, in training mode (batch statistics, differentiated too, with the fused
//! backward kernel) and in evaluation mode (constant running statistics), each optionally followed
//! by a ReLU or ReLU6 fused into the same op: one pass over the data forward and backward, and
//! one saved tensor fewer than a separate activation op.

use fathom_tensor::kernels::batch_norm;
use fathom_tensor::kernels::conv::Activation;
use fathom_tensor::{Float, Result, Tensor};

use crate::op::{BackwardCtx, Op};
use crate::Var;

/// The op's name in profiles and errors: the activation is part of it.
fn op_name(train: bool, act: Activation) -> &'static str {
    match (train, act) {
        (true, Activation::None) => "batch_norm",
        (true, Activation::Relu) => "batch_norm+relu",
        (true, Activation::Relu6) => "batch_norm+relu6",
        (false, Activation::None) => "batch_norm_eval",
        (false, Activation::Relu) => "batch_norm_eval+relu",
        (false, Activation::Relu6) => "batch_norm_eval+relu6",
        // The kernels refuse these with an error naming the activation.
        (true, _) => "batch_norm+activation",
        (false, _) => "batch_norm_eval+activation",
    }
}

/// Inputs `(x[, γ, β])`; `mean`/`var` are the batch statistics (training) or the running
/// statistics (evaluation).
struct BatchNormOp<T: Float> {
    mean: Vec<T>,
    var: Vec<T>,
    eps: f64,
    act: Activation,
    train: bool,
}

impl<T: Float> Op<T> for BatchNormOp<T> {
    fn name(&self) -> &'static str {
        op_name(self.train, self.act)
    }
    /// The input and γ; β's gradient needs no forward value.
    fn saves_input(&self, i: usize) -> bool {
        i < 2
    }
    /// The output only for the fused activation's mask.
    fn saves_output(&self) -> bool {
        self.act != Activation::None
    }
    fn backward(&self, ctx: &BackwardCtx<T>, dy: &Tensor<T>) -> Result<Vec<Option<Tensor<T>>>> {
        let x = ctx.input(0);
        let (n, c, hw) = x.batch_norm_dims()?;
        let gamma = (ctx.len() > 1).then(|| ctx.input(1).data());
        let y = if self.saves_output() {
            ctx.output().data()
        } else {
            &[]
        };
        let kernel = if self.train {
            batch_norm::batch_norm_act_backward_training
        } else {
            batch_norm::batch_norm_act_backward_eval
        };
        let (dx, dg, db) = kernel(
            x.data(),
            y,
            dy.data(),
            n,
            c,
            hw,
            &self.mean,
            &self.var,
            gamma,
            self.eps,
            self.act,
        )?;
        let mut out = vec![ctx
            .needs(0)
            .then(|| Tensor::from_vec(dx, x.shape()))
            .transpose()?];
        if ctx.len() > 1 {
            out.push(
                ctx.needs(1)
                    .then(|| Tensor::from_vec(dg, &[c]))
                    .transpose()?,
            );
        }
        if ctx.len() > 2 {
            out.push(
                ctx.needs(2)
                    .then(|| Tensor::from_vec(db, &[c]))
                    .transpose()?,
            );
        }
        Ok(out)
    }
}

/// Batch statistics of one training-mode batch-norm call, for the running-average update.
#[derive(Clone, Debug)]
pub struct BatchStats<T: Float> {
    /// Per-channel mean.
    pub mean: Vec<T>,
    /// Per-channel biased variance.
    pub var: Vec<T>,
    /// Values per channel (N·H·W).
    pub count: usize,
}

impl<T: Float> Var<T> {
    /// Training-mode batch norm over N×C×… with optional affine `gamma`, `beta` (both or neither);
    /// returns the output and the batch statistics (for `update_running_stats`).
    pub fn batch_norm_train(
        &self,
        affine: Option<(&Var<T>, &Var<T>)>,
        eps: f64,
    ) -> Result<(Var<T>, BatchStats<T>)> {
        self.batch_norm_train_act(affine, eps, Activation::None)
    }

    /// [`Var::batch_norm_train`] followed by `act` (ReLU or ReLU6), as one op.
    pub fn batch_norm_train_act(
        &self,
        affine: Option<(&Var<T>, &Var<T>)>,
        eps: f64,
        act: Activation,
    ) -> Result<(Var<T>, BatchStats<T>)> {
        let (n, _, hw) = self.value().batch_norm_dims()?;
        let (y, mean, var) = self.value().batch_norm_train_act(
            affine.map(|a| a.0.value()),
            affine.map(|a| a.1.value()),
            eps,
            act,
        )?;
        let stats = BatchStats {
            mean: mean.clone(),
            var: var.clone(),
            count: n * hw,
        };
        let mut inputs = vec![self];
        if let Some((g, b)) = affine {
            inputs.extend([g, b]);
        }
        let op = BatchNormOp {
            mean,
            var,
            eps,
            act,
            train: true,
        };
        Ok((Var::from_op(op, &inputs, y), stats))
    }

    /// Evaluation-mode batch norm with the constant statistics `mean`, `var` (the running ones)
    /// and optional affine `gamma`, `beta`, followed by `act`, as one op (`x · α + (β − μ·α)` with
    /// `α = γ / sqrt(var + eps)`, PyTorch's CPU formula). Gradients flow to `x`, `γ` and `β`.
    pub fn batch_norm_eval(
        &self,
        mean: &[T],
        var: &[T],
        affine: Option<(&Var<T>, &Var<T>)>,
        eps: f64,
        act: Activation,
    ) -> Result<Var<T>> {
        let y = self.value().batch_norm_eval_act(
            mean,
            var,
            affine.map(|a| a.0.value()),
            affine.map(|a| a.1.value()),
            eps,
            act,
        )?;
        let mut inputs = vec![self];
        if let Some((g, b)) = affine {
            inputs.extend([g, b]);
        }
        let op = BatchNormOp {
            mean: mean.to_vec(),
            var: var.to_vec(),
            eps,
            act,
            train: false,
        };
        Ok(Var::from_op(op, &inputs, y))
    }
}
