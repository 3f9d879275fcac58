//! Elementwise ops with broadcasting, and unary ops whose derivative is a function of (x, y).
//!
//! Binary backward rules reduce each gradient back to its operand's shape with
//! [`Tensor::sum_to`] — the step a broadcast gradient needs.

use fathom_tensor::ops::{par_map, par_zip, par_zip3};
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

/// A binary op, and which of its two operands need a gradient (a product keeps an operand
/// only for the other one's gradient).
struct BinaryOp(Binary, [bool; 2]);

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

    /// Sums and differences need only the shapes; a product needs each operand for the other
    /// one's gradient; a quotient's gradient needs the divisor and the output, not the dividend.
    fn saves_input(&self, i: usize) -> bool {
        match self.0 {
            Binary::Add | Binary::Sub => false,
            Binary::Mul => self.1[1 - i],
            Binary::Div => i == 1,
            Binary::Pow | Binary::Maximum | Binary::Minimum => true,
        }
    }

    fn saves_output(&self) -> bool {
        matches!(self.0, Binary::Div | Binary::Pow)
    }

    fn backward(&self, ctx: &BackwardCtx<T>, g: &Tensor<T>) -> Result<Vec<Option<Tensor<T>>>> {
        let (a, b) = (|| ctx.input(0), || ctx.input(1));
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
                opt(ctx.needs(0), || g.mul(b()))?,
                opt(ctx.needs(1), || g.mul(a()))?,
            ),
            // d(a/b)/da = 1/b, d(a/b)/db = -a/b² = -y/b
            Binary::Div => (
                opt(ctx.needs(0), || g.div(b()))?,
                opt(ctx.needs(1), || g.mul(&ctx.output().div(b())?.neg()))?,
            ),
            // d(a^b)/da = b·a^(b-1), d(a^b)/db = a^b·ln a
            Binary::Pow => {
                let (a, b) = (a(), b());
                (
                    opt(ctx.needs(0), || {
                        g.mul(&b.mul(&a.pow(&b.add_scalar(-T::ONE))?)?)
                    })?,
                    opt(ctx.needs(1), || g.mul(&ctx.output().mul(&a.ln())?))?,
                )
            }
            // PyTorch splits the gradient evenly where a == b.
            Binary::Maximum | Binary::Minimum => {
                let (a, b) = (a(), b());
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
            ga.map(|t| t.sum_to(ctx.input_shape(0))).transpose()?,
            gb.map(|t| t.sum_to(ctx.input_shape(1))).transpose()?,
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
    reads: Reads,
}

/// Which forward values a [`UnaryOp`]'s derivative reads; the one it does not read is passed as
/// zero, and the graph does not keep it.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Reads {
    /// Neither: the derivative is a constant (`add_scalar`, `mul_scalar`, `neg`).
    Nothing,
    /// The input `x` alone.
    X,
    /// The output `y` alone.
    Y,
    /// Both.
    Both,
}

impl<T: Float, F: Fn(T, T) -> T + Clone + Send + Sync + 'static> Op<T> for UnaryOp<F> {
    fn name(&self) -> &'static str {
        self.name
    }
    fn saves_input(&self, _: usize) -> bool {
        matches!(self.reads, Reads::X | Reads::Both)
    }

    fn saves_output(&self) -> bool {
        matches!(self.reads, Reads::Y | Reads::Both)
    }

    fn backward(&self, ctx: &BackwardCtx<T>, g: &Tensor<T>) -> Result<Vec<Option<Tensor<T>>>> {
        let deriv = self.deriv.clone();
        let z = T::ZERO;
        let d = match self.reads {
            Reads::Nothing => par_map(g.data(), move |g| g * deriv(z, z)),
            Reads::X => par_zip(g.data(), ctx.input(0).data(), move |g, x| g * deriv(x, z)),
            Reads::Y => par_zip(g.data(), ctx.output().data(), move |g, y| g * deriv(z, y)),
            Reads::Both => {
                let (x, y) = (ctx.input(0).data(), ctx.output().data());
                par_zip3(g.data(), x, y, move |g, x, y| g * deriv(x, y))
            }
        };
        Ok(vec![Some(Tensor::from_vec(d, g.shape())?)])
    }
}

/// Leaky ReLU: the gradient is `g` where the input is positive and `slope·g` elsewhere, in one
/// branch-free pass over the gradient and one forward value (two streams, where [`UnaryOp`] reads
/// both). With `slope ≥ 0` the output has the input's sign (`x > 0 ⟺ y > 0`, NaN in both
/// cases false), so the output is the value kept, and the input (often a conv's output nothing
/// else needs) is freed; a negative slope flips the sign and keeps the input.
struct LeakyReluOp<T: Float> {
    slope: T,
}

impl<T: Float> LeakyReluOp<T> {
    fn reads_output(&self) -> bool {
        self.slope >= T::ZERO
    }
}

impl<T: Float> Op<T> for LeakyReluOp<T> {
    fn name(&self) -> &'static str {
        "leaky_relu"
    }
    fn saves_input(&self, _: usize) -> bool {
        !self.reads_output()
    }
    fn saves_output(&self) -> bool {
        self.reads_output()
    }
    fn backward(&self, ctx: &BackwardCtx<T>, g: &Tensor<T>) -> Result<Vec<Option<Tensor<T>>>> {
        let slope = self.slope;
        let v = if self.reads_output() {
            ctx.output()
        } else {
            ctx.input(0)
        };
        let d = par_zip(
            g.data(),
            v.data(),
            move |g, x| {
                if x > T::ZERO {
                    g
                } else {
                    g * slope
                }
            },
        );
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
    fn saves_input(&self, _: usize) -> bool {
        false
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
        let needs = [self.requires_grad(), other.requires_grad()];
        Ok(Var::from_op(BinaryOp(op, needs), &[self, other], value?))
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
        self.unary_reading(name, y, Reads::Both, deriv)
    }

    /// [`Var::unary`] for a derivative that reads only the values `reads` names.
    fn unary_reading(
        &self,
        name: &'static str,
        y: Tensor<T>,
        reads: Reads,
        deriv: impl Fn(T, T) -> T + Clone + Send + Sync + 'static,
    ) -> Var<T> {
        Var::from_op(UnaryOp { name, deriv, reads }, &[self], y)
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
        self.unary_reading(
            "add_scalar",
            self.value().add_scalar(s),
            Reads::Nothing,
            |_, _| T::ONE,
        )
    }
    /// `self * s`.
    pub fn mul_scalar(&self, s: T) -> Var<T> {
        self.unary_reading(
            "mul_scalar",
            self.value().mul_scalar(s),
            Reads::Nothing,
            move |_, _| s,
        )
    }
    /// `self ^ e` for a constant exponent.
    pub fn powf(&self, e: T) -> Var<T> {
        self.unary_reading("powf", self.value().powf(e), Reads::X, move |x, _| {
            e * x.powf(e - T::ONE)
        })
    }
    /// `-self`.
    pub fn neg(&self) -> Var<T> {
        self.unary_reading("neg", self.value().neg(), Reads::Nothing, |_, _| -T::ONE)
    }
    /// `|self|` (gradient 0 at 0, as PyTorch's sign).
    pub fn abs(&self) -> Var<T> {
        self.unary_reading("abs", self.value().abs(), Reads::X, |x, _| sign(x))
    }
    /// `e^self`.
    pub fn exp(&self) -> Var<T> {
        self.unary_reading("exp", self.value().exp(), Reads::Y, |_, y| y)
    }
    /// Natural logarithm.
    pub fn ln(&self) -> Var<T> {
        self.unary_reading("ln", self.value().ln(), Reads::X, |x, _| T::ONE / x)
    }
    /// Square root.
    pub fn sqrt(&self) -> Var<T> {
        self.unary_reading("sqrt", self.value().sqrt(), Reads::Y, |_, y| {
            T::from_f64(0.5) / y
        })
    }
    /// `1/sqrt(self)`.
    pub fn rsqrt(&self) -> Var<T> {
        self.unary_reading("rsqrt", self.value().rsqrt(), Reads::Both, |x, y| {
            T::from_f64(-0.5) * y / x
        })
    }
    /// `self²`.
    pub fn square(&self) -> Var<T> {
        self.unary_reading("square", self.value().square(), Reads::X, |x, _| x + x)
    }
    /// Logistic sigmoid.
    pub fn sigmoid(&self) -> Var<T> {
        self.unary_reading("sigmoid", self.value().sigmoid(), Reads::Y, |_, y| {
            y * (T::ONE - y)
        })
    }
    /// Hyperbolic tangent.
    pub fn tanh(&self) -> Var<T> {
        self.unary_reading("tanh", self.value().tanh(), Reads::Y, |_, y| T::ONE - y * y)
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
        self.unary_reading("elu", self.value().elu(alpha), Reads::Both, move |x, y| {
            if x > T::ZERO {
                T::ONE
            } else {
                y + alpha
            }
        })
    }
    /// Exact (erf) GELU.
    pub fn gelu(&self) -> Var<T> {
        self.unary_reading("gelu", self.value().gelu(), Reads::X, |x, _| {
            let cdf = T::from_f64(0.5)
                * (T::ONE + (x * T::from_f64(std::f64::consts::FRAC_1_SQRT_2)).erf());
            let pdf = (T::from_f64(-0.5) * x * x).exp()
                * T::from_f64(1.0 / (2.0 * std::f64::consts::PI).sqrt());
            cdf + x * pdf
        })
    }
    /// Softplus `ln(1 + e^{βx})/β`, linear above `threshold` (PyTorch's rule).
    pub fn softplus(&self, beta: T, threshold: T) -> Var<T> {
        self.unary_reading(
            "softplus",
            self.value().softplus(beta, threshold),
            Reads::X,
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
        self.unary_reading(
            "clamp",
            self.value().clamp(lo, hi),
            Reads::X,
            move |x, _| {
                let below = lo.is_some_and(|l| x <= l);
                let above = hi.is_some_and(|h| x >= h);
                if below || above {
                    T::ZERO
                } else {
                    T::ONE
                }
            },
        )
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
    fn saves_input(&self, _: usize) -> bool {
        false
    }
    fn saves_output(&self) -> bool {
        false
    }
    fn backward(&self, ctx: &BackwardCtx<T>, g: &Tensor<T>) -> Result<Vec<Option<Tensor<T>>>> {
        let zero = Tensor::zeros(&[]);
        let ga = opt(ctx.needs(0), || {
            fathom_tensor::where_(&self.mask, g, &zero)?.sum_to(ctx.input_shape(0))
        })?;
        let gb = opt(ctx.needs(1), || {
            fathom_tensor::where_(&self.mask, &zero, g)?.sum_to(ctx.input_shape(1))
        })?;
        Ok(vec![ga, gb])
    }
}
