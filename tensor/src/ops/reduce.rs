//! Reductions over any set of axes (sum, mean, max, min, var), arg-reductions along one axis, and
//! softmax / log-softmax.
//!
//! Every reduction is brought to one shape: `outer × reduced × inner` over a contiguous buffer (the
//! reduced axes are made adjacent by a permute when they are not). Sums of `f32` accumulate in `f64`,
//! so a mean over a megapixel depth map is as accurate as PyTorch's cascade sum.

use rayon::prelude::*;

use crate::tensor::numel;
use crate::{ensure, Error, Float, Result, Tensor};

/// A tensor of indices (the result of `argmax`/`argmin`, the input of `gather`).
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Indices {
    /// The indices, row-major.
    pub data: Vec<usize>,
    /// The shape.
    pub shape: Vec<usize>,
}

impl Indices {
    /// Wraps indices with a shape, checking the element count.
    pub fn new(data: Vec<usize>, shape: &[usize]) -> Result<Self> {
        ensure!(
            data.len() == numel(shape),
            "Indices::new",
            "{} indices cannot have shape {shape:?}",
            data.len()
        );
        Ok(Indices {
            data,
            shape: shape.to_vec(),
        })
    }
}

/// Resolved reduction layout.
struct Plan {
    outer: usize,
    red: usize,
    inner: usize,
    /// The shape with reduced axes kept as 1.
    keep_shape: Vec<usize>,
    /// The shape with reduced axes removed.
    drop_shape: Vec<usize>,
}

impl<T: Float> Tensor<T> {
    /// Sorted, deduplicated axes; an empty list means every axis (PyTorch's `dim=None`).
    fn norm_axes(&self, op: &'static str, axes: &[usize]) -> Result<Vec<usize>> {
        if axes.is_empty() {
            return Ok((0..self.ndim()).collect());
        }
        let mut a = axes.to_vec();
        a.sort_unstable();
        a.dedup();
        ensure!(
            *a.last().unwrap() < self.ndim(),
            op,
            "axes {axes:?} out of range for shape {:?}",
            self.shape()
        );
        Ok(a)
    }

    /// Returns the (possibly permuted) data and the plan for reducing `axes`.
    fn plan(&self, op: &'static str, axes: &[usize]) -> Result<(Tensor<T>, Plan)> {
        let axes = self.norm_axes(op, axes)?;
        let shape = self.shape();
        let keep_shape: Vec<usize> = shape
            .iter()
            .enumerate()
            .map(|(d, &n)| if axes.contains(&d) { 1 } else { n })
            .collect();
        let drop_shape: Vec<usize> = shape
            .iter()
            .enumerate()
            .filter(|(d, _)| !axes.contains(d))
            .map(|(_, &n)| n)
            .collect();
        let red: usize = axes.iter().map(|&d| shape[d]).product();
        let consecutive = axes.windows(2).all(|w| w[1] == w[0] + 1);
        if axes.is_empty() {
            let p = Plan {
                outer: self.numel(),
                red: 1,
                inner: 1,
                keep_shape,
                drop_shape,
            };
            return Ok((self.clone(), p));
        }
        if consecutive {
            let (a, b) = (axes[0], *axes.last().unwrap());
            let outer = shape[..a].iter().product();
            let inner = shape[b + 1..].iter().product();
            return Ok((
                self.clone(),
                Plan {
                    outer,
                    red,
                    inner,
                    keep_shape,
                    drop_shape,
                },
            ));
        }
        let mut perm: Vec<usize> = (0..self.ndim()).filter(|d| !axes.contains(d)).collect();
        perm.extend(&axes);
        let outer = numel(&drop_shape);
        Ok((
            self.permute(&perm)?,
            Plan {
                outer,
                red,
                inner: 1,
                keep_shape,
                drop_shape,
            },
        ))
    }

    fn reduce(
        &self,
        op: &'static str,
        axes: &[usize],
        keepdim: bool,
        init: f64,
        fold: impl Fn(f64, f64) -> f64 + Sync,
        finish: impl Fn(f64, usize) -> f64 + Sync,
    ) -> Result<Self> {
        let (src, p) = self.plan(op, axes)?;
        let data = src.data();
        let mut out = vec![T::ZERO; p.outer * p.inner];
        let (red, inner) = (p.red, p.inner);
        let body = |o: usize, dst: &mut [T]| {
            let base = &data[o * red * inner..(o + 1) * red * inner];
            if inner == 1 {
                // A contiguous run (a plane's mean, a row's max): eight partial folds, each its
                // own dependency chain, combined at the end — every fold here is associative
                // and commutative (sum, max, min).
                let mut lanes = [init; 8];
                let chunks = base.chunks_exact(8);
                let rest = chunks.remainder();
                for c in chunks {
                    for (a, &v) in lanes.iter_mut().zip(c) {
                        *a = fold(*a, v.to_f64());
                    }
                }
                let a = lanes.into_iter().fold(init, &fold);
                let a = rest.iter().fold(a, |a, &v| fold(a, v.to_f64()));
                dst[0] = T::from_f64(finish(a, red));
                return;
            }
            let mut acc = vec![init; inner];
            for r in 0..red {
                for (a, &v) in acc.iter_mut().zip(&base[r * inner..(r + 1) * inner]) {
                    *a = fold(*a, v.to_f64());
                }
            }
            for (d, a) in dst.iter_mut().zip(acc) {
                *d = T::from_f64(finish(a, red));
            }
        };
        if inner > 0 {
            if self.numel() >= super::PAR_THRESHOLD && p.outer > 1 {
                out.par_chunks_mut(inner)
                    .enumerate()
                    .for_each(|(o, d)| body(o, d));
            } else {
                out.chunks_mut(inner)
                    .enumerate()
                    .for_each(|(o, d)| body(o, d));
            }
        }
        let shape = if keepdim { p.keep_shape } else { p.drop_shape };
        Ok(Tensor::from_parts(out, shape))
    }

    /// Sum over `axes` (empty = all), keeping them as size 1 if `keepdim`.
    pub fn sum(&self, axes: &[usize], keepdim: bool) -> Result<Self> {
        self.reduce("sum", axes, keepdim, 0.0, |a, v| a + v, |a, _| a)
    }

    /// Mean over `axes` (empty = all). The mean of zero elements is NaN, as in PyTorch.
    pub fn mean(&self, axes: &[usize], keepdim: bool) -> Result<Self> {
        self.reduce(
            "mean",
            axes,
            keepdim,
            0.0,
            |a, v| a + v,
            |a, n| a / n as f64,
        )
    }

    /// Maximum over `axes` (empty = all); NaN propagates. Fails on an empty reduction.
    pub fn max(&self, axes: &[usize], keepdim: bool) -> Result<Self> {
        self.check_nonempty("max", axes)?;
        self.reduce(
            "max",
            axes,
            keepdim,
            f64::NEG_INFINITY,
            |a, v| {
                if v.is_nan() || a.is_nan() {
                    f64::NAN
                } else {
                    a.max(v)
                }
            },
            |a, _| a,
        )
    }

    /// Minimum over `axes` (empty = all); NaN propagates. Fails on an empty reduction.
    pub fn min(&self, axes: &[usize], keepdim: bool) -> Result<Self> {
        self.check_nonempty("min", axes)?;
        self.reduce(
            "min",
            axes,
            keepdim,
            f64::INFINITY,
            |a, v| {
                if v.is_nan() || a.is_nan() {
                    f64::NAN
                } else {
                    a.min(v)
                }
            },
            |a, _| a,
        )
    }

    fn check_nonempty(&self, op: &'static str, axes: &[usize]) -> Result<()> {
        let axes = self.norm_axes(op, axes)?;
        let red: usize = axes.iter().map(|&d| self.shape()[d]).product();
        ensure!(
            red > 0,
            op,
            "cannot reduce zero elements (shape {:?}, axes {axes:?})",
            self.shape()
        );
        Ok(())
    }

    /// Variance over `axes` (empty = all) with `correction` (1 = unbiased, PyTorch's default; 0 = biased).
    pub fn var(&self, axes: &[usize], correction: usize, keepdim: bool) -> Result<Self> {
        let mean = self.mean(axes, true)?;
        let d = self.sub(&mean)?;
        let ss = d.mul(&d)?.sum(axes, keepdim)?;
        let axes = self.norm_axes("var", axes)?;
        let n: usize = axes.iter().map(|&a| self.shape()[a]).product();
        let denom = T::from_f64((n as f64 - correction as f64).max(0.0));
        Ok(ss.map(move |v| v / denom))
    }

    /// Sum of all elements as a scalar value.
    pub fn sum_all(&self) -> T {
        T::from_f64(self.data().iter().map(|v| v.to_f64()).sum())
    }

    /// Mean of all elements as a scalar value (NaN when empty).
    pub fn mean_all(&self) -> T {
        T::from_f64(self.data().iter().map(|v| v.to_f64()).sum::<f64>() / self.numel() as f64)
    }

    /// Sums `self` down to `shape`, the inverse of broadcasting `shape` up to `self.shape()` (the
    /// gradient of a broadcast operand).
    pub fn sum_to(&self, shape: &[usize]) -> Result<Self> {
        if self.shape() == shape {
            return Ok(self.clone());
        }
        let out = super::elementwise::broadcast_shape("sum_to", shape, self.shape())?;
        if out != self.shape() {
            return Err(Error::mismatch(
                "sum_to",
                self.shape(),
                shape,
                "the target does not broadcast to the source",
            ));
        }
        let lead = self.ndim() - shape.len();
        let axes: Vec<usize> = (0..self.ndim())
            .filter(|&d| d < lead || (shape[d - lead] == 1 && self.shape()[d] != 1))
            .collect();
        if axes.is_empty() {
            return self.reshape(shape);
        }
        self.sum(&axes, true)?.reshape(shape)
    }

    /// Decomposes around one axis: (outer, n, inner).
    fn around(&self, op: &'static str, axis: usize) -> Result<(usize, usize, usize)> {
        ensure!(
            axis < self.ndim(),
            op,
            "axis {axis} out of range for shape {:?}",
            self.shape()
        );
        let s = self.shape();
        Ok((
            s[..axis].iter().product(),
            s[axis],
            s[axis + 1..].iter().product(),
        ))
    }

    fn arg_reduce(
        &self,
        op: &'static str,
        axis: usize,
        keepdim: bool,
        better: impl Fn(T, T) -> bool,
    ) -> Result<(Self, Indices)> {
        let (outer, n, inner) = self.around(op, axis)?;
        ensure!(
            n > 0,
            op,
            "axis {axis} of shape {:?} is empty",
            self.shape()
        );
        let d = self.data();
        let mut vals = Vec::with_capacity(outer * inner);
        let mut idx = Vec::with_capacity(outer * inner);
        for o in 0..outer {
            for i in 0..inner {
                let at = |k: usize| d[(o * n + k) * inner + i];
                let (mut best, mut bi) = (at(0), 0);
                for k in 1..n {
                    let v = at(k);
                    if !best.is_nan() && (v.is_nan() || better(v, best)) {
                        best = v;
                        bi = k;
                    }
                }
                vals.push(best);
                idx.push(bi);
            }
        }
        let mut shape = self.shape().to_vec();
        if keepdim {
            shape[axis] = 1;
        } else {
            shape.remove(axis);
        }
        Ok((
            Tensor::from_parts(vals, shape.clone()),
            Indices { data: idx, shape },
        ))
    }

    /// Maximum along `axis` and its index (first occurrence; NaN counts as the maximum, as PyTorch).
    pub fn max_dim(&self, axis: usize, keepdim: bool) -> Result<(Self, Indices)> {
        self.arg_reduce("max_dim", axis, keepdim, |v, b| v > b)
    }

    /// Minimum along `axis` and its index (first occurrence; NaN counts as the minimum).
    pub fn min_dim(&self, axis: usize, keepdim: bool) -> Result<(Self, Indices)> {
        self.arg_reduce("min_dim", axis, keepdim, |v, b| v < b)
    }

    /// Index of the maximum along `axis`.
    pub fn argmax(&self, axis: usize, keepdim: bool) -> Result<Indices> {
        Ok(self.max_dim(axis, keepdim)?.1)
    }

    /// Index of the minimum along `axis`.
    pub fn argmin(&self, axis: usize, keepdim: bool) -> Result<Indices> {
        Ok(self.min_dim(axis, keepdim)?.1)
    }

    fn softmax_impl(&self, op: &'static str, axis: usize, log: bool) -> Result<Self> {
        let (outer, n, inner) = self.around(op, axis)?;
        let d = self.data();
        let mut out = vec![T::ZERO; d.len()];
        let par = d.len() >= super::PAR_THRESHOLD;
        if n * inner == 0 {
            return Ok(Tensor::from_parts(out, self.shape().to_vec()));
        }
        if inner == 1 {
            let body = |(o, dst): (usize, &mut [T])| softmax_row(&d[o * n..][..n], dst, log);
            if par {
                out.par_chunks_mut(n).enumerate().for_each(body);
            } else {
                out.chunks_mut(n).enumerate().for_each(body);
            }
        } else {
            // Tasks over (block, column range): a channel softmax of one image (N = 1, along C)
            // is a single block and ran on one thread.
            let threads = if par { rayon::current_num_threads() } else { 1 };
            let ranges = (2 * threads)
                .div_ceil(outer)
                .clamp(1, inner.div_ceil(COLUMN_TILE));
            let per = inner
                .div_ceil(ranges)
                .next_multiple_of(COLUMN_TILE)
                .min(inner);
            let ranges = inner.div_ceil(per);
            let op = crate::kernels::conv::SendPtr(out.as_mut_ptr());
            let task = |t: usize| {
                let (o, r) = (t / ranges, t % ranges);
                let cols = r * per..((r + 1) * per).min(inner);
                // SAFETY: `out` has `outer·n·inner` elements and block `o` starts at `o·n·inner`;
                // the task writes only the columns `cols` of that block's `n` rows, and no two
                // tasks share a (block, column) pair. `out` is not otherwise accessed until the
                // loop has finished.
                unsafe {
                    softmax_columns(
                        &d[o * n * inner..][..n * inner],
                        op,
                        o * n * inner,
                        n,
                        inner,
                        cols,
                        log,
                    )
                };
            };
            if par {
                (0..outer * ranges).into_par_iter().for_each(task);
            } else {
                (0..outer * ranges).for_each(task);
            }
        }
        Ok(Tensor::from_parts(out, self.shape().to_vec()))
    }

    /// Softmax along `axis` (max-subtracted for stability).
    pub fn softmax(&self, axis: usize) -> Result<Self> {
        self.softmax_impl("softmax", axis, false)
    }

    /// Log-softmax along `axis`.
    pub fn log_softmax(&self, axis: usize) -> Result<Self> {
        self.softmax_impl("log_softmax", axis, true)
    }
}

/// Softmax (or log-softmax) of one contiguous row, max-subtracted; an all −∞ row subtracts 0.
fn softmax_row<T: Float>(x: &[T], dst: &mut [T], log: bool) {
    let m = x.iter().fold(T::NEG_INFINITY, |m, &v| m.max(v));
    let m = if m.is_finite() { m } else { T::ZERO };
    for (o, &v) in dst.iter_mut().zip(x) {
        *o = v - m;
    }
    T::exp_in_place(dst);
    let s = dst.iter().fold(T::ZERO, |s, &e| s + e);
    if log {
        let ls = s.ln();
        for (o, &v) in dst.iter_mut().zip(x) {
            *o = v - m - ls;
        }
    } else {
        let r = T::ONE / s;
        dst.iter_mut().for_each(|o| *o *= r);
    }
}

/// Columns [`softmax_columns`] takes at a time.
const COLUMN_TILE: usize = 256;

/// Softmax over the `n` rows of an `n × inner` block `x` (row stride `inner`) for the columns
/// `cols`, written to the block at `out + at`, column by column but walking memory in order: a
/// tile of columns at a time, three contiguous passes (max, exp and sum, scale), one `exp` per
/// element. The stride-`inner` walk of the plain loop misses the TLB on every element for channel
/// softmaxes of feature maps (N×C×H×W along C).
///
/// # Safety
/// `out + at` must point at `n·inner` writable elements, of which no other thread reads or writes
/// the columns `cols` of any row while this runs.
unsafe fn softmax_columns<T: Float>(
    x: &[T],
    out: crate::kernels::conv::SendPtr<T>,
    at: usize,
    n: usize,
    inner: usize,
    cols: std::ops::Range<usize>,
    log: bool,
) {
    const TILE: usize = COLUMN_TILE;
    let mut m = [T::ZERO; TILE];
    let mut s = [T::ZERO; TILE];
    // SAFETY (of every use): row `k`'s columns `c0..c0 + w` lie within `cols` and within the
    // block, which the caller gives this call alone.
    let row_out = |k: usize, c0: usize, w: usize| unsafe {
        std::slice::from_raw_parts_mut(out.get().add(at + k * inner + c0), w)
    };
    for c0 in cols.clone().step_by(TILE) {
        let w = TILE.min(cols.end - c0);
        let (m, s) = (&mut m[..w], &mut s[..w]);
        m.fill(T::NEG_INFINITY);
        s.fill(T::ZERO);
        for k in 0..n {
            let row = &x[k * inner + c0..k * inner + c0 + w];
            for (mj, &v) in m.iter_mut().zip(row) {
                *mj = mj.max(v);
            }
        }
        m.iter_mut()
            .filter(|mj| !mj.is_finite())
            .for_each(|mj| *mj = T::ZERO);
        for k in 0..n {
            let row = &x[k * inner + c0..k * inner + c0 + w];
            let out = row_out(k, c0, w);
            for j in 0..w {
                out[j] = row[j] - m[j];
            }
            T::exp_in_place(out);
            for j in 0..w {
                s[j] += out[j];
            }
        }
        if log {
            s.iter_mut().for_each(|sj| *sj = sj.ln());
        }
        for k in 0..n {
            let row = &x[k * inner + c0..k * inner + c0 + w];
            let out = row_out(k, c0, w);
            if log {
                for j in 0..w {
                    out[j] = row[j] - m[j] - s[j];
                }
            } else {
                for j in 0..w {
                    out[j] /= s[j];
                }
            }
        }
    }
}
