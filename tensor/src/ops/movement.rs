//! Movement ops: permute/transpose, narrow/slice, concat/stack/split, pad, flip.
//!
//! All produce contiguous tensors. `narrow`, `slice`, `pad` and `flip` are the same operation — a
//! gather through one index map per dimension — so they share [`gather_axes`] and its adjoint
//! [`scatter_axes`], which the backward passes of autograd use.

use std::mem::MaybeUninit;

use rayon::prelude::*;

use super::for_each_offset;
use crate::tensor::{numel, strides};
use crate::{ensure, Error, Float, Result, Tensor};

/// How [`Tensor::pad`] fills the border.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum PadMode {
    /// A constant value (PyTorch `mode='constant'`).
    Constant(f64),
    /// Mirror without repeating the edge (`'reflect'`): `[a b c]` padded by 2 → `c b [a b c] b a`.
    Reflect,
    /// Repeat the edge (`'replicate'`).
    Replicate,
}

/// For each dimension, the source index of every output index (`None` reads the fill value).
pub type AxisMaps = Vec<Vec<Option<usize>>>;

/// Output of shape `maps[d].len()` per dim with `out[i] = src[maps[0][i0], maps[1][i1], …]` (or
/// `fill` where a map entry is `None`).
pub fn gather_axes<T: Float>(src: &[T], in_shape: &[usize], maps: &AxisMaps, fill: T) -> Vec<T> {
    let out_shape: Vec<usize> = maps.iter().map(|m| m.len()).collect();
    let mut out = Vec::with_capacity(numel(&out_shape));
    visit_axes(in_shape, maps, |o| out.push(o.map_or(fill, |o| src[o])));
    out
}

/// The adjoint of [`gather_axes`]: adds each element of `grad` (of the output shape) into the
/// source position it was read from.
pub fn scatter_axes<T: Float>(grad: &[T], in_shape: &[usize], maps: &AxisMaps) -> Vec<T> {
    let mut dst = vec![T::ZERO; numel(in_shape)];
    let mut k = 0;
    visit_axes(in_shape, maps, |o| {
        if let Some(o) = o {
            dst[o] += grad[k];
        }
        k += 1;
    });
    dst
}

/// Calls `f(source offset)` for every output index in row-major order.
fn visit_axes(in_shape: &[usize], maps: &AxisMaps, mut f: impl FnMut(Option<usize>)) {
    let st = strides(in_shape);
    let nd = in_shape.len();
    if nd == 0 {
        f(Some(0));
        return;
    }
    let out_shape: Vec<usize> = maps.iter().map(|m| m.len()).collect();
    if out_shape.contains(&0) {
        return;
    }
    let last: Vec<Option<usize>> = maps[nd - 1]
        .iter()
        .map(|m| m.map(|i| i * st[nd - 1]))
        .collect();
    let mut idx = vec![0usize; nd - 1];
    loop {
        let mut base = Some(0usize);
        for d in 0..nd - 1 {
            base = match (base, maps[d][idx[d]]) {
                (Some(b), Some(i)) => Some(b + i * st[d]),
                _ => None,
            };
        }
        for l in &last {
            f(match (base, l) {
                (Some(b), Some(l)) => Some(b + l),
                _ => None,
            });
        }
        let mut d = nd - 1;
        loop {
            if d == 0 {
                return;
            }
            d -= 1;
            idx[d] += 1;
            if idx[d] < out_shape[d] {
                break;
            }
            idx[d] = 0;
        }
    }
}

/// The identity map of a dimension of size `n`.
fn identity(n: usize) -> Vec<Option<usize>> {
    (0..n).map(Some).collect()
}

/// Index maps of `pad`: `pads[i]` = (before, after) for dimension `ndim - pads.len() + i`.
pub fn pad_maps(
    op: &'static str,
    shape: &[usize],
    pads: &[(usize, usize)],
    mode: PadMode,
) -> Result<AxisMaps> {
    ensure!(
        pads.len() <= shape.len(),
        op,
        "{} pad pairs for a tensor of shape {shape:?}",
        pads.len()
    );
    let first = shape.len() - pads.len();
    let mut maps = Vec::with_capacity(shape.len());
    for (d, &n) in shape.iter().enumerate() {
        if d < first {
            maps.push(identity(n));
            continue;
        }
        let (b, a) = pads[d - first];
        match mode {
            PadMode::Reflect => ensure!(
                b < n && a < n,
                op,
                "reflect padding ({b}, {a}) must be smaller than dimension {d} of size {n} (shape {shape:?})"
            ),
            PadMode::Replicate => ensure!(n > 0 || (b == 0 && a == 0), op, "cannot replicate-pad empty dimension {d} of shape {shape:?}"),
            PadMode::Constant(_) => {}
        }
        let map = (0..n + b + a)
            .map(|o| {
                let i = o as isize - b as isize;
                let n = n as isize;
                match mode {
                    PadMode::Constant(_) => (0..n).contains(&i).then_some(i as usize),
                    PadMode::Replicate => Some(i.clamp(0, n - 1) as usize),
                    PadMode::Reflect => {
                        let r = if i < 0 {
                            -i
                        } else if i >= n {
                            2 * (n - 1) - i
                        } else {
                            i
                        };
                        Some(r as usize)
                    }
                }
            })
            .collect();
        maps.push(map);
    }
    Ok(maps)
}

impl<T: Float> Tensor<T> {
    /// Reorders the dimensions: output dimension `i` is input dimension `perm[i]`.
    pub fn permute(&self, perm: &[usize]) -> Result<Self> {
        let nd = self.ndim();
        let mut seen = vec![false; nd];
        ensure!(
            perm.len() == nd,
            "permute",
            "permutation {perm:?} does not match shape {:?}",
            self.shape()
        );
        for &p in perm {
            ensure!(
                p < nd && !seen[p],
                "permute",
                "{perm:?} is not a permutation of 0..{nd} (shape {:?})",
                self.shape()
            );
            seen[p] = true;
        }
        if perm.iter().enumerate().all(|(i, &p)| i == p) {
            return Ok(self.clone());
        }
        let out_shape: Vec<usize> = perm.iter().map(|&p| self.shape()[p]).collect();
        let out = permute_data(self.data(), self.shape(), perm);
        Ok(Tensor::from_parts(out, out_shape))
    }

    /// Swaps two dimensions.
    pub fn transpose(&self, a: usize, b: usize) -> Result<Self> {
        ensure!(
            a < self.ndim() && b < self.ndim(),
            "transpose",
            "dims ({a}, {b}) out of range for shape {:?}",
            self.shape()
        );
        let mut perm: Vec<usize> = (0..self.ndim()).collect();
        perm.swap(a, b);
        self.permute(&perm)
    }

    /// The transpose of a 2-D tensor.
    pub fn t(&self) -> Result<Self> {
        ensure!(
            self.ndim() == 2,
            "t",
            "expects a 2-D tensor, got shape {:?}",
            self.shape()
        );
        self.transpose(0, 1)
    }

    /// `len` elements of dimension `dim` starting at `start`.
    pub fn narrow(&self, dim: usize, start: usize, len: usize) -> Result<Self> {
        self.slice(dim, start, start + len, 1)
    }

    /// Elements `start, start+step, …` (< `end`) of dimension `dim` (Python's `x[..., start:end:step]`).
    pub fn slice(&self, dim: usize, start: usize, end: usize, step: usize) -> Result<Self> {
        ensure!(
            dim < self.ndim(),
            "slice",
            "dim {dim} out of range for shape {:?}",
            self.shape()
        );
        let n = self.shape()[dim];
        ensure!(
            start <= end && end <= n && step >= 1,
            "slice",
            "range {start}..{end} step {step} is invalid for dim {dim} of shape {:?}",
            self.shape()
        );
        if step == 1 {
            return Ok(self.narrow_contiguous(dim, start, end - start));
        }
        let maps = self.slice_maps(dim, start, end, step);
        let shape: Vec<usize> = maps.iter().map(|m| m.len()).collect();
        Ok(Tensor::from_parts(
            gather_axes(self.data(), self.shape(), &maps, T::ZERO),
            shape,
        ))
    }

    /// `narrow` as block copies: for each index of the dimensions before `dim`, one contiguous run
    /// of `len × (elements after dim)` values (the backward of `concat`, `split` and step-1
    /// slices). The caller has checked the range.
    fn narrow_contiguous(&self, dim: usize, start: usize, len: usize) -> Self {
        let shape = self.shape();
        let inner: usize = shape[dim + 1..].iter().product();
        let (run, stride) = (len * inner, shape[dim] * inner);
        let mut out_shape = shape.to_vec();
        out_shape[dim] = len;
        let src = self.data();
        let n = numel(&out_shape);
        let fill = |out: &mut [MaybeUninit<T>]| {
            if run == 0 {
                return;
            }
            let copy = |(o, dst): (usize, &mut [MaybeUninit<T>])| {
                let at = o * stride + start * inner;
                crate::ops::write_copy(dst, &src[at..at + run]);
            };
            if out.len() >= crate::ops::PAR_THRESHOLD {
                out.par_chunks_mut(run).enumerate().for_each(copy);
            } else {
                out.chunks_mut(run).enumerate().for_each(copy);
            }
        };
        // SAFETY: the output is `outer` runs of `run` elements (`n = outer · run`; empty when
        // `run == 0`), and every run is copied in full.
        let out = unsafe { crate::ops::written_vec(n, fill) };
        Tensor::from_parts(out, out_shape)
    }

    /// Index maps of [`Tensor::slice`] (used by its backward).
    pub fn slice_maps(&self, dim: usize, start: usize, end: usize, step: usize) -> AxisMaps {
        self.shape()
            .iter()
            .enumerate()
            .map(|(d, &n)| {
                if d == dim {
                    (start..end).step_by(step).map(Some).collect()
                } else {
                    identity(n)
                }
            })
            .collect()
    }

    /// Pads the trailing `pads.len()` dimensions; `pads[i] = (before, after)` in dimension order
    /// (note: PyTorch's `F.pad` lists the *last* dimension first).
    pub fn pad(&self, pads: &[(usize, usize)], mode: PadMode) -> Result<Self> {
        let maps = pad_maps("pad", self.shape(), pads, mode)?;
        let fill = match mode {
            PadMode::Constant(v) => T::from_f64(v),
            _ => T::ZERO,
        };
        let shape: Vec<usize> = maps.iter().map(|m| m.len()).collect();
        Ok(Tensor::from_parts(
            gather_axes(self.data(), self.shape(), &maps, fill),
            shape,
        ))
    }

    /// Reverses the order of elements along each of `dims`.
    pub fn flip(&self, dims: &[usize]) -> Result<Self> {
        for &d in dims {
            ensure!(
                d < self.ndim(),
                "flip",
                "dim {d} out of range for shape {:?}",
                self.shape()
            );
        }
        let maps = self.flip_maps(dims);
        Ok(Tensor::from_parts(
            gather_axes(self.data(), self.shape(), &maps, T::ZERO),
            self.shape().to_vec(),
        ))
    }

    /// Index maps of [`Tensor::flip`].
    pub fn flip_maps(&self, dims: &[usize]) -> AxisMaps {
        self.shape()
            .iter()
            .enumerate()
            .map(|(d, &n)| {
                if dims.contains(&d) {
                    (0..n).rev().map(Some).collect()
                } else {
                    identity(n)
                }
            })
            .collect()
    }

    /// Joins tensors along an existing dimension `dim`; all other dimensions must agree.
    pub fn concat(tensors: &[&Self], dim: usize) -> Result<Self> {
        ensure!(!tensors.is_empty(), "concat", "needs at least one tensor");
        let first = tensors[0].shape();
        ensure!(
            dim < first.len(),
            "concat",
            "dim {dim} out of range for shape {first:?}"
        );
        for t in &tensors[1..] {
            let s = t.shape();
            if s.len() != first.len()
                || s.iter()
                    .zip(first)
                    .enumerate()
                    .any(|(d, (a, b))| d != dim && a != b)
            {
                return Err(Error::mismatch(
                    "concat",
                    first,
                    s,
                    format!("all dimensions but {dim} must agree"),
                ));
            }
        }
        let outer: usize = first[..dim].iter().product();
        let inner: usize = first[dim + 1..].iter().product();
        let total: usize = tensors.iter().map(|t| t.shape()[dim]).sum();
        let mut out = Vec::with_capacity(outer * total * inner);
        for o in 0..outer {
            for t in tensors {
                let block = t.shape()[dim] * inner;
                out.extend_from_slice(&t.data()[o * block..(o + 1) * block]);
            }
        }
        let mut shape = first.to_vec();
        shape[dim] = total;
        Ok(Tensor::from_parts(out, shape))
    }

    /// Joins equally shaped tensors along a new dimension `dim`.
    pub fn stack(tensors: &[&Self], dim: usize) -> Result<Self> {
        ensure!(!tensors.is_empty(), "stack", "needs at least one tensor");
        let s0 = tensors[0].shape();
        ensure!(
            dim <= s0.len(),
            "stack",
            "dim {dim} out of range for shape {s0:?}"
        );
        for t in tensors {
            if t.shape() != s0 {
                return Err(Error::mismatch(
                    "stack",
                    s0,
                    t.shape(),
                    "all tensors must have the same shape",
                ));
            }
        }
        let expanded: Vec<Self> = tensors
            .iter()
            .map(|t| t.unsqueeze(dim))
            .collect::<Result<_>>()?;
        Self::concat(&expanded.iter().collect::<Vec<_>>(), dim)
    }

    /// Splits dimension `dim` into pieces of the given sizes (which must sum to its size).
    pub fn split(&self, dim: usize, sizes: &[usize]) -> Result<Vec<Self>> {
        ensure!(
            dim < self.ndim(),
            "split",
            "dim {dim} out of range for shape {:?}",
            self.shape()
        );
        ensure!(
            sizes.iter().sum::<usize>() == self.shape()[dim],
            "split",
            "sizes {sizes:?} do not sum to dim {dim} of shape {:?}",
            self.shape()
        );
        let mut start = 0;
        let mut out = Vec::with_capacity(sizes.len());
        for &s in sizes {
            out.push(self.narrow(dim, start, s)?);
            start += s;
        }
        Ok(out)
    }

    /// Splits dimension `dim` into `chunks` nearly equal pieces (the last may be smaller), as `torch.chunk`.
    pub fn chunk(&self, chunks: usize, dim: usize) -> Result<Vec<Self>> {
        ensure!(
            chunks > 0 && dim < self.ndim(),
            "chunk",
            "invalid chunks {chunks} / dim {dim} for shape {:?}",
            self.shape()
        );
        let n = self.shape()[dim];
        let size = n.div_ceil(chunks).max(1);
        let mut sizes = vec![];
        let mut left = n;
        while left > 0 {
            sizes.push(size.min(left));
            left -= size.min(left);
        }
        self.split(dim, &sizes)
    }

    /// Expands size-1 dimensions to `shape` (a copy; broadcasting rules).
    pub fn broadcast_to(&self, shape: &[usize]) -> Result<Self> {
        super::elementwise::broadcast_to(self, shape)
    }
}

/// The data of `src` (shape `shape`) permuted by `perm`, row-major.
///
/// Output dims that are consecutive, in order, in the input are merged first, so most permutes of
/// the models reduce to one of two block forms: the last dim kept in place (a copy of contiguous
/// rows, e.g. `[1, 0, 2]`) or a batched 2-D transpose (`[0, 2, 1]`, and `[2, 0, 1]` = `[1, 0]`
/// after merging), done in cache-sized tiles. Anything else gathers element by element.
pub fn permute_data<T: Float>(src: &[T], shape: &[usize], perm: &[usize]) -> Vec<T> {
    let n: usize = shape.iter().product();
    // Merge runs of output dims that are adjacent and in order in the input.
    let mut groups: Vec<(usize, usize)> = Vec::new(); // (first input dim, count), in output order
    for &p in perm {
        match groups.last_mut() {
            Some((first, count)) if *first + *count == p => *count += 1,
            _ => groups.push((p, 1)),
        }
    }
    let mut by_input: Vec<usize> = (0..groups.len()).collect();
    by_input.sort_by_key(|&g| groups[g].0);
    let size = |g: usize| -> usize { shape[groups[g].0..][..groups[g].1].iter().product() };
    let mshape: Vec<usize> = by_input.iter().map(|&g| size(g)).collect();
    // mperm[o] = merged input dim of output group o.
    let mut mperm = vec![0; groups.len()];
    for (i, &g) in by_input.iter().enumerate() {
        mperm[g] = i;
    }
    let m = mperm.len();
    if m == 1 || n == 0 {
        return src.to_vec();
    }
    if mperm[m - 1] == m - 1 {
        // Contiguous rows of the last dim.
        let row = mshape[m - 1];
        let st = strides(&mshape);
        let oshape: Vec<usize> = mperm[..m - 1].iter().map(|&p| mshape[p]).collect();
        let ost: Vec<usize> = mperm[..m - 1].iter().map(|&p| st[p]).collect();
        let mut out = Vec::with_capacity(n);
        for_each_offset(&oshape, &ost, |o| out.extend_from_slice(&src[o..o + row]));
        return out;
    }
    let (batch, r, c) = match mperm.as_slice() {
        [1, 0] => (1, mshape[0], mshape[1]),
        [0, 2, 1] => (mshape[0], mshape[1], mshape[2]),
        _ => {
            let st = strides(shape);
            let pst: Vec<usize> = perm.iter().map(|&p| st[p]).collect();
            let out_shape: Vec<usize> = perm.iter().map(|&p| shape[p]).collect();
            let mut out = Vec::with_capacity(n);
            for_each_offset(&out_shape, &pst, |o| out.push(src[o]));
            return out;
        }
    };
    // SAFETY: the bands of `transpose_batched` cover every output row of every matrix, and each
    // output row of `r` elements is written for every `i < r`.
    unsafe { crate::ops::written_vec(n, |out| transpose_batched(src, out, batch, r, c)) }
}

/// `dst[b][j][i] = src[b][i][j]` for `batch` matrices `r × c`, in 32 × 32 tiles, in parallel over
/// the tile rows of large inputs.
fn transpose_batched<T: Float>(
    src: &[T],
    dst: &mut [MaybeUninit<T>],
    batch: usize,
    r: usize,
    c: usize,
) {
    const TILE: usize = 32;
    let plane = r * c;
    // One task per band of TILE output rows (= source columns) of one matrix.
    let task = |b: usize, band: usize, out: &mut [MaybeUninit<T>]| {
        // `out` is rows j0..j1 of output matrix b (each r long).
        let (j0, j1) = (band * TILE, ((band + 1) * TILE).min(c));
        let s = &src[b * plane..][..plane];
        for i0 in (0..r).step_by(TILE) {
            let i1 = (i0 + TILE).min(r);
            for j in j0..j1 {
                let o = &mut out[(j - j0) * r..][..r];
                for i in i0..i1 {
                    o[i].write(s[i * c + j]);
                }
            }
        }
    };
    if batch * plane >= super::PAR_THRESHOLD {
        dst.par_chunks_mut(plane).enumerate().for_each(|(b, m)| {
            m.par_chunks_mut(TILE * r)
                .enumerate()
                .for_each(|(band, out)| task(b, band, out))
        });
    } else {
        for (b, m) in dst.chunks_mut(plane).enumerate() {
            for (band, out) in m.chunks_mut(TILE * r).enumerate() {
                task(b, band, out);
            }
        }
    }
}
