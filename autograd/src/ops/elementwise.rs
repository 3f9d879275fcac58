//! Elementwise ops with broadcasting, and unary ops whose derivative is a function of (x, y).
//!
//! Binary backward rules reduce each gradient back to its operand's shape with
//! [`Tensor::sum_to`] — the step a broadcast gradient needs.

use fathom_tensor::ops::{par_zip, par_zip3};
use fathom_tensor::{Float, Result, Tensor};

use crate::op::{BackwardCtx, Op};
use crate::Var;

/// Which binary op.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Binary {
    Add,
    Sub,
    Mul,
    Div,
    Pow,
    Maximum,
    Minimum,
}

struct BinaryOp(Binary);

impl<T: Float> Op<T> for BinaryOp {
    fn name(&self) -> &'static str {
        match self.0 {
            Binary::Add => "add",
            Binary::Sub => "sub",
            Binary::Mul => "mul",
            Binary::Div => "div",
            Binary::Pow => "pow",
            Binary::Maximum => "maximum",
            Binary::Minimum => "minimum",
        }
    }

    fn backward(&self, ctx: &BackwardCtx<T>, g: &Tensor<T>) -> Result<Vec<Option<Tensor<T>>>> {
        let (a, b) = (ctx.input(0), ctx.input(1));
        let (ga, gb): (Option<Tensor<T>>, Option<Tensor<T>>) = match self.0 {
            Binary::Add => (
                ctx.needs(0).then(|| g.clone()),
                ctx.needs(1).then(|| g.clone()),
            ),
            Binary::Sub => (
                ctx.needs(0).then(|| g.clone()),
                ctx.needs(1).then(|| g.neg()),
            ),
            Binary::Mul => (
                opt(ctx.needs(0), || g.mul(b))?,
                opt(ctx.needs(1), || g.mul(a))?,
            ),
            // d(a/b)/da = 1/b, d(a/b)/db = -a/b² = -y/b
            Binary::Div => (
                opt(ctx.needs(0), || g.div(b))?,
                opt(ctx.needs(1), || g.mul(&ctx.output().div(b)?.neg()))?,
            ),
            // d(a^b)/da = b·a^(b-1), d(a^b)/db = a^b·ln a
            Binary::Pow => (
                opt(ctx.needs(0), || {
                    g.mul(&b.mul(&a.pow(&b.add_scalar(-T::ONE))?)?)
                })?,
                opt(ctx.needs(1), || g.mul(&ctx.output().mul(&a.ln())?))?,
            ),
            // PyTorch splits the gradient evenly where a == b.
            Binary::Maximum | Binary::Minimum => {
                let sel = if self.0 == Binary::Maximum {
                    a.gt(b)?
                } else {
                    a.lt(b)?
                };
                let tie = a.eq(b)?.mul_scalar(T::from_f64(0.5));
                let wa = sel.add(&tie)?;
                (
                    opt(ctx.needs(0), || g.mul(&wa))?,
                    opt(ctx.needs(1), || g.mul(&wa.neg().add_scalar(T::ONE)))?,
                )
            }
        };
        Ok(vec![
            ga.map(|t| t.sum_to(a.shape())).transpose()?,
            gb.map(|t| t.sum_to(b.shape())).transpose()?,
        ])
    }
}

/// Runs `f` only when `needed`.
fn opt<T: Float>(needed: bool, f: impl FnOnce() -> Result<Tensor<T>>) -> Result<Option<Tensor<T>>> {
    needed.then(f).transpose()
}

/// A unary op whose derivative dy/dx is a pointwise function of x and y. The derivative is a
/// type parameter, not a boxed closure, so the backward loop inlines and vectorises it.
struct UnaryOp<F> {
    name: &'static str,
    deriv: F,
}

impl<T: Float, F: Fn(T, T) -> T + Clone + Send + Sync + 'static> Op<T> for UnaryOp<F> {
    fn name(&self) -> &'static str {
        self.name
    }
    fn backward(&self, ctx: &BackwardCtx<T>, g: &Tensor<T>) -> Result<Vec<Option<Tensor<T>>>> {
        let (x, y) = (ctx.input(0).data(), ctx.output().data());
        let deriv = self.deriv.clone();
        let d = par_zip3(g.data(), x, y, move |g, x, y| g * deriv(x, y));
        Ok(vec![Some(Tensor::from_vec(d, g.shape())?)])
    }
}

/// Leaky ReLU: the gradient is `g` where the input is positive and `slope·g` elsewhere, in one
/// branch-free pass over the gradient and the input (two streams, where [`UnaryOp`] reads the
/// output as well).
struct LeakyReluOp<T: Float> {
    slope: T,
}

impl<T: Float> Op<T> for LeakyReluOp<T> {
    fn name(&self) -> &'static str {
        "leaky_relu"
    }
    fn backward(&self, ctx: &BackwardCtx<T>, g: &Tensor<T>) -> Result<Vec<Option<Tensor<T>>>> {
        let slope = self.slope;
        let d = par_zip(g.data(), ctx.input(0).data(), move |g, x| {
            if x > T::ZERO {
                g
            } else {
                g * slope
            }
        });
        Ok(vec![Some(Tensor::from_vec(d, g.shape())?)])
    }
}

/// ReLU and ReLU6 (and `add_relu`, whose two inputs both receive the gradient): the derivative is
/// 1 where the output lies strictly inside `(0, hi)` and 0 elsewhere, read off the output alone in
/// one branch-free pass (`x > 0 ⟺ relu(x) > 0`; `0 < x < 6 ⟺ 0 < relu6(x) < 6`; NaN gives 0).
struct ClampOp<T: Float> {
    name: &'static str,
    hi: Option<T>,
}

impl<T: Float> Op<T> for ClampOp<T> {
    fn name(&self) -> &'static str {
        self.name
    }
    fn backward(&self, ctx: &BackwardCtx<T>, g: &Tensor<T>) -> Result<Vec<Option<Tensor<T>>>> {
        let y = ctx.output().data();
        let d = match self.hi {
            None => par_zip(g.data(), y, |g, y| if y > T::ZERO { g } else { T::ZERO }),
            Some(hi) => par_zip(g.data(), y, move |g, y| {
                // `&`, not `&&`: both comparisons always run, so the loop stays a vector blend.
                if (y > T::ZERO) & (y < hi) {
                    g
                } else {
                    T::ZERO
                }
            }),
        };
        let d = Tensor::from_vec(d, g.shape())?;
        Ok((0..ctx.len())
            .map(|i| ctx.needs(i).then(|| d.clone()))
            .collect())
    }
}

impl<T: Float> Var<T> {
    fn binary(&self, other: &Var<T>, op: Binary, value: Result<Tensor<T>>) -> Result<Var<T>> {
        Ok(Var::from_op(BinaryOp(op), &[self, other], value?))
    }

    /// A unary op `y = f(x)` with derivative `deriv(x, y)`; the building block of the activations,
    /// public so users can add their own pointwise functions in one line. `deriv` is inlined into
    /// the backward loop: let it capture its parameters by value (`move`), as in
    /// [`fathom_tensor::ops::par_map`].
    pub fn unary(
        &self,
        name: &'static str,
        y: Tensor<T>,
        deriv: impl Fn(T, T) -> T + Clone + Send + Sync + 'static,
    ) -> Var<T> {
        Var::from_op(UnaryOp { name, deriv }, &[self], y)
    }

    /// `self + other`, broadcasting.
    pub fn add(&self, other: &Var<T>) -> Result<Var<T>> {
        self.binary(other, Binary::Add, self.value().add(other.value()))
    }
    /// `self - other`, broadcasting.
    pub fn sub(&self, other: &Var<T>) -> Result<Var<T>> {
        self.binary(other, Binary::Sub, self.value().sub(other.value()))
    }
    /// `self * other`, broadcasting.
    pub fn mul(&self, other: &Var<T>) -> Result<Var<T>> {
        self.binary(other, Binary::Mul, self.value().mul(other.value()))
    }
    /// `self / other`, broadcasting.
    pub fn div(&self, other: &Var<T>) -> Result<Var<T>> {
        self.binary(other, Binary::Div, self.value().div(other.value()))
    }
    /// `self ^ other`, broadcasting (the exponent's gradient needs `self > 0`).
    pub fn pow(&self, other: &Var<T>) -> Result<Var<T>> {
        self.binary(other, Binary::Pow, self.value().pow(other.value()))
    }
    /// Elementwise maximum, broadcasting; ties split the gradient evenly (as PyTorch).
    pub fn maximum(&self, other: &Var<T>) -> Result<Var<T>> {
        self.binary(other, Binary::Maximum, self.value().maximum(other.value()))
    }
    /// Elementwise minimum, broadcasting; ties split the gradient evenly.
    pub fn minimum(&self, other: &Var<T>) -> Result<Var<T>> {
        self.binary(other, Binary::Minimum, self.value().minimum(other.value()))
    }

    /// `self + s`.
    pub fn add_scalar(&self, s: T) -> Var<T> {
        self.unary("add_scalar", self.value().add_scalar(s), |_, _| T::ONE)
    }
    /// `self * s`.
    pub fn mul_scalar(&self, s: T) -> Var<T> {
        self.unary("mul_scalar", self.value().mul_scalar(s), move |_, _| s)
    }
    /// `self ^ e` for a constant exponent.
    pub fn powf(&self, e: T) -> Var<T> {
        self.unary("powf", self.value().powf(e), move |x, _| {
            e * x.powf(e - T::ONE)
        })
    }
    /// `-self`.
    pub fn neg(&self) -> Var<T> {
        self.unary("neg", self.value().neg(), |_, _| -T::ONE)
    }
    /// `|self|` (gradient 0 at 0, as PyTorch's sign).
    pub fn abs(&self) -> Var<T> {
        self.unary("abs", self.value().abs(), |x, _| sign(x))
    }
    /// `e^self`.
    pub fn exp(&self) -> Var<T> {
        self.unary("exp", self.value().exp(), |_, y| y)
    }
    /// Natural logarithm.
    pub fn ln(&self) -> Var<T> {
        self.unary("ln", self.value().ln(), |x, _| T::ONE / x)
    }
    /// Square root.
    pub fn sqrt(&self) -> Var<T> {
        self.unary("sqrt", self.value().sqrt(), |_, y| T::from_f64(0.5) / y)
    }
    /// `1/sqrt(self)`.
    pub fn rsqrt(&self) -> Var<T> {
        self.unary("rsqrt", self.value().rsqrt(), |x, y| {
            T::from_f64(-0.5) * y / x
        })
    }
    /// `self²`.
    pub fn square(&self) -> Var<T> {
        self.unary("square", self.value().square(), |x, _| x + x)
    }
    /// Logistic sigmoid.
    pub fn sigmoid(&self) -> Var<T> {
        self.unary("sigmoid", self.value().sigmoid(), |_, y| y * (T::ONE - y))
    }
    /// Hyperbolic tangent.
    pub fn tanh(&self) -> Var<T> {
        self.unary("tanh", self.value().tanh(), |_, y| T::ONE - y * y)
    }
    /// `max(x, 0)` (gradient 0 at 0, as PyTorch).
    pub fn relu(&self) -> Var<T> {
        Var::from_op(
            ClampOp {
                name: "relu",
                hi: None,
            },
            &[self],
            self.value().relu(),
        )
    }
    /// `min(max(x, 0), 6)` (gradient 1 strictly inside (0, 6)).
    pub fn relu6(&self) -> Var<T> {
        Var::from_op(
            ClampOp {
                name: "relu6",
                hi: Some(T::from_f64(6.0)),
            },
            &[self],
            self.value().relu6(),
        )
    }
    /// `relu(self + other)` in one pass, the residual join of ResNet-type blocks: no tensor for the
    /// sum, one mask for both gradients. Values and gradients are those of `add` then `relu`
    /// (broadcasting operands take that path).
    pub fn add_relu(&self, other: &Var<T>) -> Result<Var<T>> {
        let (a, b) = (self.value(), other.value());
        if a.shape() != b.shape() {
            return Ok(self.add(other)?.relu());
        }
        let y = par_zip(a.data(), b.data(), |x, y| {
            let s = x + y;
            if s > T::ZERO {
                s
            } else {
                T::ZERO
            }
        });
        let y = Tensor::from_vec(y, a.shape())?;
        Ok(Var::from_op(
            ClampOp {
                name: "add_relu",
                hi: None,
            },
            &[self, other],
            y,
        ))
    }
    /// Leaky ReLU with negative `slope`.
    pub fn leaky_relu(&self, slope: T) -> Var<T> {
        Var::from_op(
            LeakyReluOp { slope },
            &[self],
            self.value().leaky_relu(slope),
        )
    }
    /// ELU with `alpha`.
    pub fn elu(&self, alpha: T) -> Var<T> {
        self.unary("elu", self.value().elu(alpha), move |x, y| {
            if x > T::ZERO {
                T::ONE
            } else {
                y + alpha
            }
        })
    }
    /// Exact (erf) GELU.
    pub fn gelu(&self) -> Var<T> {
        self.unary("gelu", self.value().gelu(), |x, _| {
            let cdf = T::from_f64(0.5)
                * (T::ONE + (x * T::from_f64(std::f64::consts::FRAC_1_SQRT_2)).erf());
            let pdf = (T::from_f64(-0.5) * x * x).exp()
                * T::from_f64(1.0 / (2.0 * std::f64::consts::PI).sqrt());
            cdf + x * pdf
        })
    }
    /// Softplus `ln(1 + e^{βx})/β`, linear above `threshold` (PyTorch's rule).
    pub fn softplus(&self, beta: T, threshold: T) -> Var<T> {
        self.unary(
            "softplus",
            self.value().softplus(beta, threshold),
            move |x, _| {
                if x * beta > threshold {
                    T::ONE
                } else {
                    fathom_tensor::ops::elementwise::sigmoid(x * beta)
                }
            },
        )
    }
    /// Clamps into `[lo, hi]`. The gradient is 1 strictly inside and 0 where clamped **and at the
    /// bounds themselves**, as PyTorch's `clamp` with number bounds (so `clamp(x, 0)` has relu's
    /// gradient at 0).
    pub fn clamp(&self, lo: Option<T>, hi: Option<T>) -> Var<T> {
        self.unary("clamp", self.value().clamp(lo, hi), move |x, _| {
            let below = lo.is_some_and(|l| x <= l);
            let above = hi.is_some_and(|h| x >= h);
            if below || above {
                T::ZERO
            } else {
                T::ONE
            }
        })
    }
}

fn sign<T: Float>(x: T) -> T {
    if x > T::ZERO {
        T::ONE
    } else if x < T::ZERO {
        -T::ONE
    } else {
        T::ZERO
    }
}

/// `torch.where(mask != 0, a, b)`: the mask is a constant; the gradient goes to `a` where the mask is
/// set and to `b` elsewhere (each reduced to its operand's shape).
pub fn where_<T: Float>(mask: &Tensor<T>, a: &Var<T>, b: &Var<T>) -> Result<Var<T>> {
    let value = fathom_tensor::where_(mask, a.value(), b.value())?;
    Ok(Var::from_op(WhereOp { mask: mask.clone() }, &[a, b], value))
}

struct WhereOp<T: Float> {
    mask: Tensor<T>,
}

impl<T: Float> Op<T> for WhereOp<T> {
    fn name(&self) -> &'static str {
        "where"
    }
    fn backward(&self, ctx: &BackwardCtx<T>, g: &Tensor<T>) -> Result<Vec<Option<Tensor<T>>>> {
        let zero = Tensor::zeros(&[]);
        let ga = opt(ctx.needs(0), || {
            fathom_tensor::where_(&self.mask, g, &zero)?.sum_to(ctx.input(0).shape())
        })?;
        let gb = opt(ctx.needs(1), || {
            fathom_tensor::where_(&self.mask, &zero, g)?.sum_to(ctx.input(1).shape())
        })?;
        Ok(vec![ga, gb])
    }
}
