//! `InstanceNorm2d`, `LayerNorm` and `GroupNorm`, composed from differentiable ops (their
//! gradients follow from autograd). Variances are biased, as PyTorch normalises.

use fathom_autograd::Var;
use fathom_tensor::{ensure, Float, Result, Tensor};

use crate::module::{Entry, Forward, Module};
use crate::param::Param;

/// `(x − mean) / √(var + eps)` over `axes` (biased variance).
fn normalize<T: Float>(x: &Var<T>, axes: &[usize], eps: f64) -> Result<Var<T>> {
    let mean = x.mean(axes, true)?;
    let d = x.sub(&mean)?;
    let var = d.square().mean(axes, true)?;
    d.mul(&var.add_scalar(T::from_f64(eps)).rsqrt())
}

/// Shape `[1, C, 1, …]` for per-channel affine parameters of an `ndim`-D input.
fn channel_shape(ndim: usize, c: usize) -> Vec<usize> {
    let mut s = vec![1; ndim];
    s[1] = c;
    s
}

/// `nn.InstanceNorm2d(c, affine)`: normalises each (sample, channel) plane with its own
/// statistics (no running statistics: PyTorch's default `track_running_stats=False`).
pub struct InstanceNorm2d<T: Float = f32> {
    /// `(weight, bias)` of shape `[C]` when affine.
    pub affine: Option<(Param<T>, Param<T>)>,
    /// Added to the variance (1e-5).
    pub eps: f64,
}

impl<T: Float> InstanceNorm2d<T> {
    /// `nn.InstanceNorm2d(c, affine=affine)`; affine parameters start at 1 and 0.
    pub fn new(c: usize, affine: bool) -> Self {
        InstanceNorm2d {
            affine: affine.then(|| {
                (
                    Param::new(Tensor::ones(&[c])),
                    Param::new(Tensor::zeros(&[c])),
                )
            }),
            eps: 1e-5,
        }
    }
}

impl<T: Float> Module<T> for InstanceNorm2d<T> {
    fn visit_own(&self, prefix: &str, f: &mut dyn FnMut(&str, Entry<'_, T>)) {
        if let Some((w, b)) = &self.affine {
            f(&format!("{prefix}weight"), Entry::Param(w));
            f(&format!("{prefix}bias"), Entry::Param(b));
        }
    }
}

impl<T: Float> Forward<T> for InstanceNorm2d<T> {
    fn forward(&self, x: &Var<T>) -> Result<Var<T>> {
        ensure!(
            x.shape().len() == 4,
            "InstanceNorm2d",
            "input must be N×C×H×W, got {:?}",
            x.shape()
        );
        let y = normalize(x, &[2, 3], self.eps)?;
        match &self.affine {
            None => Ok(y),
            Some((w, b)) => {
                let s = channel_shape(4, x.shape()[1]);
                y.mul(&w.var().reshape(&s)?)?.add(&b.var().reshape(&s)?)
            }
        }
    }
}

/// `nn.LayerNorm(normalized_shape)`: normalises over the trailing dimensions, with elementwise
/// affine parameters of that shape.
pub struct LayerNorm<T: Float = f32> {
    /// γ, of the normalised shape (ones).
    pub weight: Param<T>,
    /// β, of the normalised shape (zeros).
    pub bias: Param<T>,
    /// Added to the variance (1e-5).
    pub eps: f64,
}

impl<T: Float> LayerNorm<T> {
    /// `nn.LayerNorm(shape)`.
    pub fn new(shape: &[usize]) -> Self {
        LayerNorm {
            weight: Param::new(Tensor::ones(shape)),
            bias: Param::new(Tensor::zeros(shape)),
            eps: 1e-5,
        }
    }
}

impl<T: Float> Module<T> for LayerNorm<T> {
    fn visit_own(&self, prefix: &str, f: &mut dyn FnMut(&str, Entry<'_, T>)) {
        f(&format!("{prefix}weight"), Entry::Param(&self.weight));
        f(&format!("{prefix}bias"), Entry::Param(&self.bias));
    }
}

impl<T: Float> Forward<T> for LayerNorm<T> {
    fn forward(&self, x: &Var<T>) -> Result<Var<T>> {
        let ns = self.weight.shape();
        let nd = x.shape().len();
        ensure!(
            nd >= ns.len() && x.shape()[nd - ns.len()..] == ns[..],
            "LayerNorm",
            "input {:?} does not end with the normalised shape {ns:?}",
            x.shape()
        );
        let axes: Vec<usize> = (nd - ns.len()..nd).collect();
        normalize(x, &axes, self.eps)?
            .mul(&self.weight.var())?
            .add(&self.bias.var())
    }
}

/// `nn.GroupNorm(groups, c)`: normalises each group of `c / groups` channels of each sample.
pub struct GroupNorm<T: Float = f32> {
    /// Number of groups.
    pub groups: usize,
    /// γ, `[C]` (ones).
    pub weight: Param<T>,
    /// β, `[C]` (zeros).
    pub bias: Param<T>,
    /// Added to the variance (1e-5).
    pub eps: f64,
}

impl<T: Float> GroupNorm<T> {
    /// `nn.GroupNorm(groups, c)`.
    pub fn new(groups: usize, c: usize) -> Self {
        GroupNorm {
            groups,
            weight: Param::new(Tensor::ones(&[c])),
            bias: Param::new(Tensor::zeros(&[c])),
            eps: 1e-5,
        }
    }
}

impl<T: Float> Module<T> for GroupNorm<T> {
    fn visit_own(&self, prefix: &str, f: &mut dyn FnMut(&str, Entry<'_, T>)) {
        f(&format!("{prefix}weight"), Entry::Param(&self.weight));
        f(&format!("{prefix}bias"), Entry::Param(&self.bias));
    }
}

impl<T: Float> Forward<T> for GroupNorm<T> {
    fn forward(&self, x: &Var<T>) -> Result<Var<T>> {
        let s = x.shape().to_vec();
        ensure!(
            s.len() >= 2 && s[1] % self.groups == 0,
            "GroupNorm",
            "channels of {s:?} are not divisible by {} groups",
            self.groups
        );
        let g = x.reshape(&[s[0], self.groups, usize::MAX])?;
        let y = normalize(&g, &[2], self.eps)?.reshape(&s)?;
        let cs = channel_shape(s.len(), s[1]);
        y.mul(&self.weight.var().reshape(&cs)?)?
            .add(&self.bias.var().reshape(&cs)?)
    }
}
