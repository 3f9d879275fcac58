//! The differentiable ops, one file per family; each op's backward sits beside its forward.

pub mod elementwise;
pub mod matmul;
pub mod movement;
pub mod reduce;
