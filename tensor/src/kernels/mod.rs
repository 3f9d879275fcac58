//! NCHW CPU kernels, forward and backward, each next to a plain reference implementation.
//!
//! Kernels work on slices and a geometry struct that describes the shapes; the
//! [`Tensor`](crate::Tensor) methods in [`crate::ops::nn`] validate their operands and call in here.

pub mod activation;
pub mod batch_norm;
pub mod channels_last;
pub mod conv;
pub mod conv_reference;
mod depthwise;
mod depthwise_rows;
pub mod gated;
mod im2col;
pub mod interp;
pub mod interp_reference;
pub mod pixel_shuffle;
pub mod pointwise;
pub mod pool;
pub mod pool_reference;
pub mod simd;
pub mod weight_norm;
mod winograd;
mod winograd4;
mod winograd_driver;
