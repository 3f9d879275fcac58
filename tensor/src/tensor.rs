//! The [`Tensor`] type: contiguous row-major storage shared behind an `Arc`, plus a shape.
//!
//! Storage is contiguous and row-major, so every kernel sees a plain slice. `reshape` and
//! `clone` are free (they share the storage); ops that move data (`permute`, `narrow`, …) write a new
//! contiguous buffer. Writing through [`Tensor::data_mut`] copies the buffer first if it is shared.
//!
//! **Channels-last storage.** A 4-D tensor may instead hold its elements in NHWC order (PyTorch's
//! `channels_last` memory format; the shape stays `N × C × H × W`): the inference kernels that
//! vectorise across channels (depthwise convolution, see `kernels::channels_last`) produce it and
//! read it without transposing. Every other op reads [`Tensor::data`], which is always row-major
//! NCHW: for a channels-last tensor it is transposed once, on first use, and kept beside the
//! NHWC data, so code that does not know the format sees the same values as ever. `reshape`,
//! `flatten`, `unsqueeze` and `squeeze` of such a tensor share that row-major copy (so they cost
//! its transpose once) and are row-major.

use std::fmt;
use std::sync::{Arc, OnceLock};

use crate::{ensure, Error, Float, Result, Rng};

/// An n-dimensional array of `T` (`f32` by default), contiguous and row-major (a 4-D one may be
/// stored channels-last; its [`Tensor::data`] is still row-major NCHW).
#[derive(Clone)]
pub struct Tensor<T: Float = f32> {
    data: Storage<T>,
    shape: Vec<usize>,
}

/// Where a tensor's elements live: row-major, or NHWC with its row-major copy made on demand.
#[derive(Clone)]
enum Storage<T> {
    RowMajor(Arc<Vec<T>>),
    ChannelsLast(Arc<ChannelsLast<T>>),
}

/// NHWC elements of an `N × C × H × W` tensor and, once asked for, their NCHW transpose.
struct ChannelsLast<T> {
    nhwc: Vec<T>,
    nchw: OnceLock<Arc<Vec<T>>>,
}

impl<T> From<Vec<T>> for Storage<T> {
    fn from(v: Vec<T>) -> Self {
        Storage::RowMajor(Arc::new(v))
    }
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
            data: Storage::from(data),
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
            data: Storage::from(vec![v]),
            shape: vec![],
        }
    }

    /// A tensor of `shape` filled with `v`.
    pub fn full(shape: &[usize], v: T) -> Self {
        Tensor {
            data: Storage::from(vec![v; numel(shape)]),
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
            data: Storage::from(data),
        })
    }

    /// Uniform samples in `[lo, hi)` from `rng`.
    pub fn rand_uniform(shape: &[usize], lo: f64, hi: f64, rng: &mut Rng) -> Self {
        Tensor {
            data: Storage::from(rng.uniform_vec(numel(shape), lo, hi)),
            shape: shape.to_vec(),
        }
    }

    /// Normal samples with `mean` and `std` from `rng`.
    pub fn randn(shape: &[usize], mean: f64, std: f64, rng: &mut Rng) -> Self {
        Tensor {
            data: Storage::from(rng.normal_vec(numel(shape), mean, std)),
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
        numel(&self.shape)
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

    /// The row-major buffer (for channels-last storage, its NCHW transpose, made on first use, on
    /// the calling thread: see `kernels::channels_last::nhwc_to_nchw_serial`).
    fn buf(&self) -> &Arc<Vec<T>> {
        match &self.data {
            Storage::RowMajor(b) => b,
            Storage::ChannelsLast(cl) => cl.nchw.get_or_init(|| {
                let [n, c, h, w] = self.nchw_dims();
                Arc::new(crate::kernels::channels_last::nhwc_to_nchw_serial(
                    &cl.nhwc,
                    n,
                    c,
                    h * w,
                ))
            }),
        }
    }

    /// The dims of a 4-D tensor (only called on channels-last storage, which is always 4-D).
    fn nchw_dims(&self) -> [usize; 4] {
        [self.shape[0], self.shape[1], self.shape[2], self.shape[3]]
    }

    /// Turns channels-last storage into row-major storage (the NCHW buffer it shares) and returns
    /// that buffer.
    fn make_row_major(&mut self) -> &mut Arc<Vec<T>> {
        if let Storage::ChannelsLast(_) = self.data {
            self.data = Storage::RowMajor(self.buf().clone());
        }
        match &mut self.data {
            Storage::RowMajor(b) => b,
            Storage::ChannelsLast(_) => unreachable!("made row-major above"),
        }
    }

    /// The elements, row-major (NCHW for a 4-D tensor, whatever its storage).
    pub fn data(&self) -> &[T] {
        self.buf()
    }

    /// Mutable access to the elements (copies the storage first if another tensor shares it).
    pub fn data_mut(&mut self) -> &mut [T] {
        Arc::make_mut(self.make_row_major()).as_mut_slice()
    }

    /// Mutable access to the elements when no other tensor shares the storage, `None` otherwise.
    pub fn data_mut_unshared(&mut self) -> Option<&mut [T]> {
        Arc::get_mut(self.make_row_major()).map(|v| v.as_mut_slice())
    }

    /// The elements as a new `Vec`.
    pub fn to_vec(&self) -> Vec<T> {
        self.buf().to_vec()
    }

    /// Consumes the tensor, returning its elements (no copy when unshared).
    pub fn into_vec(mut self) -> Vec<T> {
        self.make_row_major();
        match self.data {
            Storage::RowMajor(b) => Arc::try_unwrap(b).unwrap_or_else(|a| (*a).clone()),
            Storage::ChannelsLast(_) => unreachable!("made row-major above"),
        }
    }

    /// An `N × C × H × W` tensor from its elements in NHWC order (channels-last storage; a tensor
    /// with one channel or one pixel, whose two orders agree, is stored row-major).
    pub fn from_channels_last(nhwc: Vec<T>, shape: &[usize]) -> Result<Self> {
        ensure!(
            shape.len() == 4 && nhwc.len() == numel(shape),
            "from_channels_last",
            "{} NHWC elements cannot have the N×C×H×W shape {shape:?}",
            nhwc.len()
        );
        if shape[1] == 1 || shape[2] * shape[3] == 1 {
            return Self::from_vec(nhwc, shape);
        }
        Ok(Tensor {
            data: Storage::ChannelsLast(Arc::new(ChannelsLast {
                nhwc,
                nchw: OnceLock::new(),
            })),
            shape: shape.to_vec(),
        })
    }

    /// The NHWC elements when the tensor is stored channels-last, `None` when row-major.
    pub fn channels_last_data(&self) -> Option<&[T]> {
        match &self.data {
            Storage::ChannelsLast(cl) => Some(&cl.nhwc),
            Storage::RowMajor(_) => None,
        }
    }

    /// The same values with channels-last storage (PyTorch's `x.to(memory_format=
    /// torch.channels_last)`): a transpose, or a clone when already stored so.
    pub fn to_channels_last(&self) -> Result<Self> {
        if self.channels_last_data().is_some() {
            return Ok(self.clone());
        }
        Self::from_channels_last(self.nhwc_data()?.into_owned(), &self.shape)
    }

    /// The elements of a 4-D tensor in NHWC order: the stored ones when channels-last, a
    /// transpose of the row-major ones otherwise (and for 1 channel or 1 pixel, the same slice).
    pub fn nhwc_data(&self) -> Result<std::borrow::Cow<'_, [T]>> {
        ensure!(
            self.ndim() == 4,
            "nhwc_data",
            "NHWC order needs an N×C×H×W tensor, got shape {:?}",
            self.shape
        );
        if let Some(d) = self.channels_last_data() {
            return Ok(std::borrow::Cow::Borrowed(d));
        }
        let [n, c, h, w] = self.nchw_dims();
        if c == 1 || h * w == 1 {
            return Ok(std::borrow::Cow::Borrowed(self.data()));
        }
        Ok(std::borrow::Cow::Owned(
            crate::kernels::channels_last::nchw_to_nhwc(self.data(), n, c, h * w),
        ))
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
        Ok(self.data()[0])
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
        Ok(self.data()[off])
    }

    /// True when both tensors share one storage buffer.
    pub fn shares_storage(&self, other: &Self) -> bool {
        match (&self.data, &other.data) {
            (Storage::RowMajor(a), Storage::RowMajor(b)) => Arc::ptr_eq(a, b),
            (Storage::ChannelsLast(a), Storage::ChannelsLast(b)) => Arc::ptr_eq(a, b),
            // A row-major tensor shares a channels-last one's storage only if it was made from
            // its row-major copy (which is then already there: no transpose to find out).
            (Storage::ChannelsLast(cl), Storage::RowMajor(b))
            | (Storage::RowMajor(b), Storage::ChannelsLast(cl)) => {
                cl.nchw.get().is_some_and(|a| Arc::ptr_eq(a, b))
            }
        }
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
            data: Storage::RowMajor(self.buf().clone()),
            shape,
        })
    }

    /// Flattens to 1-D (free).
    pub fn flatten(&self) -> Self {
        Tensor {
            data: Storage::RowMajor(self.buf().clone()),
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
            data: Storage::from(crate::ops::par_map(self.data(), f)),
            shape: self.shape.clone(),
        }
    }

    /// Converts the element type (`f32` ↔ `f64`).
    pub fn cast<U: Float>(&self) -> Tensor<U> {
        let data: Vec<U> = self
            .data()
            .iter()
            .map(|&v| U::from_f64(v.to_f64()))
            .collect();
        Tensor {
            data: Storage::from(data),
            shape: self.shape.clone(),
        }
    }

    /// Builds from a `Vec` whose length was already checked against `shape` (crate-internal).
    pub(crate) fn from_parts(data: Vec<T>, shape: Vec<usize>) -> Self {
        debug_assert_eq!(data.len(), numel(&shape));
        Tensor {
            data: Storage::from(data),
            shape,
        }
    }

    /// True when shapes are equal and every element differs by at most `atol + rtol·|other|`.
    pub fn all_close(&self, other: &Self, rtol: f64, atol: f64) -> bool {
        self.shape == other.shape
            && self.data().iter().zip(other.data().iter()).all(|(&a, &b)| {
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
        let shown: Vec<T> = self.data().iter().take(8).copied().collect();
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
        self.shape == other.shape && self.data() == other.data()
    }
}
