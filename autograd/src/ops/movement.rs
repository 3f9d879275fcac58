//! Movement ops: reshape, permute, slice/narrow, pad, flip, concat, stack, split, broadcast,
//! index_select and gather. Each backward is the adjoint of its forward (a scatter or a split).

use fathom_tensor::ops::movement::{pad_maps, scatter_axes, AxisMaps, PadMode};
use fathom_tensor::{Float, Indices, Result, Tensor};

use crate::op::{BackwardCtx, Op};
use crate::Var;

/// Backward of ops that reorder or copy elements, described by how to map the gradient back.
enum Move {
    Reshape,
    Permute(Vec<usize>),
    Gather(AxisMaps),
    Broadcast,
    IndexSelect(usize, Vec<usize>),
    GatherIdx(usize, Indices),
}

struct MoveOp(Move);

impl<T: Float> Op<T> for MoveOp {
    fn name(&self) -> &'static str {
        match self.0 {
            Move::Reshape => "reshape",
            Move::Permute(_) => "permute",
            Move::Gather(_) => "slice/pad/flip",
            Move::Broadcast => "broadcast_to",
            Move::IndexSelect(..) => "index_select",
            Move::GatherIdx(..) => "gather",
        }
    }
    fn saves_input(&self, _: usize) -> bool {
        false
    }
    fn saves_output(&self) -> bool {
        false
    }
    fn backward(&self, ctx: &BackwardCtx<T>, g: &Tensor<T>) -> Result<Vec<Option<Tensor<T>>>> {
        let shape = ctx.input_shape(0);
        let gx = match &self.0 {
            Move::Reshape => g.reshape(shape)?,
            Move::Permute(p) => {
                let mut inv = vec![0; p.len()];
                for (i, &d) in p.iter().enumerate() {
                    inv[d] = i;
                }
                g.permute(&inv)?
            }
            Move::Gather(maps) => Tensor::from_vec(scatter_axes(g.data(), shape, maps), shape)?,
            Move::Broadcast => g.sum_to(shape)?,
            Move::IndexSelect(dim, idx) => Tensor::index_add(g, *dim, idx, shape)?,
            Move::GatherIdx(dim, idx) => Tensor::scatter_add(g, *dim, idx, shape)?,
        };
        Ok(vec![Some(gx)])
    }
}

struct ConcatOp {
    dim: usize,
}

impl<T: Float> Op<T> for ConcatOp {
    fn name(&self) -> &'static str {
        "concat"
    }
    fn saves_input(&self, _: usize) -> bool {
        false
    }
    fn saves_output(&self) -> bool {
        false
    }
    fn backward(&self, ctx: &BackwardCtx<T>, g: &Tensor<T>) -> Result<Vec<Option<Tensor<T>>>> {
        let sizes: Vec<usize> = (0..ctx.len())
            .map(|i| ctx.input_shape(i)[self.dim])
            .collect();
        let parts = g.split(self.dim, &sizes)?;
        Ok(parts
            .into_iter()
            .enumerate()
            .map(|(i, p)| ctx.needs(i).then_some(p))
            .collect())
    }
}

impl<T: Float> Var<T> {
    fn moved(&self, m: Move, value: Tensor<T>) -> Var<T> {
        Var::from_op(MoveOp(m), &[self], value)
    }

    /// Same elements, new shape (`usize::MAX` infers one dimension).
    pub fn reshape(&self, shape: &[usize]) -> Result<Var<T>> {
        Ok(self.moved(Move::Reshape, self.value().reshape(shape)?))
    }
    /// Flattens dimensions `from..` into one (as `torch.flatten(x, from)`).
    pub fn flatten_from(&self, from: usize) -> Result<Var<T>> {
        let mut s = self.shape()[..from.min(self.shape().len())].to_vec();
        s.push(usize::MAX);
        self.reshape(&s)
    }
    /// Inserts a size-1 dimension.
    pub fn unsqueeze(&self, d: usize) -> Result<Var<T>> {
        Ok(self.moved(Move::Reshape, self.value().unsqueeze(d)?))
    }
    /// Removes a size-1 dimension.
    pub fn squeeze(&self, d: usize) -> Result<Var<T>> {
        Ok(self.moved(Move::Reshape, self.value().squeeze(d)?))
    }
    /// Reorders dimensions.
    pub fn permute(&self, perm: &[usize]) -> Result<Var<T>> {
        Ok(self.moved(Move::Permute(perm.to_vec()), self.value().permute(perm)?))
    }
    /// Swaps two dimensions.
    pub fn transpose(&self, a: usize, b: usize) -> Result<Var<T>> {
        let v = self.value().transpose(a, b)?;
        let mut p: Vec<usize> = (0..self.shape().len()).collect();
        p.swap(a, b);
        Ok(self.moved(Move::Permute(p), v))
    }
    /// `len` entries of `dim` from `start`.
    pub fn narrow(&self, dim: usize, start: usize, len: usize) -> Result<Var<T>> {
        self.slice(dim, start, start + len, 1)
    }
    /// Entries `start..end` step `step` of `dim`.
    pub fn slice(&self, dim: usize, start: usize, end: usize, step: usize) -> Result<Var<T>> {
        let v = self.value().slice(dim, start, end, step)?;
        Ok(self.moved(
            Move::Gather(self.value().slice_maps(dim, start, end, step)),
            v,
        ))
    }
    /// Pads trailing dimensions (see [`Tensor::pad`]).
    pub fn pad(&self, pads: &[(usize, usize)], mode: PadMode) -> Result<Var<T>> {
        let v = self.value().pad(pads, mode)?;
        Ok(self.moved(Move::Gather(pad_maps("pad", self.shape(), pads, mode)?), v))
    }
    /// Reverses `dims`.
    pub fn flip(&self, dims: &[usize]) -> Result<Var<T>> {
        let v = self.value().flip(dims)?;
        Ok(self.moved(Move::Gather(self.value().flip_maps(dims)), v))
    }
    /// Expands to `shape` by broadcasting.
    pub fn broadcast_to(&self, shape: &[usize]) -> Result<Var<T>> {
        Ok(self.moved(Move::Broadcast, self.value().broadcast_to(shape)?))
    }
    /// Picks entries `index` of `dim`.
    pub fn index_select(&self, dim: usize, index: &[usize]) -> Result<Var<T>> {
        let v = self.value().index_select(dim, index)?;
        Ok(self.moved(Move::IndexSelect(dim, index.to_vec()), v))
    }
    /// `torch.gather` along `dim`.
    pub fn gather(&self, dim: usize, index: &Indices) -> Result<Var<T>> {
        let v = self.value().gather(dim, index)?;
        Ok(self.moved(Move::GatherIdx(dim, index.clone()), v))
    }
    /// Joins along an existing dimension.
    pub fn concat(vars: &[&Var<T>], dim: usize) -> Result<Var<T>> {
        let values: Vec<&Tensor<T>> = vars.iter().map(|v| v.value()).collect();
        Ok(Var::from_op(
            ConcatOp { dim },
            vars,
            Tensor::concat(&values, dim)?,
        ))
    }
    /// Joins along a new dimension.
    pub fn stack(vars: &[&Var<T>], dim: usize) -> Result<Var<T>> {
        let expanded: Vec<Var<T>> = vars
            .iter()
            .map(|v| v.unsqueeze(dim))
            .collect::<Result<_>>()?;
        Self::concat(&expanded.iter().collect::<Vec<_>>(), dim)
    }
    /// Splits `dim` into pieces of `sizes`.
    pub fn split(&self, dim: usize, sizes: &[usize]) -> Result<Vec<Var<T>>> {
        // Validate once with the tensor op, then take the pieces as narrows.
        self.value().split(dim, sizes)?;
        let mut start = 0;
        let mut out = vec![];
        for &s in sizes {
            out.push(self.narrow(dim, start, s)?);
            start += s;
        }
        Ok(out)
    }
    /// Splits `dim` into `chunks` nearly equal pieces.
    pub fn chunk(&self, chunks: usize, dim: usize) -> Result<Vec<Var<T>>> {
        let sizes: Vec<usize> = self
            .value()
            .chunk(chunks, dim)?
            .iter()
            .map(|t| t.shape()[dim])
            .collect();
        self.split(dim, &sizes)
    }
}
