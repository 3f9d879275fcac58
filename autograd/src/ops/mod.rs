//! The differentiable ops, one file per family; each op's backward sits beside its forward.

pub mod conv;
pub mod elementwise;
pub mod gated;
pub mod matmul;
pub mod movement;
pub mod norm;
pub mod pool;
pub mod reduce;
pub mod resample;
pub mod weight_norm;

/// The `[N, C, H, W]` of a 4-D shape, or an error naming `op`.
fn nchw_shape(op: &'static str, shape: &[usize]) -> fathom_tensor::Result<[usize; 4]> {
    match *shape {
        [n, c, h, w] => Ok([n, c, h, w]),
        _ => Err(fathom_tensor::Error::invalid(
            op,
            format!("the input must be 4-D (N, C, H, W), got shape {shape:?}"),
        )),
    }
}
