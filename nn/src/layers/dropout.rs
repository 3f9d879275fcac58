//! `Dropout` and `Dropout2d`: in training, zero elements (or whole channels) with probability `p`
//! and scale the rest by `1/(1 − p)`; the identity in evaluation mode. Masks come from the layer's
//! own seeded generator, so runs are reproducible.

use fathom_autograd::Var;
use fathom_tensor::{ensure, Float, Result, Tensor};

use crate::module::{Entry, Forward, Module, Training};
use crate::param::RngState;

/// Dropout of single elements (`channels = false`) or of whole channels (`Dropout2d`).
pub struct Dropout {
    /// Drop probability.
    pub p: f64,
    /// Drop whole N×C planes (`nn.Dropout2d`) instead of elements.
    pub channels: bool,
    /// Training or evaluation.
    pub training: Training,
    /// The mask generator (saved in training checkpoints under `<name>rng`).
    pub rng: RngState,
}

impl Dropout {
    /// `nn.Dropout(p)` with its own generator seeded by `seed`.
    pub fn new(p: f64, seed: u64) -> Self {
        Dropout {
            p,
            channels: false,
            training: Training::default(),
            rng: RngState::new(seed),
        }
    }
    /// `nn.Dropout2d(p)`.
    pub fn new_2d(p: f64, seed: u64) -> Self {
        Dropout {
            channels: true,
            ..Self::new(p, seed)
        }
    }
}

impl<T: Float> Module<T> for Dropout {
    fn visit_own(&self, prefix: &str, f: &mut dyn FnMut(&str, Entry<'_, T>)) {
        f(&format!("{prefix}rng"), Entry::Rng(&self.rng));
    }
    fn set_own_training(&self, on: bool) {
        self.training.set(on);
    }
    fn training(&self) -> Option<bool> {
        Some(self.training.get())
    }
}

impl<T: Float> Forward<T> for Dropout {
    fn forward(&self, x: &Var<T>) -> Result<Var<T>> {
        ensure!(
            (0.0..=1.0).contains(&self.p),
            "Dropout",
            "p must be in [0, 1], got {}",
            self.p
        );
        if !self.training.get() || self.p == 0.0 {
            return Ok(x.clone());
        }
        let s = x.shape();
        let mask_shape: Vec<usize> = if self.channels {
            ensure!(s.len() >= 2, "Dropout2d", "input must be N×C×…, got {s:?}");
            s.iter()
                .enumerate()
                .map(|(d, &n)| if d < 2 { n } else { 1 })
                .collect()
        } else {
            s.to_vec()
        };
        let n: usize = mask_shape.iter().product();
        let keep = if self.p >= 1.0 {
            0.0
        } else {
            1.0 / (1.0 - self.p)
        };
        let mask: Vec<T> = self.rng.with(|rng| {
            (0..n)
                .map(|_| T::from_f64(if rng.next_f64() < self.p { 0.0 } else { keep }))
                .collect()
        });
        x.mul(&Var::constant(Tensor::from_vec(mask, &mask_shape)?))
    }
}
