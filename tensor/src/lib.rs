//! # fathom-tensor
//!
//! The tensor core of fathom: a contiguous, row-major [`Tensor`] generic over [`Float`] (`f32` for
//! training, `f64` for gradient checks), its creation, movement, elementwise, reduction and indexing
//! ops, and the NCHW CPU kernels every model runs on (convolution, transposed and depthwise
//! convolution, pooling, interpolation, pixel shuffle, batch-norm statistics), each with the backward
//! kernels autograd calls and a plain reference implementation it is tested against.
//!
//! Threading uses the global rayon pool (`RAYON_NUM_THREADS` sets its size); GEMM runs on faer.

#![warn(missing_docs)]

pub mod convert;
pub mod element;
pub mod error;
pub mod flops;
pub mod fs;
mod gemm_capped;
pub mod kernels;
pub mod memory;
pub mod ops;
pub mod rng;
pub mod special;
pub mod tensor;
pub mod threads;

pub use element::{Float, MatLayout};
pub use error::{Error, Result};
pub use ops::elementwise::where_;
pub use ops::movement::PadMode;
pub use ops::reduce::Indices;
pub use rng::Rng;
pub use tensor::Tensor;
