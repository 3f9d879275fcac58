//! The [`Op`] trait: the backward half of an op. Built-in ops and user ops implement it alike.
//!
//! # Writing your own op
//! Compute the forward with tensor ops, then enter the graph with [`Var::from_op`](crate::Var::from_op):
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

use crate::var::Input;

/// What a backward rule may read: the op's inputs, its output, and which inputs need a gradient.
///
/// The forward values are there only where the op said it reads them ([`Op::saves_input`],
/// [`Op::saves_output`]); shapes always are.
pub struct BackwardCtx<'a, T: Float> {
    pub(crate) op: &'static str,
    pub(crate) inputs: &'a [Input<T>],
    pub(crate) output: Option<&'a Tensor<T>>,
}

impl<'a, T: Float> BackwardCtx<'a, T> {
    /// The forward value of input `i`.
    ///
    /// # Panics
    /// When the op's [`Op::saves_input`] said its backward does not read input `i`: the graph did
    /// not keep the value. That is a bug in the op (use [`BackwardCtx::input_shape`] for the shape).
    pub fn input(&self, i: usize) -> &Tensor<T> {
        self.inputs[i].value.as_ref().unwrap_or_else(|| {
            panic!(
                "op {}: backward read the value of input {i}, but saves_input({i}) is false",
                self.op
            )
        })
    }

    /// The shape of input `i` (kept whether or not its value is).
    pub fn input_shape(&self, i: usize) -> &[usize] {
        &self.inputs[i].node.shape
    }

    /// The forward value of the op's output.
    ///
    /// # Panics
    /// When the op's [`Op::saves_output`] is false: the graph did not keep the value.
    pub fn output(&self) -> &Tensor<T> {
        self.output.unwrap_or_else(|| {
            panic!(
                "op {}: backward read its output value, but saves_output is false",
                self.op
            )
        })
    }

    /// True when input `i` needs a gradient (a rule may skip the others and return `None`).
    pub fn needs(&self, i: usize) -> bool {
        self.inputs[i].node.requires_grad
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

    /// Whether [`Op::backward`] reads the forward value of input `i` ([`BackwardCtx::input`]).
    /// When it does not, the graph keeps only the input's shape, and the value is freed as soon as
    /// nothing else holds it. The default keeps every input.
    fn saves_input(&self, i: usize) -> bool {
        let _ = i;
        true
    }

    /// Whether [`Op::backward`] reads the op's own output value ([`BackwardCtx::output`]). The
    /// default keeps it.
    fn saves_output(&self) -> bool {
        true
    }
}
