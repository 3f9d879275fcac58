//! The [`Tensor`] type: contiguous row-major storage shared behind an `Arc`, plus a shape.
//!
//! Storage is always contiguous and row-major, so every kernel sees a plain slice. `reshape` and
//! `clone` are free (they share the storage); ops that move data (`permute`, `narrow`, …) write a new
//! contiguous buffer. Writing through [`Tensor::data_mut`] copies the buffer first if it is shared.

use std::fmt;
use std::sync::Arc;

use crate::{ensure, Error, Float, Result, Rng};

/// An n-dimensional array of `T` (`f32` by default), contiguous and row-major.
#[derive(Clone)]
pub struct Tensor<T: Float = f32> {
    data: Arc<Vec<T>>,
    shape: Vec<usize>,
}

/// Number of elements of a shape (1 for a scalar's empty shape).
pub fn numel(shape: &[usize]) -> usize {
    shape.iter().product()
}

/// Row-major strides of a shape, in elements.
pub fn strides(shape: &[usize]) -> Vec<usize> {
    let mut s = vec![1; shape.len()];
    for i in (0..shape.len().saturating_sub(1)).rev() {
        s[i] = s[i + 1] * shape[i + 1];
    }
    s
}

impl<T: Float> Tensor<T> {
    /// Wraps `data` with `shape`; fails if the element count does not match.
    pub fn from_vec(data: Vec<T>, shape: &[usize]) -> Result<Self> {
        ensure!(
            data.len() == numel(shape),
            "from_vec",
            "{} elements cannot have shape {shape:?} ({} elements)",
            data.len(),
            numel(shape)
        );
        Ok(Tensor {
            data: Arc::new(data),
            shape: shape.to_vec(),
        })
    }

    /// Builds from a slice (copied).
    pub fn from_slice(data: &[T], shape: &[usize]) -> Result<Self> {
        Self::from_vec(data.to_vec(), shape)
    }

    /// A 0-dimensional tensor holding `v`.
    pub fn scalar(v: T) -> Self {
        Tensor {
            data: Arc::new(vec![v]),
            shape: vec![],
        }
    }

    /// A tensor of `shape` filled with `v`.
    pub fn full(shape: &[usize], v: T) -> Self {
        Tensor {
            data: Arc::new(vec![v; numel(shape)]),
            shape: shape.to_vec(),
        }
    }

    /// Zeros of `shape`.
    pub fn zeros(shape: &[usize]) -> Self {
        Self::full(shape, T::ZERO)
    }

    /// Ones of `shape`.
    pub fn ones(shape: &[usize]) -> Self {
        Self::full(shape, T::ONE)
    }

    /// Zeros of the same shape as `self`.
    pub fn zeros_like(&self) -> Self {
        Self::zeros(&self.shape)
    }

    /// `[start, start+step, …]` up to but excluding `end` (1-D), as `torch.arange`.
    pub fn arange(start: f64, end: f64, step: f64) -> Result<Self> {
        ensure!(
            step != 0.0 && step.is_finite(),
            "arange",
            "step must be finite and non-zero, got {step}"
        );
        let n = ((end - start) / step).ceil();
        let n = if n > 0.0 { n as usize } else { 0 };
        let data = (0..n)
            .map(|i| T::from_f64(start + i as f64 * step))
            .collect::<Vec<_>>();
        Ok(Tensor {
            shape: vec![data.len()],
            data: Arc::new(data),
        })
    }

    /// Uniform samples in `[lo, hi)` from `rng`.
    pub fn rand_uniform(shape: &[usize], lo: f64, hi: f64, rng: &mut Rng) -> Self {
        Tensor {
            data: Arc::new(rng.uniform_vec(numel(shape), lo, hi)),
            shape: shape.to_vec(),
        }
    }

    /// Normal samples with `mean` and `std` from `rng`.
    pub fn randn(shape: &[usize], mean: f64, std: f64, rng: &mut Rng) -> Self {
        Tensor {
            data: Arc::new(rng.normal_vec(numel(shape), mean, std)),
            shape: shape.to_vec(),
        }
    }

    /// The shape.
    pub fn shape(&self) -> &[usize] {
        &self.shape
    }

    /// Number of dimensions.
    pub fn ndim(&self) -> usize {
        self.shape.len()
    }

    /// Number of elements.
    pub fn numel(&self) -> usize {
        self.data.len()
    }

    /// Size of dimension `d` (negative counts from the end).
    pub fn dim(&self, d: isize) -> Result<usize> {
        Ok(self.shape[self.axis("dim", d)?])
    }

    /// Resolves a possibly negative axis against this tensor's rank.
    pub fn axis(&self, op: &'static str, d: isize) -> Result<usize> {
        let n = self.ndim() as isize;
        let a = if d < 0 { d + n } else { d };
        ensure!(
            (0..n.max(1)).contains(&a) && (a < n || n == 0),
            op,
            "axis {d} is out of range for shape {:?}",
            self.shape
        );
        Ok(a as usize)
    }

    /// The elements, row-major.
    pub fn data(&self) -> &[T] {
        &self.data
    }

    /// Mutable access to the elements (copies the storage first if another tensor shares it).
    pub fn data_mut(&mut self) -> &mut [T] {
        Arc::make_mut(&mut self.data).as_mut_slice()
    }

    /// Mutable access to the elements when no other tensor shares the storage, `None` otherwise.
    pub fn data_mut_unshared(&mut self) -> Option<&mut [T]> {
        Arc::get_mut(&mut self.data).map(|v| v.as_mut_slice())
    }

    /// The elements as a new `Vec`.
    pub fn to_vec(&self) -> Vec<T> {
        self.data.to_vec()
    }

    /// Consumes the tensor, returning its elements (no copy when unshared).
    pub fn into_vec(self) -> Vec<T> {
        Arc::try_unwrap(self.data).unwrap_or_else(|a| (*a).clone())
    }

    /// The single element of a one-element tensor.
    pub fn item(&self) -> Result<T> {
        ensure!(
            self.numel() == 1,
            "item",
            "tensor of shape {:?} has {} elements, not 1",
            self.shape,
            self.numel()
        );
        Ok(self.data[0])
    }

    /// The element at a multi-index.
    pub fn get(&self, index: &[usize]) -> Result<T> {
        ensure!(
            index.len() == self.ndim(),
            "get",
            "index {index:?} has the wrong rank for shape {:?}",
            self.shape
        );
        let st = strides(&self.shape);
        let mut off = 0;
        for (d, (&i, &n)) in index.iter().zip(&self.shape).enumerate() {
            ensure!(
                i < n,
                "get",
                "index {i} out of range for dim {d} of shape {:?}",
                self.shape
            );
            off += i * st[d];
        }
        Ok(self.data[off])
    }

    /// True when both tensors share one storage buffer.
    pub fn shares_storage(&self, other: &Self) -> bool {
        Arc::ptr_eq(&self.data, &other.data)
    }

    /// Same elements, new shape (free: the storage is shared). One dimension may be `usize::MAX`
    /// to be inferred, like `-1` in PyTorch.
    pub fn reshape(&self, shape: &[usize]) -> Result<Self> {
        let mut shape = shape.to_vec();
        let infer: Vec<usize> = (0..shape.len())
            .filter(|&i| shape[i] == usize::MAX)
            .collect();
        ensure!(
            infer.len() <= 1,
            "reshape",
            "at most one inferred dimension, got shape {shape:?}"
        );
        if let Some(&i) = infer.first() {
            let rest: usize = shape
                .iter()
                .enumerate()
                .filter(|&(j, _)| j != i)
                .map(|(_, &d)| d)
                .product();
            ensure!(
                rest > 0 && self.numel() % rest == 0,
                "reshape",
                "cannot infer a dimension to reshape {:?} into {shape:?}",
                self.shape
            );
            shape[i] = self.numel() / rest;
        }
        ensure!(
            numel(&shape) == self.numel(),
            "reshape",
            "cannot reshape {:?} ({} elements) into {shape:?} ({} elements)",
            self.shape,
            self.numel(),
            numel(&shape)
        );
        Ok(Tensor {
            data: self.data.clone(),
            shape,
        })
    }

    /// Flattens to 1-D (free).
    pub fn flatten(&self) -> Self {
        Tensor {
            data: self.data.clone(),
            shape: vec![self.numel()],
        }
    }

    /// Inserts a dimension of size 1 at `d` (free).
    pub fn unsqueeze(&self, d: usize) -> Result<Self> {
        ensure!(
            d <= self.ndim(),
            "unsqueeze",
            "position {d} out of range for shape {:?}",
            self.shape
        );
        let mut s = self.shape.clone();
        s.insert(d, 1);
        self.reshape(&s)
    }

    /// Removes dimension `d`, which must have size 1 (free).
    pub fn squeeze(&self, d: usize) -> Result<Self> {
        ensure!(
            d < self.ndim() && self.shape[d] == 1,
            "squeeze",
            "dimension {d} of shape {:?} is not of size 1",
            self.shape
        );
        let mut s = self.shape.clone();
        s.remove(d);
        self.reshape(&s)
    }

    /// Applies `f` to every element, producing a new tensor (parallel for large tensors).
    pub fn map(&self, f: impl Fn(T) -> T + Sync + Send) -> Self {
        Tensor {
            data: Arc::new(crate::ops::par_map(&self.data, f)),
            shape: self.shape.clone(),
        }
    }

    /// Converts the element type (`f32` ↔ `f64`).
    pub fn cast<U: Float>(&self) -> Tensor<U> {
        let data = self.data.iter().map(|&v| U::from_f64(v.to_f64())).collect();
        Tensor {
            data: Arc::new(data),
            shape: self.shape.clone(),
        }
    }

    /// Builds from a `Vec` whose length was already checked against `shape` (crate-internal).
    pub(crate) fn from_parts(data: Vec<T>, shape: Vec<usize>) -> Self {
        debug_assert_eq!(data.len(), numel(&shape));
        Tensor {
            data: Arc::new(data),
            shape,
        }
    }

    /// True when shapes are equal and every element differs by at most `atol + rtol·|other|`.
    pub fn all_close(&self, other: &Self, rtol: f64, atol: f64) -> bool {
        self.shape == other.shape
            && self.data.iter().zip(other.data.iter()).all(|(&a, &b)| {
                let (a, b) = (a.to_f64(), b.to_f64());
                (a - b).abs() <= atol + rtol * b.abs() || (a.is_nan() && b.is_nan())
            })
    }

    /// Fails with a shape error unless `self` has exactly `shape`.
    pub fn expect_shape(&self, op: &'static str, name: &str, shape: &[usize]) -> Result<()> {
        if self.shape != shape {
            return Err(Error::invalid(
                op,
                format!("{name} has shape {:?}, expected {shape:?}", self.shape),
            ));
        }
        Ok(())
    }
}

impl<T: Float> fmt::Debug for Tensor<T> {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let shown: Vec<T> = self.data.iter().take(8).copied().collect();
        write!(
            f,
            "Tensor<{}>{:?} {:?}{}",
            T::NAME,
            self.shape,
            shown,
            if self.numel() > 8 { " …" } else { "" }
        )
    }
}

impl<T: Float> PartialEq for Tensor<T> {
    fn eq(&self, other: &Self) -> bool {
        self.shape == other.shape && self.data == other.data
    }
}
