//! NCHW CPU kernels, forward and backward, each next to a plain reference implementation.
//!
//! Kernels work on slices and a geometry struct that describes the shapes; the [`Tensor`] methods
//! (crate::Tensor) validate their operands and call in here.

pub mod conv;
pub mod conv_reference;
mod depthwise;
mod im2col;
pub mod simd;
