//! Tensor ops: elementwise with broadcasting, movement, reductions, indexing and matmul.
//!
//! Each file holds one family; the kernels of convolution, pooling and interpolation live in
//! [`crate::kernels`] and are wrapped as tensor methods in [`nn`].

pub mod elementwise;
pub mod index;
pub mod matmul;
pub mod movement;
pub mod nn;
pub mod reduce;

use rayon::prelude::*;

use crate::Float;

/// Below this many elements an elementwise op runs on one thread (rayon's overhead dominates).
pub const PAR_THRESHOLD: usize = 1 << 15;

/// `src.map(f)` into a new `Vec`, in parallel for large inputs.
pub fn par_map<T: Float, U: Send>(src: &[T], f: impl Fn(T) -> U + Sync + Send) -> Vec<U> {
    if src.len() >= PAR_THRESHOLD {
        src.par_iter().with_min_len(4096).map(|&v| f(v)).collect()
    } else {
        src.iter().map(|&v| f(v)).collect()
    }
}

/// `a.zip(b).map(f)` into a new `Vec`, in parallel for large inputs.
pub fn par_zip<T: Float>(a: &[T], b: &[T], f: impl Fn(T, T) -> T + Sync + Send) -> Vec<T> {
    debug_assert_eq!(a.len(), b.len());
    if a.len() >= PAR_THRESHOLD {
        a.par_iter()
            .zip(b.par_iter())
            .with_min_len(4096)
            .map(|(&x, &y)| f(x, y))
            .collect()
    } else {
        a.iter().zip(b).map(|(&x, &y)| f(x, y)).collect()
    }
}

/// `f(a[i], b[i], c[i])` for every `i` into a new `Vec`, in parallel for large inputs (the shape of
/// a pointwise backward: gradient, input, output).
pub fn par_zip3<T: Float>(
    a: &[T],
    b: &[T],
    c: &[T],
    f: impl Fn(T, T, T) -> T + Sync + Send,
) -> Vec<T> {
    debug_assert!(a.len() == b.len() && b.len() == c.len());
    if a.len() >= PAR_THRESHOLD {
        a.par_iter()
            .zip(b.par_iter())
            .zip(c.par_iter())
            .with_min_len(4096)
            .map(|((&x, &y), &z)| f(x, y, z))
            .collect()
    } else {
        a.iter()
            .zip(b)
            .zip(c)
            .map(|((&x, &y), &z)| f(x, y, z))
            .collect()
    }
}

/// Calls `f(offset)` for each index of `shape` in row-major order, where offset = Σ index·strides.
/// With broadcast strides (0 along expanded dims) or permuted strides this reads any strided view.
pub fn for_each_offset(shape: &[usize], st: &[usize], mut f: impl FnMut(usize)) {
    if shape.contains(&0) {
        return;
    }
    let nd = shape.len();
    if nd == 0 {
        f(0);
        return;
    }
    let mut idx = vec![0usize; nd];
    let mut off = 0usize;
    let (inner, inner_st) = (shape[nd - 1], st[nd - 1]);
    loop {
        for i in 0..inner {
            f(off + i * inner_st);
        }
        let mut d = nd - 1;
        loop {
            if d == 0 {
                return;
            }
            d -= 1;
            idx[d] += 1;
            off += st[d];
            if idx[d] < shape[d] {
                break;
            }
            off -= st[d] * shape[d];
            idx[d] = 0;
        }
    }
}
