//! The activation layers: [`Activation`] (fathom's one activation type, shared with the kernels'
//! epilogues) as a parameter-free layer, and [`Softmax`].

use fathom_autograd::Var;
use fathom_tensor::{Float, Result};

pub use fathom_tensor::kernels::activation::Activation;

use crate::module::{Forward, Module};

/// `act(x)` as autograd ops (each with its backward), PyTorch's `nn` functions.
pub fn activate<T: Float>(x: &Var<T>, act: Activation) -> Var<T> {
    match act {
        Activation::None => x.clone(),
        Activation::Relu => x.relu(),
        Activation::Relu6 => x.relu6(),
        Activation::LeakyRelu(s) => x.leaky_relu(T::from_f64(s)),
        Activation::Elu(a) => x.elu(T::from_f64(a)),
        Activation::Gelu => x.gelu(),
        Activation::Sigmoid => x.sigmoid(),
        Activation::Tanh => x.tanh(),
        Activation::Softplus => x.softplus(T::ONE, T::from_f64(20.0)),
    }
}

/// Activations are layers (they take an index in a `Sequential`, as in PyTorch).
impl<T: Float> Module<T> for Activation {}

impl<T: Float> Forward<T> for Activation {
    /// ReLU and ReLU6 fuse into the BatchNorm or conv before them.
    fn as_fusable_activation(&self) -> Option<Activation> {
        matches!(self, Activation::Relu | Activation::Relu6).then_some(*self)
    }
    fn forward(&self, x: &Var<T>) -> Result<Var<T>> {
        Ok(activate(x, *self))
    }
}

/// `nn.Softmax(dim)`.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Softmax(pub usize);

impl<T: Float> Module<T> for Softmax {}

impl<T: Float> Forward<T> for Softmax {
    fn forward(&self, x: &Var<T>) -> Result<Var<T>> {
        x.softmax(self.0)
    }
}
