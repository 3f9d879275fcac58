//! The [`Op`] trait: the backward half of an op. Built-in ops and user ops implement it alike.
//!
//! # Writing your own op
//! Compute the forward with tensor ops, then enter the graph with [`Var::from_op`]:
//!
//! ```
//! use fathom_autograd::{BackwardCtx, Op, Var};
//! use fathom_tensor::{Result, Tensor};
//!
//! /// y = x³, with dy/dx = 3x².
//! struct Cube;
//! impl Op<f64> for Cube {
//!     fn name(&self) -> &'static str { "cube" }
//!     fn backward(&self, ctx: &BackwardCtx<f64>, grad: &Tensor<f64>) -> Result<Vec<Option<Tensor<f64>>>> {
//!         let x = ctx.input(0);
//!         Ok(vec![Some(grad.mul(&x.square().mul_scalar(3.0))?)])
//!     }
//! }
//! fn cube(x: &Var<f64>) -> Var<f64> {
//!     let y = x.value().map(|v| v * v * v);
//!     Var::from_op(Cube, &[x], y)
//! }
//!
//! let x = Var::param(Tensor::from_vec(vec![2.0], &[1]).unwrap());
//! let g = cube(&x).sum_all().backward().unwrap();
//! assert_eq!(g.get(&x).unwrap().data(), &[12.0]);
//! // And the gradient checker agrees with the hand-written backward:
//! let report = fathom_autograd::gradcheck(|v| Ok(cube(&v[0])), &[Tensor::from_vec(vec![0.3, -1.2], &[2]).unwrap()],
//!     &fathom_autograd::GradcheckOptions::default()).unwrap();
//! assert!(report.passed(), "{report}");
//! ```

use fathom_tensor::{Float, Result, Tensor};

use crate::Var;

/// What a backward rule may read: the op's inputs, its output, and which inputs need a gradient.
pub struct BackwardCtx<'a, T: Float> {
    pub(crate) inputs: &'a [Var<T>],
    pub(crate) output: &'a Tensor<T>,
}

impl<'a, T: Float> BackwardCtx<'a, T> {
    /// The forward value of input `i`.
    pub fn input(&self, i: usize) -> &Tensor<T> {
        self.inputs[i].value()
    }

    /// The forward value of the op's output.
    pub fn output(&self) -> &Tensor<T> {
        self.output
    }

    /// True when input `i` needs a gradient (a rule may skip the others and return `None`).
    pub fn needs(&self, i: usize) -> bool {
        self.inputs[i].requires_grad()
    }

    /// Number of inputs.
    pub fn len(&self) -> usize {
        self.inputs.len()
    }

    /// True for an op without inputs.
    pub fn is_empty(&self) -> bool {
        self.inputs.is_empty()
    }
}

/// The backward rule of an op: given dL/d(output), the gradient for each input.
pub trait Op<T: Float>: Send + Sync {
    /// The op's name, used in error messages.
    fn name(&self) -> &'static str;

    /// Returns one entry per input: `Some(dL/d input)` with the input's shape, or `None` when the
    /// input needs no gradient (see [`BackwardCtx::needs`]) or its gradient is zero.
    fn backward(&self, ctx: &BackwardCtx<T>, grad: &Tensor<T>) -> Result<Vec<Option<Tensor<T>>>>;
}
