//! The differentiable ops, one file per family; each op's backward sits beside its forward.

pub mod conv;
pub mod elementwise;
pub mod matmul;
pub mod movement;
pub mod norm;
pub mod pool;
pub mod reduce;
pub mod resample;
