//! Layers, each in its own file and named after its PyTorch counterpart.

pub mod batch_norm;
pub mod conv;
pub mod linear;
pub mod sequential;

pub use batch_norm::BatchNorm2d;
pub use conv::Conv2d;
pub use linear::Linear;
pub use sequential::{Activation, Sequential};
