//! Spectral normalisation of a convolution (`torch.nn.utils.spectral_norm`, as pix2pix/CycleGAN
//! variants use): the weight is divided by its largest singular value, estimated by one step of
//! power iteration per training-mode forward. State names as PyTorch: `weight_orig`, `weight_u`,
//! `weight_v`.

use std::sync::Mutex;

use fathom_autograd::{no_grad, Var};
use fathom_tensor::ops::matmul::matmul_t;
use fathom_tensor::{Float, Result, Rng, Tensor};

use super::Conv2d;
use crate::module::{Entry, Forward, Module, Training};
use crate::param::Buffer;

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

/// A `Conv2d` whose weight is spectrally normalised.
pub struct SpectralNormConv2d<T: Float = f32> {
    /// The wrapped convolution; its `weight` is PyTorch's `weight_orig`.
    pub conv: Conv2d<T>,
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

impl<T: Float> SpectralNormConv2d<T> {
    /// Wraps `conv`; u and v start as normalised Gaussian vectors, as in PyTorch.
    pub fn new(conv: Conv2d<T>, rng: &mut Rng) -> Self {
        let s = conv.weight.shape();
        let (h, w) = (s[0], s[1..].iter().product::<usize>());
        let u = normalize(&Tensor::randn(&[h], 0.0, 1.0, rng), 1e-12);
        let v = normalize(&Tensor::randn(&[w], 0.0, 1.0, rng), 1e-12);
        SpectralNormConv2d {
            conv,
            u: Buffer::new(u),
            v: Buffer::new(v),
            power_iterations: 1,
            eps: 1e-12,
            training: Training::default(),
            lock: Mutex::new(()),
        }
    }

    /// The normalised weight `W / σ(W)` as a graph value (σ's gradient flows to W, as PyTorch).
    pub fn weight(&self) -> Result<Var<T>> {
        let _guard = self.lock.lock().unwrap();
        let w = self.conv.weight.var();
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
        f(&format!("{prefix}weight_u"), Entry::Buffer(&self.u));
        f(&format!("{prefix}weight_v"), Entry::Buffer(&self.v));
    }
    fn set_own_training(&self, on: bool) {
        self.training.set(on);
    }
    fn training(&self) -> Option<bool> {
        Some(self.training.get())
    }
}

impl<T: Float> Forward<T> for SpectralNormConv2d<T> {
    fn forward(&self, x: &Var<T>) -> Result<Var<T>> {
        let b = self.conv.bias.as_ref().map(|b| b.var());
        x.conv2d(&self.weight()?, b.as_ref(), &self.conv.options)
    }
}
