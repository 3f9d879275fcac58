//! `Linear` (PyTorch's `nn.Linear`): `y = x·Wᵀ + b`, weight `[out, in]`.

use fathom_autograd::Var;
use fathom_tensor::{Float, Result, Rng};

use crate::init;
use crate::module::{Entry, Forward, Module};
use crate::param::Param;

/// A fully connected layer with PyTorch's default initialisation.
pub struct Linear<T: Float = f32> {
    /// `[out, in]`.
    pub weight: Param<T>,
    /// `[out]`, if the layer has a bias.
    pub bias: Option<Param<T>>,
}

impl<T: Float> Linear<T> {
    /// `nn.Linear(inputs, outputs, bias)`.
    pub fn new(inputs: usize, outputs: usize, bias: bool, rng: &mut Rng) -> Self {
        let weight = Param::new(init::torch_default_weight(&[outputs, inputs], rng));
        let bias = bias.then(|| Param::new(init::torch_default_bias(outputs, inputs, rng)));
        Linear { weight, bias }
    }
}

impl<T: Float> Module<T> for Linear<T> {
    fn visit_own(&self, prefix: &str, f: &mut dyn FnMut(&str, Entry<'_, T>)) {
        f(&format!("{prefix}weight"), Entry::Param(&self.weight));
        if let Some(b) = &self.bias {
            f(&format!("{prefix}bias"), Entry::Param(b));
        }
    }
}

impl<T: Float> Forward<T> for Linear<T> {
    /// `x` is `[…, in]`; the output is `[…, out]`.
    fn forward(&self, x: &Var<T>) -> Result<Var<T>> {
        let y = x.matmul_nt(&self.weight.var())?;
        match &self.bias {
            Some(b) => y.add(&b.var()),
            None => Ok(y),
        }
    }
}
