//! Indexing along one axis: `index_select` / `index_add` and `gather` / `scatter_add` (each pair is
//! a forward op and its adjoint, the backward autograd uses).

use super::reduce::Indices;
use crate::tensor::numel;
use crate::{ensure, Float, Result, Tensor};

impl<T: Float> Tensor<T> {
    /// Picks entries `index` of dimension `dim` (`torch.index_select`).
    pub fn index_select(&self, dim: usize, index: &[usize]) -> Result<Self> {
        ensure!(
            dim < self.ndim(),
            "index_select",
            "dim {dim} out of range for shape {:?}",
            self.shape()
        );
        let n = self.shape()[dim];
        if let Some(&bad) = index.iter().find(|&&i| i >= n) {
            return Err(crate::Error::invalid(
                "index_select",
                format!(
                    "index {bad} out of range for dim {dim} of shape {:?}",
                    self.shape()
                ),
            ));
        }
        let outer: usize = self.shape()[..dim].iter().product();
        let inner: usize = self.shape()[dim + 1..].iter().product();
        let d = self.data();
        let mut out = Vec::with_capacity(outer * index.len() * inner);
        for o in 0..outer {
            for &i in index {
                let s = (o * n + i) * inner;
                out.extend_from_slice(&d[s..s + inner]);
            }
        }
        let mut shape = self.shape().to_vec();
        shape[dim] = index.len();
        Ok(Tensor::from_parts(out, shape))
    }

    /// Adds the slices of `src` into entries `index` of dimension `dim` of a zero tensor of `shape`
    /// (the adjoint of [`Tensor::index_select`]; repeated indices accumulate).
    pub fn index_add(src: &Self, dim: usize, index: &[usize], shape: &[usize]) -> Result<Self> {
        ensure!(
            dim < shape.len(),
            "index_add",
            "dim {dim} out of range for shape {shape:?}"
        );
        let mut want = shape.to_vec();
        want[dim] = index.len();
        src.expect_shape("index_add", "src", &want)?;
        let n = shape[dim];
        ensure!(
            index.iter().all(|&i| i < n),
            "index_add",
            "an index is out of range for dim {dim} of shape {shape:?}"
        );
        let outer: usize = shape[..dim].iter().product();
        let inner: usize = shape[dim + 1..].iter().product();
        let mut out = vec![T::ZERO; numel(shape)];
        let s = src.data();
        for o in 0..outer {
            for (k, &i) in index.iter().enumerate() {
                let (dst, from) = ((o * n + i) * inner, (o * index.len() + k) * inner);
                for j in 0..inner {
                    out[dst + j] += s[from + j];
                }
            }
        }
        Tensor::from_vec(out, shape)
    }

    /// `out[i][j][k] = self[i][index[i][j][k]][k]` for `dim = 1` (and likewise for any dim), as
    /// `torch.gather`: `index` has the rank of `self` and is no larger in the other dimensions.
    pub fn gather(&self, dim: usize, index: &Indices) -> Result<Self> {
        let plan = GatherPlan::new("gather", self.shape(), dim, index)?;
        let d = self.data();
        let mut out = Vec::with_capacity(index.data.len());
        plan.visit(index, |src, _| out.push(d[src]));
        Tensor::from_vec(out, &index.shape)
    }

    /// Adds `src` (shaped like `index`) into a zero tensor of `shape` at the positions `gather` reads
    /// (the adjoint of [`Tensor::gather`], `torch.scatter_add`).
    pub fn scatter_add(src: &Self, dim: usize, index: &Indices, shape: &[usize]) -> Result<Self> {
        let plan = GatherPlan::new("scatter_add", shape, dim, index)?;
        src.expect_shape("scatter_add", "src", &index.shape)?;
        let mut out = vec![T::ZERO; numel(shape)];
        let s = src.data();
        plan.visit(index, |dst, k| out[dst] += s[k]);
        Tensor::from_vec(out, shape)
    }
}

/// Validated geometry of a gather/scatter.
struct GatherPlan {
    dim: usize,
    strides: Vec<usize>,
}

impl GatherPlan {
    fn new(op: &'static str, shape: &[usize], dim: usize, index: &Indices) -> Result<Self> {
        ensure!(
            dim < shape.len(),
            op,
            "dim {dim} out of range for shape {shape:?}"
        );
        ensure!(
            index.shape.len() == shape.len(),
            op,
            "index of shape {:?} must have the rank of {shape:?}",
            index.shape
        );
        for d in 0..shape.len() {
            ensure!(
                d == dim || index.shape[d] <= shape[d],
                op,
                "index shape {:?} exceeds {shape:?} in dim {d}",
                index.shape
            );
        }
        ensure!(
            index.data.iter().all(|&i| i < shape[dim]),
            op,
            "an index is out of range for dim {dim} of shape {shape:?}"
        );
        Ok(GatherPlan {
            dim,
            strides: crate::tensor::strides(shape),
        })
    }

    /// Calls `f(offset in the big tensor, position in index)` for every index element.
    fn visit(&self, index: &Indices, mut f: impl FnMut(usize, usize)) {
        let ist = crate::tensor::strides(&index.shape);
        for (k, &ix) in index.data.iter().enumerate() {
            let mut off = 0;
            let mut rem = k;
            for (d, (&st_i, &st_big)) in ist.iter().zip(&self.strides).enumerate() {
                let i = rem / st_i;
                rem %= st_i;
                off += if d == self.dim { ix } else { i } * st_big;
            }
            f(off, k);
        }
    }
}
