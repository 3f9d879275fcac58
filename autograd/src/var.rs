//! [`Var`]: a tensor tracked by the autograd graph.
//!
//! A `Var` is a cheap handle: the forward value (an `Arc`-shared tensor) and an `Arc` to a node
//! holding, when a gradient is needed, the [`Op`] that made it and edges to the nodes it was made
//! from. Ops whose inputs need no gradient record nothing, and inside [`no_grad`] no op records
//! anything, so inference pays only for the forward kernels.
//!
//! The graph keeps a forward value only where a backward rule reads it, as PyTorch's saved
//! tensors do: an edge holds its input's value when the consuming op says so
//! ([`Op::saves_input`]), and a node holds its own value when its op says so
//! ([`Op::saves_output`]). Every other intermediate is freed as soon as the last `Var` handle to
//! it is dropped, in the middle of the forward pass. The output of an interpolation that only
//! feeds a concatenation, for one, never outlives the concatenation.

use std::cell::Cell;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::{Arc, Mutex};

use fathom_tensor::{Float, Tensor};

use crate::op::Op;

static NEXT_ID: AtomicUsize = AtomicUsize::new(0);

thread_local! {
    static GRAD_ENABLED: Cell<bool> = const { Cell::new(true) };
}

/// Runs `f` with graph recording off on this thread (PyTorch's `torch.no_grad()`): every `Var` made
/// inside is a constant and no backward state is kept.
pub fn no_grad<R>(f: impl FnOnce() -> R) -> R {
    struct Restore(bool);
    impl Drop for Restore {
        fn drop(&mut self) {
            GRAD_ENABLED.with(|g| g.set(self.0));
        }
    }
    let _restore = Restore(GRAD_ENABLED.with(|g| g.replace(false)));
    f()
}

/// True unless inside [`no_grad`].
pub fn grad_enabled() -> bool {
    GRAD_ENABLED.with(|g| g.get())
}

/// What the backward pass needs of a node that was made by an op.
pub(crate) struct Recorded<T: Float> {
    pub op: Box<dyn Op<T>>,
    pub inputs: Vec<Input<T>>,
    /// The node's forward value, when the op's backward reads it ([`Op::saves_output`]).
    pub output: Option<Tensor<T>>,
}

/// An op's edge to one of its inputs: the input's node, and its forward value when the op's
/// backward reads it ([`Op::saves_input`]).
pub(crate) struct Input<T: Float> {
    pub node: Arc<Node<T>>,
    pub value: Option<Tensor<T>>,
}

pub(crate) struct Node<T: Float> {
    pub id: usize,
    /// Shape of the forward value (which the node itself does not hold).
    pub shape: Vec<usize>,
    pub requires_grad: bool,
    /// `Some` for an op's output that needs a gradient, until backward consumes it.
    pub recorded: Mutex<Option<Recorded<T>>>,
    /// True for a node made by an op (as opposed to a leaf).
    pub from_op: bool,
}

/// A tensor in the autograd graph. Cloning is cheap and shares the node and the value.
pub struct Var<T: Float = f32> {
    pub(crate) node: Arc<Node<T>>,
    value: Tensor<T>,
}

impl<T: Float> Clone for Var<T> {
    fn clone(&self) -> Self {
        Var {
            node: self.node.clone(),
            value: self.value.clone(),
        }
    }
}

impl<T: Float> std::fmt::Debug for Var<T> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "Var#{}(requires_grad={}, {:?})",
            self.node.id, self.node.requires_grad, self.value
        )
    }
}

impl<T: Float> Var<T> {
    fn leaf(value: Tensor<T>, requires_grad: bool) -> Self {
        let id = NEXT_ID.fetch_add(1, Ordering::Relaxed);
        Var {
            node: Arc::new(Node {
                id,
                shape: value.shape().to_vec(),
                requires_grad,
                recorded: Mutex::new(None),
                from_op: false,
            }),
            value,
        }
    }

    /// A leaf that needs no gradient (data, targets, frozen weights).
    pub fn constant(value: Tensor<T>) -> Self {
        Self::leaf(value, false)
    }

    /// A leaf whose gradient the backward pass computes (a trainable parameter).
    pub fn param(value: Tensor<T>) -> Self {
        Self::leaf(value, true)
    }

    /// The output of `op` applied to `inputs`, whose forward result is `value`.
    ///
    /// This is how every op — built in or written by a user — enters the graph: compute the forward
    /// value with tensor ops, then hand it here with an [`Op`] that knows the backward. Nothing is
    /// recorded when no input needs a gradient or inside [`no_grad`].
    pub fn from_op(op: impl Op<T> + 'static, inputs: &[&Var<T>], value: Tensor<T>) -> Self {
        crate::trace::record(op.name(), value.shape());
        crate::profile::record_forward(op.name());
        let requires_grad = grad_enabled() && inputs.iter().any(|v| v.requires_grad());
        let id = NEXT_ID.fetch_add(1, Ordering::Relaxed);
        let recorded = requires_grad.then(|| Recorded {
            inputs: inputs
                .iter()
                .enumerate()
                .map(|(i, &v)| Input {
                    node: v.node.clone(),
                    value: op.saves_input(i).then(|| v.value.clone()),
                })
                .collect(),
            output: op.saves_output().then(|| value.clone()),
            op: Box::new(op),
        });
        Var {
            node: Arc::new(Node {
                id,
                shape: value.shape().to_vec(),
                requires_grad,
                recorded: Mutex::new(recorded),
                from_op: requires_grad,
            }),
            value,
        }
    }

    /// The forward value.
    pub fn value(&self) -> &Tensor<T> {
        &self.value
    }

    /// Shape of the value.
    pub fn shape(&self) -> &[usize] {
        self.value.shape()
    }

    /// True when a backward pass through this value reaches a parameter.
    pub fn requires_grad(&self) -> bool {
        self.node.requires_grad
    }

    /// A unique id (the key of this value's gradient in [`crate::Grads`]).
    pub fn id(&self) -> usize {
        self.node.id
    }

    /// The same value cut from the graph: no gradient flows through the result.
    pub fn detach(&self) -> Self {
        Self::constant(self.value.clone())
    }

    /// True for a leaf (made by [`Var::param`] or [`Var::constant`], not by an op).
    pub fn is_leaf(&self) -> bool {
        !self.node.from_op
    }
}
