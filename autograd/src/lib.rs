//! # fathom-autograd
//!
//! Reverse-mode automatic differentiation over [`fathom_tensor::Tensor`].
//!
//! - [`Var`] is a tensor in a define-by-run graph. Every op is a forward computed with tensor ops
//!   plus an [`Op`] (its backward rule) handed to [`Var::from_op`]; the rule sits beside the forward
//!   in `src/ops/<family>.rs`. Users add ops the same way, without editing this crate.
//! - [`Var::backward`] walks the graph in iterative topological order, visits only branches that
//!   lead to a parameter, sums gradients of values used several times, and releases each op's state
//!   once its backward has run.
//! - The graph keeps a forward value only where a backward rule reads it: each [`Op`] says which
//!   of its inputs and whether its output it needs ([`Op::saves_input`], [`Op::saves_output`]),
//!   like PyTorch's saved tensors. An intermediate nothing reads (an interpolation feeding a
//!   concatenation, a conv output feeding a leaky ReLU) is freed with its last `Var` handle,
//!   during the forward pass.
//! - [`no_grad`] turns recording off; [`Var::detach`] cuts the graph.
//! - [`gradcheck`] compares any function's backward against central differences in f64.
//!
//! ```
//! use fathom_autograd::Var;
//! use fathom_tensor::Tensor;
//! let w = Var::param(Tensor::<f64>::from_vec(vec![1.0, -2.0], &[2]).unwrap());
//! let x = Var::constant(Tensor::from_vec(vec![3.0, 4.0], &[2]).unwrap());
//! let loss = (&w * &x).relu().sum_all();
//! let grads = loss.backward().unwrap();
//! assert_eq!(grads.get(&w).unwrap().data(), &[3.0, 0.0]);
//! ```

#![warn(missing_docs)]

pub mod backward;
pub mod gradcheck;
pub mod op;
pub mod ops;
pub mod overload;
pub mod profile;
pub mod trace;
pub mod var;

pub use backward::Grads;
pub use fathom_tensor as tensor;
pub use gradcheck::{gradcheck, GradcheckOptions, GradcheckReport};
pub use op::{BackwardCtx, Op};
pub use ops::elementwise::where_;
pub use var::{grad_enabled, no_grad, Var};
