//! Gradient-norm clipping (`torch.nn.utils.clip_grad_norm_`).

use fathom_autograd::Grads;
use fathom_tensor::Float;

use crate::param::Param;

/// Scales the gradients of `params` so that their joint L2 norm is at most `max_norm`, exactly
/// as PyTorch: `coef = max_norm / (total_norm + 1e-6)`, applied when `coef < 1`. Returns the
/// norm before clipping.
pub fn clip_grad_norm<T: Float>(grads: &mut Grads<T>, params: &[Param<T>], max_norm: f64) -> f64 {
    let total: f64 = params
        .iter()
        .filter_map(|p| p.grad(grads))
        .map(|g| {
            g.data()
                .iter()
                .map(|v| v.to_f64() * v.to_f64())
                .sum::<f64>()
        })
        .sum::<f64>()
        .sqrt();
    let coef = max_norm / (total + 1e-6);
    if coef < 1.0 {
        for p in params {
            if let Some(g) = grads.get_mut(&p.var()) {
                *g = g.mul_scalar(T::from_f64(coef));
            }
        }
    }
    total
}
