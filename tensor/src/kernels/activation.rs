//! [`Activation`]: the one activation type of fathom. `nn`'s activation layers are its values
//! (`Sequential::push(Activation::Relu)`), and the kernels apply it in their epilogues (conv and
//! depthwise outputs, batch norm): every variant in the forward epilogues of convolutions, the
//! ReLU family alone where a fused backward needs its mask ([`Activation::fusable`]).

use crate::ops::elementwise::{gelu, softplus};
use crate::Float;

/// An elementwise activation, with PyTorch's definitions.
#[derive(Clone, Copy, Debug, PartialEq, Default)]
pub enum Activation {
    /// Identity (`nn.Identity`).
    #[default]
    None,
    /// `max(x, 0)` (`nn.ReLU`).
    Relu,
    /// `min(max(x, 0), 6)` (`nn.ReLU6`).
    Relu6,
    /// `x` for `x > 0`, else `slope·x` (`nn.LeakyReLU(slope)`).
    LeakyRelu(f64),
    /// `x` for `x > 0`, else `alpha·(eˣ − 1)` (`nn.ELU(alpha)`).
    Elu(f64),
    /// Exact GELU, `x·Φ(x)` (`nn.GELU()`).
    Gelu,
    /// Logistic sigmoid (`nn.Sigmoid`).
    Sigmoid,
    /// Hyperbolic tangent (`nn.Tanh`).
    Tanh,
    /// `ln(1 + eˣ)`, `x` above 20 (`nn.Softplus()`: β = 1, threshold 20).
    Softplus,
}

impl Activation {
    /// True for the activations a fused kernel can also differentiate from its output alone (the
    /// identity, ReLU, ReLU6): batch norm + activation in training, and the activation a layer
    /// before it may absorb.
    pub fn fusable(self) -> bool {
        matches!(
            self,
            Activation::None | Activation::Relu | Activation::Relu6
        )
    }

    /// The activation of one value.
    #[inline]
    pub fn of<T: Float>(self, x: T) -> T {
        match self {
            Activation::None => x,
            Activation::Relu => relu(x),
            Activation::Relu6 => relu6(x),
            Activation::LeakyRelu(s) => {
                if x > T::ZERO {
                    x
                } else {
                    x * T::from_f64(s)
                }
            }
            // One-element slices: the same (vectorised for f32) functions as the epilogue.
            Activation::Elu(a) => {
                let mut v = [x];
                T::elu_in_place(&mut v, T::from_f64(a));
                v[0]
            }
            Activation::Gelu => gelu(x),
            Activation::Sigmoid => {
                let mut v = [x];
                T::sigmoid_in_place(&mut v);
                v[0]
            }
            Activation::Tanh => x.tanh(),
            Activation::Softplus => softplus(x, T::ONE, T::from_f64(20.0)),
        }
    }

    /// Applies the activation to every element of `v` in place.
    #[inline]
    pub fn apply<T: Float>(self, v: &mut [T]) {
        self.apply_with_bias(v, T::ZERO);
    }

    /// `v ← act(v + bias)` for every element, in one pass. Every element is stored whatever its
    /// value: a conditional store would compile to a branch per element, mispredicted about half
    /// the time on activations, where this loop vectorises to compare-and-blend. NaN stays NaN.
    #[inline]
    pub fn apply_with_bias<T: Float>(self, v: &mut [T], bias: T) {
        match self {
            Activation::None => add_bias(v, bias),
            Activation::Relu => v.iter_mut().for_each(|x| *x = relu(*x + bias)),
            Activation::Relu6 => v.iter_mut().for_each(|x| *x = relu6(*x + bias)),
            Activation::Elu(a) => {
                add_bias(v, bias);
                T::elu_in_place(v, T::from_f64(a));
            }
            Activation::Sigmoid => {
                add_bias(v, bias);
                T::sigmoid_in_place(v);
            }
            other => v.iter_mut().for_each(|x| *x = other.of(*x + bias)),
        }
    }

    /// [`Activation::apply`] on one register-sized block, always inlined: ReLU and ReLU6 stay in
    /// the caller's registers (and its instruction set, inside [`super::simd::dispatch`]); the
    /// others call [`Activation::apply`].
    #[inline(always)]
    pub fn apply_lanes<T: Float, const L: usize>(self, v: &mut [T; L]) {
        match self {
            Activation::None => {}
            Activation::Relu => v.iter_mut().for_each(|x| *x = relu(*x)),
            Activation::Relu6 => v.iter_mut().for_each(|x| *x = relu6(*x)),
            other => other.apply(v),
        }
    }
}

/// `max(x, 0)`, NaN kept (a compare and a blend when vectorised).
#[inline(always)]
fn relu<T: Float>(x: T) -> T {
    if x < T::ZERO {
        T::ZERO
    } else {
        x
    }
}

/// `min(max(x, 0), 6)`, NaN kept.
#[inline(always)]
fn relu6<T: Float>(x: T) -> T {
    let six = T::from_f64(6.0);
    let a = relu(x);
    if a > six {
        six
    } else {
        a
    }
}

/// `v ← v + bias`, skipped for a zero bias.
#[inline]
fn add_bias<T: Float>(v: &mut [T], bias: T) {
    if bias != T::ZERO {
        v.iter_mut().for_each(|x| *x += bias);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn each_variant_is_its_pytorch_function_and_the_epilogue_agrees() {
        let xs = [-3.0f64, -0.5, 0.0, 0.25, 2.0, 7.5, 30.0];
        let want = |a: Activation, x: f64| -> f64 {
            match a {
                Activation::None => x,
                Activation::Relu => x.max(0.0),
                Activation::Relu6 => x.clamp(0.0, 6.0),
                Activation::LeakyRelu(s) => {
                    if x > 0.0 {
                        x
                    } else {
                        s * x
                    }
                }
                Activation::Elu(al) => {
                    if x > 0.0 {
                        x
                    } else {
                        al * (x.exp() - 1.0)
                    }
                }
                Activation::Gelu => 0.5 * x * (1.0 + crate::special::erf_f64(x / 2f64.sqrt())),
                Activation::Sigmoid => 1.0 / (1.0 + (-x).exp()),
                Activation::Tanh => x.tanh(),
                Activation::Softplus => {
                    if x > 20.0 {
                        x
                    } else {
                        x.exp().ln_1p()
                    }
                }
            }
        };
        for a in [
            Activation::None,
            Activation::Relu,
            Activation::Relu6,
            Activation::LeakyRelu(0.1),
            Activation::Elu(1.3),
            Activation::Gelu,
            Activation::Sigmoid,
            Activation::Tanh,
            Activation::Softplus,
        ] {
            let mut v: Vec<f64> = xs.iter().map(|x| x - 0.125).collect();
            a.apply_with_bias(&mut v, 0.125);
            for (&x, &got) in xs.iter().zip(&v) {
                let w = want(a, x);
                assert!(
                    (got - w).abs() <= 1e-12 * (1.0 + w.abs()),
                    "{a:?}({x}) = {got}, want {w}"
                );
                assert_eq!(a.of(x), got, "{a:?}: of and the epilogue differ at {x}");
            }
        }
        assert!(Activation::Relu6.fusable() && !Activation::Gelu.fusable());
    }
}
