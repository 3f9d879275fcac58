//! The backward pass: an iterative topological walk that frees each node's state as it goes.

use std::collections::HashMap;
use std::sync::Arc;

use fathom_tensor::{Error, Float, Result, Tensor};

use crate::op::BackwardCtx;
use crate::var::Node;
use crate::Var;

/// Gradients of the leaves a backward pass reached, keyed by [`Var::id`].
#[derive(Clone, Debug, Default)]
pub struct Grads<T: Float> {
    map: HashMap<usize, Tensor<T>>,
}

impl<T: Float> Grads<T> {
    /// The gradient of `v`, if the pass reached it.
    pub fn get(&self, v: &Var<T>) -> Option<&Tensor<T>> {
        self.map.get(&v.id())
    }

    /// Removes and returns the gradient of `v`.
    pub fn take(&mut self, v: &Var<T>) -> Option<Tensor<T>> {
        self.map.remove(&v.id())
    }

    /// Mutable access to the gradient of `v` (for clipping or scaling in place).
    pub fn get_mut(&mut self, v: &Var<T>) -> Option<&mut Tensor<T>> {
        self.map.get_mut(&v.id())
    }

    /// Every gradient held, in no particular order.
    pub fn values_mut(&mut self) -> impl Iterator<Item = &mut Tensor<T>> {
        self.map.values_mut()
    }

    /// Number of gradients held.
    pub fn len(&self) -> usize {
        self.map.len()
    }

    /// True when no gradient is held.
    pub fn is_empty(&self) -> bool {
        self.map.is_empty()
    }

    /// Adds every gradient of `other` into `self` (gradient accumulation over several batches).
    pub fn merge(&mut self, other: Grads<T>) -> Result<()> {
        for (id, g) in other.map {
            Self::accumulate(&mut self.map, id, g)?;
        }
        Ok(())
    }

    /// Sums `g` into the gradient held for `id`, in place when that buffer is not shared.
    fn accumulate(map: &mut HashMap<usize, Tensor<T>>, id: usize, g: Tensor<T>) -> Result<()> {
        match map.get_mut(&id) {
            None => {
                map.insert(id, g);
            }
            Some(old) => {
                crate::profile::time_backward("(grad accumulate)", || old.add_assign(&g))?;
            }
        }
        Ok(())
    }
}

impl<T: Float> Var<T> {
    /// Backpropagates from this scalar (one-element) value; see [`Var::backward_with`].
    pub fn backward(&self) -> Result<Grads<T>> {
        if self.value().numel() != 1 {
            return Err(Error::invalid(
                "backward",
                format!("backward() needs a one-element output, got shape {:?}; use backward_with(grad)", self.shape()),
            ));
        }
        self.backward_with(Tensor::ones(self.shape()))
    }

    /// Backpropagates `grad` = dL/d(self) and returns the gradients of every leaf parameter reached.
    ///
    /// Like PyTorch without `retain_graph`, the pass consumes the graph: each op's saved state is
    /// released once its backward has run, so peak memory falls as the pass proceeds. Branches that
    /// lead to no parameter are never visited, and values used several times have their gradients
    /// summed.
    pub fn backward_with(&self, grad: Tensor<T>) -> Result<Grads<T>> {
        grad.expect_shape("backward", "the seed gradient", self.shape())?;
        let mut order = topological_order(&self.node);
        let mut pending: HashMap<usize, Tensor<T>> = HashMap::new();
        let mut leaves = HashMap::new();
        if self.requires_grad() {
            pending.insert(self.id(), grad);
        }
        // Reverse topological order: every consumer of a node runs before the node itself.
        for slot in order.iter_mut().rev() {
            let node = slot.take().expect("each node is visited once");
            let Some(g) = pending.remove(&node.id) else {
                continue;
            };
            let recorded = node.recorded.lock().unwrap().take();
            match recorded {
                None if !node.from_op => {
                    leaves.insert(node.id, g);
                }
                None => {
                    return Err(Error::invalid(
                        "backward",
                        "the graph was already consumed by an earlier backward pass; rebuild it (run the forward again)",
                    ))
                }
                Some(rec) => {
                    let ctx = BackwardCtx {
                        op: rec.op.name(),
                        inputs: &rec.inputs,
                        output: rec.output.as_ref(),
                    };
                    let grads = crate::profile::time_backward(rec.op.name(), || rec.op.backward(&ctx, &g))?;
                    if grads.len() != rec.inputs.len() {
                        return Err(Error::invalid(
                            "backward",
                            format!("op {} returned {} gradients for {} inputs", rec.op.name(), grads.len(), rec.inputs.len()),
                        ));
                    }
                    for (input, gi) in rec.inputs.iter().map(|e| &e.node).zip(grads) {
                        let Some(gi) = gi else { continue };
                        if !input.requires_grad {
                            continue;
                        }
                        if gi.shape() != input.shape {
                            return Err(Error::invalid(
                                "backward",
                                format!("op {} returned a gradient of shape {:?} for an input of shape {:?}", rec.op.name(), gi.shape(), input.shape),
                            ));
                        }
                        Grads::accumulate(&mut pending, input.id, gi)?;
                    }
                    // `rec` (the op's saved state and its references to the inputs) drops here.
                }
            }
        }
        Ok(Grads { map: leaves })
    }
}

/// A node on the depth-first stack: the node, its gradient-requiring inputs, the next to visit.
type Frame<T> = (Arc<Node<T>>, Vec<Arc<Node<T>>>, usize);

/// Nodes reachable from `root` through gradient-requiring edges, inputs before consumers
/// (iterative depth-first search: no recursion to overflow on deep networks).
fn topological_order<T: Float>(root: &Arc<Node<T>>) -> Vec<Option<Arc<Node<T>>>> {
    let mut order = Vec::new();
    if !root.requires_grad {
        return order;
    }
    let mut visited = std::collections::HashSet::new();
    // Stack of (node, its inputs that need grad, next input to visit).
    let mut stack: Vec<Frame<T>> = Vec::new();
    visited.insert(root.id);
    stack.push((root.clone(), children(root), 0));
    while let Some((_, kids, next)) = stack.last_mut() {
        if *next < kids.len() {
            let child = kids[*next].clone();
            *next += 1;
            if visited.insert(child.id) {
                let grand = children(&child);
                stack.push((child, grand, 0));
            }
        } else {
            let (node, _, _) = stack.pop().unwrap();
            order.push(Some(node));
        }
    }
    order
}

fn children<T: Float>(node: &Arc<Node<T>>) -> Vec<Arc<Node<T>>> {
    node.recorded
        .lock()
        .unwrap()
        .as_ref()
        .map(|r| {
            r.inputs
                .iter()
                .filter(|e| e.node.requires_grad)
                .map(|e| e.node.clone())
                .collect()
        })
        .unwrap_or_default()
}
