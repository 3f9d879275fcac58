//! `Sequential`: layers applied in order, fusing where the values stay the same.

use fathom_autograd::Var;
use fathom_tensor::{Float, Result};

use super::activation::Activation as Fused;

use crate::module::{Forward, Module};

/// Layers applied in order; children are named `"0"`, `"1"`, … as in `nn.Sequential`.
#[derive(Default)]
pub struct Sequential<T: Float = f32> {
    layers: Vec<Box<dyn Forward<T>>>,
}

impl<T: Float> Sequential<T> {
    /// An empty sequence.
    pub fn new() -> Self {
        Sequential { layers: vec![] }
    }
    /// Appends a layer (builder style).
    pub fn push(mut self, layer: impl Forward<T> + 'static) -> Self {
        self.layers.push(Box::new(layer));
        self
    }
    /// Appends a boxed layer (builder style), for layers chosen at run time; the same as
    /// [`Sequential::push`] (a `Box<dyn Forward>` is a layer) without a second box.
    pub fn push_boxed(mut self, layer: Box<dyn Forward<T>>) -> Self {
        self.layers.push(layer);
        self
    }
    /// Number of layers.
    pub fn len(&self) -> usize {
        self.layers.len()
    }
    /// True when empty.
    pub fn is_empty(&self) -> bool {
        self.layers.is_empty()
    }
}

impl<T: Float> Module<T> for Sequential<T> {
    fn children(&self, f: &mut dyn FnMut(&str, &dyn Module<T>)) {
        for (i, l) in self.layers.iter().enumerate() {
            f(&i.to_string(), l);
        }
    }
}

impl<T: Float> Forward<T> for Sequential<T> {
    /// Applies the layers in order, fusing where the values stay the same: a layer that can fold
    /// itself into the conv before it ([`Forward::forward_folded`], `BatchNorm2d` at inference)
    /// runs with that conv, and the ReLU or ReLU6 after them, as one convolution; a layer that can
    /// fuse the ReLU or ReLU6 after it ([`Forward::forward_fused`], e.g. `BatchNorm2d`) runs both
    /// as one op.
    fn forward(&self, x: &Var<T>) -> Result<Var<T>> {
        let mut h = x.clone();
        let mut i = 0;
        while i < self.layers.len() {
            let act_at = |j: usize| self.layers.get(j).and_then(|l| l.as_fusable_activation());
            let conv = self.layers[i].as_conv2d();
            if let (Some(conv), Some(norm)) = (conv, self.layers.get(i + 1)) {
                let act = act_at(i + 2);
                if let Some(y) = norm.forward_folded(conv, &h, act.unwrap_or(Fused::None)) {
                    h = y?;
                    i += 2 + usize::from(act.is_some());
                    continue;
                }
            }
            let next = act_at(i + 1);
            if let Some(fused) = next.and_then(|act| self.layers[i].forward_fused(&h, act)) {
                h = fused?;
                i += 2;
            } else {
                h = self.layers[i].forward(&h)?;
                i += 1;
            }
        }
        Ok(h)
    }
}
