//! # fathom
//!
//! Monocular depth estimation and depth completion in Rust, on fathom's own CPU tensor engine.
//! This facade re-exports the member crates under short names.

pub use fathom_autograd as autograd;
pub use fathom_data as data;
pub use fathom_models as models;
pub use fathom_nn as nn;
pub use fathom_tensor as tensor;
pub use fathom_tensor::{Float, Tensor};

pub mod experiment;
pub mod train;
