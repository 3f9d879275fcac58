//! # fathom-autograd
//!
//! Reverse-mode automatic differentiation over [`fathom_tensor::Tensor`]. This crate is filled by the
//! autograd issue: a define-by-run graph whose every op keeps its backward rule next to its forward.

pub use fathom_tensor as tensor;
