//! Spectral normalisation of a convolution (`torch.nn.utils.spectral_norm`, as pix2pix/CycleGAN
//! variants use): the weight is divided by its largest singular value, estimated by one step of
//! power iteration per training-mode forward. State names as PyTorch: `weight_orig`, `weight_u`,
//! `weight_v`. [`SpectralNorm`] is the estimator; [`SpectralNormConv2d`] and
//! [`SpectralNormConv1d`] (1×1, fastai's self-attention) wrap it around a weight.

use std::sync::Mutex;

use fathom_autograd::{no_grad, Var};
use fathom_tensor::ops::matmul::matmul_t;
use fathom_tensor::{Float, Result, Rng, Tensor};

use super::Conv2d;
use crate::module::{Entry, Forward, Module, Training};
use crate::param::{Buffer, Param};

/// `v / max(‖v‖, eps)` (PyTorch's `F.normalize`).
fn normalize<T: Float>(v: &Tensor<T>, eps: f64) -> Tensor<T> {
    let n = v
        .data()
        .iter()
        .map(|x| x.to_f64() * x.to_f64())
        .sum::<f64>()
        .sqrt()
        .max(eps);
    v.mul_scalar(T::from_f64(1.0 / n))
}

/// The power-iteration state of one spectrally normalised weight (PyTorch's `SpectralNorm`
/// hook): `u` (`[rows]`) and `v` (`[cols]`) of the weight viewed as `rows × cols` (its first
/// dimension against the rest).
pub struct SpectralNorm<T: Float = f32> {
    /// Left singular vector estimate, `[C_out]`.
    pub u: Buffer<T>,
    /// Right singular vector estimate, `[C_in/groups·kh·kw]`.
    pub v: Buffer<T>,
    /// Power iterations per training forward (PyTorch default 1).
    pub power_iterations: usize,
    /// Normalisation epsilon (1e-12).
    pub eps: f64,
    /// Training (update u, v) or evaluation (use them as they are).
    pub training: Training,
    lock: Mutex<()>,
}

impl<T: Float> SpectralNorm<T> {
    /// The state for a weight of `shape`; u and v start as normalised Gaussian vectors, as in
    /// PyTorch.
    pub fn new(shape: &[usize], rng: &mut Rng) -> Self {
        let (h, w) = (shape[0], shape[1..].iter().product::<usize>());
        let u = normalize(&Tensor::randn(&[h], 0.0, 1.0, rng), 1e-12);
        let v = normalize(&Tensor::randn(&[w], 0.0, 1.0, rng), 1e-12);
        SpectralNorm {
            u: Buffer::new(u),
            v: Buffer::new(v),
            power_iterations: 1,
            eps: 1e-12,
            training: Training::default(),
            lock: Mutex::new(()),
        }
    }

    /// `w / σ(w)` as a graph value (σ's gradient flows to `w`, as PyTorch's). In training mode
    /// `power_iterations` steps update u and v first, without a graph; in evaluation mode the
    /// stored u and v are used as they are.
    pub fn normalise(&self, w: &Var<T>) -> Result<Var<T>> {
        let _guard = self.lock.lock().unwrap();
        let s = w.shape().to_vec();
        let (h, cols) = (s[0], s[1..].iter().product::<usize>());
        let wm = w.reshape(&[h, cols])?;
        if self.training.get() {
            no_grad(|| -> Result<()> {
                let (mut u, mut v) = (self.u.value(), self.v.value());
                let m = wm.value();
                for _ in 0..self.power_iterations {
                    v = normalize(
                        &matmul_t(m, true, &u.reshape(&[h, 1])?, false)?.reshape(&[cols])?,
                        self.eps,
                    );
                    u = normalize(
                        &matmul_t(m, false, &v.reshape(&[cols, 1])?, false)?.reshape(&[h])?,
                        self.eps,
                    );
                }
                self.u.set(u)?;
                self.v.set(v)
            })?;
        }
        let (u, v) = (
            Var::constant(self.u.value().reshape(&[1, h])?),
            Var::constant(self.v.value().reshape(&[cols, 1])?),
        );
        let sigma = u.matmul(&wm.matmul(&v)?)?.reshape(&[])?;
        w.div(&sigma)
    }

    /// Visits `{prefix}weight_u` and `{prefix}weight_v`.
    fn visit_buffers(&self, prefix: &str, f: &mut dyn FnMut(&str, Entry<'_, T>)) {
        f(&format!("{prefix}weight_u"), Entry::Buffer(&self.u));
        f(&format!("{prefix}weight_v"), Entry::Buffer(&self.v));
    }
}

/// A `Conv2d` whose weight is spectrally normalised.
pub struct SpectralNormConv2d<T: Float = f32> {
    /// The wrapped convolution; its `weight` is PyTorch's `weight_orig`.
    pub conv: Conv2d<T>,
    /// The power-iteration state.
    pub norm: SpectralNorm<T>,
}

impl<T: Float> SpectralNormConv2d<T> {
    /// Wraps `conv`; u and v start as normalised Gaussian vectors, as in PyTorch.
    pub fn new(conv: Conv2d<T>, rng: &mut Rng) -> Self {
        let norm = SpectralNorm::new(&conv.weight.shape(), rng);
        SpectralNormConv2d { conv, norm }
    }

    /// The normalised weight `W / σ(W)` as a graph value (σ's gradient flows to W, as PyTorch).
    pub fn weight(&self) -> Result<Var<T>> {
        self.norm.normalise(&self.conv.weight.var())
    }
}

impl<T: Float> Module<T> for SpectralNormConv2d<T> {
    fn visit_own(&self, prefix: &str, f: &mut dyn FnMut(&str, Entry<'_, T>)) {
        if let Some(b) = &self.conv.bias {
            f(&format!("{prefix}bias"), Entry::Param(b));
        }
        f(
            &format!("{prefix}weight_orig"),
            Entry::Param(&self.conv.weight),
        );
        self.norm.visit_buffers(prefix, f);
    }
    fn set_own_training(&self, on: bool) {
        self.norm.training.set(on);
    }
    fn training(&self) -> Option<bool> {
        Some(self.norm.training.get())
    }
}

impl<T: Float> Forward<T> for SpectralNormConv2d<T> {
    fn forward(&self, x: &Var<T>) -> Result<Var<T>> {
        let b = self.conv.bias.as_ref().map(|b| b.var());
        x.conv2d(&self.weight()?, b.as_ref(), &self.conv.options)
    }
}

/// A spectrally normalised `nn.Conv1d(c_in, c_out, 1, bias=False)` (fastai's self-attention
/// projections): weight `[C_out, C_in, 1]` (`weight_orig`), applied to `N × C_in × L` as one
/// matrix product per sample.
pub struct SpectralNormConv1d<T: Float = f32> {
    /// `[C_out, C_in, 1]`, PyTorch's `weight_orig`.
    pub weight: Param<T>,
    /// The power-iteration state.
    pub norm: SpectralNorm<T>,
}

impl<T: Float> SpectralNormConv1d<T> {
    /// `spectral_norm(nn.Conv1d(c_in, c_out, 1, bias=False))` with PyTorch's default weight
    /// initialisation.
    pub fn new(c_in: usize, c_out: usize, rng: &mut Rng) -> Self {
        let shape = [c_out, c_in, 1];
        SpectralNormConv1d {
            weight: Param::new(crate::init::torch_default_weight(&shape, rng)),
            norm: SpectralNorm::new(&shape, rng),
        }
    }
}

impl<T: Float> Module<T> for SpectralNormConv1d<T> {
    fn visit_own(&self, prefix: &str, f: &mut dyn FnMut(&str, Entry<'_, T>)) {
        f(&format!("{prefix}weight_orig"), Entry::Param(&self.weight));
        self.norm.visit_buffers(prefix, f);
    }
    fn set_own_training(&self, on: bool) {
        self.norm.training.set(on);
    }
    fn training(&self) -> Option<bool> {
        Some(self.norm.training.get())
    }
}

impl<T: Float> Forward<T> for SpectralNormConv1d<T> {
    /// `N × C_in × L` → `N × C_out × L`.
    fn forward(&self, x: &Var<T>) -> Result<Var<T>> {
        let s = self.weight.shape();
        if x.shape().len() != 3 || x.shape()[1] != s[1] {
            return Err(fathom_tensor::Error::invalid(
                "SpectralNormConv1d",
                format!("input must be N×{}×L, got {:?}", s[1], x.shape()),
            ));
        }
        let w = self
            .norm
            .normalise(&self.weight.var())?
            .reshape(&[s[0], s[1]])?;
        w.matmul(x)
    }
}
