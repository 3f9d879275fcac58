//! Matrix products on faer: 2-D, and batched with broadcast batch dimensions (`torch.matmul`).
//!
//! [`matmul_t`] multiplies with either operand transposed without moving data — the backward of a
//! matmul needs `dY·Bᵀ` and `Aᵀ·dY`.

use rayon::prelude::*;

use super::elementwise::broadcast_shape;
use crate::tensor::numel;
use crate::{Error, Float, MatLayout, Result, Tensor};

/// `op(a) · op(b)` where `op` transposes the last two dimensions when its flag is set. Both operands
/// have rank ≥ 2; leading (batch) dimensions broadcast.
pub fn matmul_t<T: Float>(
    a: &Tensor<T>,
    trans_a: bool,
    b: &Tensor<T>,
    trans_b: bool,
) -> Result<Tensor<T>> {
    if a.ndim() < 2 || b.ndim() < 2 {
        return Err(Error::mismatch(
            "matmul",
            a.shape(),
            b.shape(),
            "both operands need rank >= 2",
        ));
    }
    let (ar, ac) = (a.shape()[a.ndim() - 2], a.shape()[a.ndim() - 1]);
    let (br, bc) = (b.shape()[b.ndim() - 2], b.shape()[b.ndim() - 1]);
    let (m, k) = if trans_a { (ac, ar) } else { (ar, ac) };
    let (k2, n) = if trans_b { (bc, br) } else { (br, bc) };
    if k != k2 {
        return Err(Error::mismatch(
            "matmul",
            a.shape(),
            b.shape(),
            format!("inner dimensions differ ({k} vs {k2}; transposed: {trans_a}, {trans_b})"),
        ));
    }
    let batch_a: usize = a.shape()[..a.ndim() - 2].iter().product();
    let batch_b: usize = b.shape()[..b.ndim() - 2].iter().product();
    crate::flops::add(2.0 * (batch_a.max(batch_b) * m * n * k) as f64);
    let batch = broadcast_shape(
        "matmul",
        &a.shape()[..a.ndim() - 2],
        &b.shape()[..b.ndim() - 2],
    )?;
    let nb = numel(&batch);
    let a_l = if trans_a {
        MatLayout::row_major(ar, ac).t()
    } else {
        MatLayout::row_major(ar, ac)
    };
    let b_l = if trans_b {
        MatLayout::row_major(br, bc).t()
    } else {
        MatLayout::row_major(br, bc)
    };
    let offsets = |shape: &[usize], mat: usize| -> Vec<usize> {
        let bs = super::elementwise::broadcast_strides(&shape[..shape.len() - 2], &batch);
        let mut v = Vec::with_capacity(nb);
        super::for_each_offset(&batch, &bs, |o| v.push(o * mat));
        if batch.is_empty() {
            v = vec![0];
        }
        v
    };
    let (oa, ob) = (offsets(a.shape(), ar * ac), offsets(b.shape(), br * bc));
    let mut out = vec![T::ZERO; nb * m * n];
    let d_l = MatLayout::row_major(m, n);
    let (ad, bd) = (a.data(), b.data());
    let one = |i: usize, dst: &mut [T], parallel: bool| {
        T::gemm(
            dst,
            d_l,
            &ad[oa[i]..oa[i] + ar * ac],
            a_l,
            &bd[ob[i]..ob[i] + br * bc],
            b_l,
            T::ONE,
            false,
            parallel,
        );
    };
    if m * n > 0 {
        // One level of threading: many small products run in parallel, one big product runs faer's
        // own parallel GEMM.
        let flops = m * n * k;
        if nb > 1 && flops < 1 << 21 {
            out.par_chunks_mut(m * n)
                .enumerate()
                .for_each(|(i, d)| one(i, d, false));
        } else {
            out.chunks_mut(m * n)
                .enumerate()
                .for_each(|(i, d)| one(i, d, true));
        }
    }
    let mut shape = batch;
    shape.extend([m, n]);
    Tensor::from_vec(out, &shape)
}

impl<T: Float> Tensor<T> {
    /// Matrix product with `torch.matmul` semantics for rank ≥ 2 (batch dimensions broadcast); a
    /// 1-D operand is treated as a row (left) or column (right) vector and that dimension removed.
    pub fn matmul(&self, other: &Self) -> Result<Self> {
        match (self.ndim(), other.ndim()) {
            (1, 1) => Ok(
                matmul_t(&self.unsqueeze(0)?, false, &other.unsqueeze(1)?, false)?.reshape(&[])?,
            ),
            (1, _) => {
                let r = matmul_t(&self.unsqueeze(0)?, false, other, false)?;
                let mut s = r.shape().to_vec();
                s.remove(s.len() - 2);
                r.reshape(&s)
            }
            (_, 1) => {
                let r = matmul_t(self, false, &other.unsqueeze(1)?, false)?;
                let mut s = r.shape().to_vec();
                s.pop();
                r.reshape(&s)
            }
            _ => matmul_t(self, false, other, false),
        }
    }
}
