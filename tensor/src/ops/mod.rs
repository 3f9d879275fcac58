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

/// Elements per parallel task of [`par_map`], [`par_zip`] and [`par_zip3`].
const CHUNK: usize = 16 << 10;

/// `f(i, out)` for consecutive chunks `out` of an uninitialised `Vec` of `len` elements, in
/// parallel for large `len`, where `i` is the chunk's first index; `f` must write every element.
/// The chunks are plain `&mut` slices, so the loops inside `f` vectorise (rayon's `collect` writes
/// through its consumer one element at a time instead).
fn fill_chunks<U: Send>(
    len: usize,
    f: impl Fn(usize, &mut [std::mem::MaybeUninit<U>]) + Sync + Send,
) -> Vec<U> {
    // SAFETY: every chunk is written in full by the callers below, which zip it with input
    // slices of the same length.
    unsafe {
        written_vec(len, |spare| {
            if len >= PAR_THRESHOLD {
                spare
                    .par_chunks_mut(CHUNK)
                    .enumerate()
                    .for_each(|(c, o)| f(c * CHUNK, o));
            } else {
                f(0, spare);
            }
        })
    }
}

/// A `Vec` of `len` elements that `write` fills, without clearing the memory first.
///
/// `vec![T::ZERO; len]` writes every byte once before the kernel writes it again: for the
/// activations of a training step (a GiB and more) that memset is a pass over memory of its own,
/// on the allocating thread. Kernels that overwrite their whole output allocate it here instead.
///
/// # Safety
/// `write` must initialise all `len` elements of the slice it is given (through
/// `MaybeUninit::write` or a raw pointer); none may be read before it is written.
pub unsafe fn written_vec<U>(
    len: usize,
    write: impl FnOnce(&mut [std::mem::MaybeUninit<U>]),
) -> Vec<U> {
    let mut out: Vec<U> = Vec::with_capacity(len);
    write(&mut out.spare_capacity_mut()[..len]);
    // SAFETY: the caller guarantees that `write` initialised all `len` elements.
    unsafe { out.set_len(len) };
    out
}

/// `slice` viewed as possibly uninitialised memory, for kernels that write their output through
/// `MaybeUninit` (so that [`written_vec`] can hand them a fresh allocation).
///
/// # Safety
/// Only initialised values may be written through the view (`MaybeUninit::write`, or a raw copy
/// of initialised data): `slice` must stay initialised.
pub(crate) unsafe fn as_uninit_mut<T>(slice: &mut [T]) -> &mut [std::mem::MaybeUninit<T>] {
    // SAFETY: `MaybeUninit<T>` has the layout of `T`; the caller keeps the contents initialised.
    unsafe { &mut *(slice as *mut [T] as *mut [std::mem::MaybeUninit<T>]) }
}

/// Copies `src` into `dst` (equal lengths), initialising it.
pub(crate) fn write_copy<T: Copy>(dst: &mut [std::mem::MaybeUninit<T>], src: &[T]) {
    assert_eq!(dst.len(), src.len(), "write_copy: lengths");
    for (d, &v) in dst.iter_mut().zip(src) {
        d.write(v);
    }
}

/// `src.map(f)` into a new `Vec`, in parallel for large inputs.
///
/// Let `f` capture what it needs by value (`move |v| v * s`): a captured reference is reloaded
/// for every element, and the loop then neither vectorises nor avoids its branches.
pub fn par_map<T: Float, U: Send>(src: &[T], f: impl Fn(T) -> U + Sync + Send) -> Vec<U> {
    fill_chunks(src.len(), |i, out| {
        let s = &src[i..i + out.len()];
        for (o, &v) in out.iter_mut().zip(s) {
            o.write(f(v));
        }
    })
}

/// `src` copied into a new `Vec` chunk by chunk, each chunk then transformed in place by `f`
/// while it is in cache, in parallel for large inputs: the way to run an in-place slice kernel
/// (the vector `exp`) as a map.
pub(crate) fn par_copy_apply<T: Float>(src: &[T], f: impl Fn(&mut [T]) + Sync + Send) -> Vec<T> {
    fill_chunks(src.len(), |i, out| {
        write_copy(out, &src[i..i + out.len()]);
        // SAFETY: `write_copy` initialised every element of `out`, and `MaybeUninit<T>` has the
        // layout of `T`.
        let out = unsafe { &mut *(out as *mut [std::mem::MaybeUninit<T>] as *mut [T]) };
        f(out);
    })
}

/// `a.zip(b).map(f)` into a new `Vec`, in parallel for large inputs (capture by value, as for
/// [`par_map`]).
pub fn par_zip<T: Float>(a: &[T], b: &[T], f: impl Fn(T, T) -> T + Sync + Send) -> Vec<T> {
    assert_eq!(a.len(), b.len(), "par_zip: operand lengths");
    fill_chunks(a.len(), |i, out| {
        let n = out.len();
        let (a, b) = (&a[i..i + n], &b[i..i + n]);
        for ((o, &x), &y) in out.iter_mut().zip(a).zip(b) {
            o.write(f(x, y));
        }
    })
}

/// `f(a[i], b[i], c[i])` for every `i` into a new `Vec`, in parallel for large inputs (the shape of
/// a pointwise backward: gradient, input, output; capture by value, as for [`par_map`]).
pub fn par_zip3<T: Float>(
    a: &[T],
    b: &[T],
    c: &[T],
    f: impl Fn(T, T, T) -> T + Sync + Send,
) -> Vec<T> {
    assert!(
        a.len() == b.len() && b.len() == c.len(),
        "par_zip3: operand lengths"
    );
    fill_chunks(a.len(), |i, out| {
        let n = out.len();
        let (a, b, c) = (&a[i..i + n], &b[i..i + n], &c[i..i + n]);
        for (((o, &x), &y), &z) in out.iter_mut().zip(a).zip(b).zip(c) {
            o.write(f(x, y, z));
        }
    })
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
