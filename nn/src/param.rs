//! Parameters (trainable tensors), buffers (running statistics) and counters (`num_batches_tracked`).
//!
//! All three are cheap shared handles: a module and an optimizer hold the same `Param`, and
//! updating it through one is seen by the other.

use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{Arc, Mutex};

use fathom_autograd::{Grads, Var};
use fathom_tensor::{Error, Float, Result, Rng, Tensor};

/// A trainable tensor. `var()` gives the graph leaf for a forward pass; after `backward`,
/// `grad(&grads)` finds its gradient; an optimizer writes the new value with `set`.
#[derive(Clone)]
pub struct Param<T: Float = f32> {
    var: Arc<Mutex<Var<T>>>,
    trainable: Arc<AtomicBool>,
}

impl<T: Float> Param<T> {
    /// A trainable parameter holding `value`.
    pub fn new(value: Tensor<T>) -> Self {
        Param {
            var: Arc::new(Mutex::new(Var::param(value))),
            trainable: Arc::new(AtomicBool::new(true)),
        }
    }

    /// The leaf to use in a forward pass: a parameter, or a constant while frozen.
    pub fn var(&self) -> Var<T> {
        let v = self.var.lock().unwrap().clone();
        if self.trainable() {
            v
        } else {
            Var::constant(v.value().clone())
        }
    }

    /// The current value.
    pub fn value(&self) -> Tensor<T> {
        self.var.lock().unwrap().value().clone()
    }

    /// Shape of the value.
    pub fn shape(&self) -> Vec<usize> {
        self.var.lock().unwrap().shape().to_vec()
    }

    /// Replaces the value; the shape must not change.
    pub fn set(&self, value: Tensor<T>) -> Result<()> {
        let mut v = self.var.lock().unwrap();
        if v.shape() != value.shape() {
            return Err(Error::mismatch(
                "Param::set",
                v.shape(),
                value.shape(),
                "a parameter keeps its shape",
            ));
        }
        *v = Var::param(value);
        Ok(())
    }

    /// The gradient this parameter received in `grads` (None if frozen or not reached).
    pub fn grad<'a>(&self, grads: &'a Grads<T>) -> Option<&'a Tensor<T>> {
        grads.get(&self.var.lock().unwrap())
    }

    /// True unless frozen.
    pub fn trainable(&self) -> bool {
        self.trainable.load(Ordering::Relaxed)
    }

    /// Freezes (`false`) or unfreezes (`true`) the parameter.
    pub fn set_trainable(&self, on: bool) {
        self.trainable.store(on, Ordering::Relaxed);
    }

    /// Number of elements.
    pub fn numel(&self) -> usize {
        self.var.lock().unwrap().value().numel()
    }
}

/// A non-trainable tensor saved with the module (e.g. BatchNorm's running statistics).
#[derive(Clone)]
pub struct Buffer<T: Float = f32> {
    value: Arc<Mutex<Tensor<T>>>,
}

impl<T: Float> Buffer<T> {
    /// A buffer holding `value`.
    pub fn new(value: Tensor<T>) -> Self {
        Buffer {
            value: Arc::new(Mutex::new(value)),
        }
    }
    /// The current value.
    pub fn value(&self) -> Tensor<T> {
        self.value.lock().unwrap().clone()
    }
    /// Replaces the value; the shape must not change.
    pub fn set(&self, value: Tensor<T>) -> Result<()> {
        let mut v = self.value.lock().unwrap();
        if v.shape() != value.shape() {
            return Err(Error::mismatch(
                "Buffer::set",
                v.shape(),
                value.shape(),
                "a buffer keeps its shape",
            ));
        }
        *v = value;
        Ok(())
    }
}

/// An integer counter saved with the module (PyTorch's `num_batches_tracked`, an int64 scalar).
#[derive(Clone, Default)]
pub struct Counter {
    value: Arc<AtomicU64>,
}

impl Counter {
    /// The current count.
    pub fn get(&self) -> u64 {
        self.value.load(Ordering::Relaxed)
    }
    /// Sets the count.
    pub fn set(&self, v: u64) {
        self.value.store(v, Ordering::Relaxed);
    }
    /// Adds one.
    pub fn incr(&self) {
        self.value.fetch_add(1, Ordering::Relaxed);
    }
}

/// A module's random generator, shared and lockable, saved in training checkpoints.
#[derive(Clone)]
pub struct RngState {
    rng: Arc<Mutex<Rng>>,
}

impl RngState {
    /// A generator seeded with `seed`.
    pub fn new(seed: u64) -> Self {
        RngState {
            rng: Arc::new(Mutex::new(Rng::seed(seed))),
        }
    }
    /// Runs `f` with the generator.
    pub fn with<R>(&self, f: impl FnOnce(&mut Rng) -> R) -> R {
        f(&mut self.rng.lock().unwrap())
    }
    /// The generator's state bytes.
    pub fn state(&self) -> [u8; 48] {
        self.rng.lock().unwrap().state()
    }
    /// Restores state bytes.
    pub fn restore(&self, s: &[u8; 48]) {
        *self.rng.lock().unwrap() = Rng::from_state(s);
    }
}
