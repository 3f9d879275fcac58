//! Batch normalisation in training mode, with the fused backward kernel (the batch statistics
//! depend on the input, so the mean and variance are differentiated too).

use fathom_tensor::kernels::batch_norm;
use fathom_tensor::{Float, Result, Tensor};

use crate::op::{BackwardCtx, Op};
use crate::Var;

struct BatchNormTrainOp<T: Float> {
    mean: Vec<T>,
    var: Vec<T>,
    eps: f64,
}

impl<T: Float> Op<T> for BatchNormTrainOp<T> {
    fn name(&self) -> &'static str {
        "batch_norm"
    }
    fn backward(&self, ctx: &BackwardCtx<T>, dy: &Tensor<T>) -> Result<Vec<Option<Tensor<T>>>> {
        let x = ctx.input(0);
        let (n, c, hw) = x.batch_norm_dims()?;
        let gamma = (ctx.len() > 1).then(|| ctx.input(1).data());
        let (dx, dg, db) = batch_norm::batch_norm_backward_training(
            x.data(),
            dy.data(),
            n,
            c,
            hw,
            &self.mean,
            &self.var,
            gamma,
            self.eps,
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
        let (n, _, hw) = self.value().batch_norm_dims()?;
        let (y, mean, var) = self.value().batch_norm_train(
            affine.map(|a| a.0.value()),
            affine.map(|a| a.1.value()),
            eps,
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
        Ok((
            Var::from_op(BatchNormTrainOp { mean, var, eps }, &inputs, y),
            stats,
        ))
    }
}
