//! The gated activation of a gated convolution (Yu et al.'s free-form inpainting; SRNet-Trans's
//! stage 1): for `x = [N, 2C, …]`, `y[n] = ELU_α(x[n][..C]) ⊙ σ(x[n][C..])` — the feature half
//! through ELU, the gate half through the logistic sigmoid — in one pass over blocks that stay
//! in cache, on the vectorised ELU and sigmoid of [`Float`]. The backward recomputes both from
//! `x` instead of keeping them. The plain reference is the composition of the tensor ops
//! (`narrow`, `elu`, `sigmoid`, `mul`), which the property tests compare with.

use std::mem::MaybeUninit;

use rayon::prelude::*;

use super::simd::dispatch;
use crate::ops::written_vec;
use crate::Float;

/// Elements per block: the block's ELU and sigmoid stay in L1.
const BLOCK: usize = 1024;

/// ELU and sigmoid of one block of the feature and gate halves, into `e` and `s`.
#[inline]
fn activations<T: Float>(f: &[T], g: &[T], alpha: T, e: &mut [T], s: &mut [T]) {
    e.copy_from_slice(f);
    T::elu_in_place(e, alpha);
    s.copy_from_slice(g);
    T::sigmoid_in_place(s);
}

/// The forward: `x` holds `n` images of `2·half` elements (feature half, then gate half); the
/// result `n` images of `half`.
pub fn gated_elu_forward<T: Float>(x: &[T], n: usize, half: usize, alpha: T) -> Vec<T> {
    assert_eq!(x.len(), 2 * n * half, "gated_elu: input length");
    if half == 0 {
        return Vec::new();
    }
    let write = |out: &mut [MaybeUninit<T>]| {
        out.par_chunks_mut(half)
            .zip(x.par_chunks(2 * half))
            .for_each(|(yi, xi)| {
                let (f, g) = xi.split_at(half);
                yi.par_chunks_mut(BLOCK)
                    .zip(f.par_chunks(BLOCK).zip(g.par_chunks(BLOCK)))
                    .for_each(|(yb, (fb, gb))| {
                        let (mut e, mut s) = ([T::ZERO; BLOCK], [T::ZERO; BLOCK]);
                        let (e, s) = (&mut e[..yb.len()], &mut s[..yb.len()]);
                        activations(fb, gb, alpha, e, s);
                        dispatch(
                            #[inline(always)]
                            || {
                                for ((y, &e), &s) in yb.iter_mut().zip(e.iter()).zip(s.iter()) {
                                    y.write(e * s);
                                }
                            },
                        );
                    });
            });
    };
    // SAFETY: the images' chunks cover `out`, and every element of each is written once.
    unsafe { written_vec(n * half, write) }
}

/// The backward: `dy` (`n` images of `half`) to `dx` (`n` images of `2·half`): the feature
/// half gets `dy·σ(g)·ELU′(f)` (`ELU′ = 1` above 0, `ELU(f) + α` at and below), the gate half
/// `dy·ELU(f)·σ(g)·(1 − σ(g))`.
pub fn gated_elu_backward<T: Float>(x: &[T], dy: &[T], n: usize, half: usize, alpha: T) -> Vec<T> {
    assert_eq!(x.len(), 2 * n * half, "gated_elu: input length");
    assert_eq!(dy.len(), n * half, "gated_elu: gradient length");
    if half == 0 {
        return Vec::new();
    }
    let write = |out: &mut [MaybeUninit<T>]| {
        out.par_chunks_mut(2 * half)
            .zip(x.par_chunks(2 * half).zip(dy.par_chunks(half)))
            .for_each(|(dxi, (xi, dyi))| {
                let (f, g) = xi.split_at(half);
                let (df, dg) = dxi.split_at_mut(half);
                df.par_chunks_mut(BLOCK)
                    .zip(dg.par_chunks_mut(BLOCK))
                    .zip(f.par_chunks(BLOCK).zip(g.par_chunks(BLOCK)))
                    .zip(dyi.par_chunks(BLOCK))
                    .for_each(|(((dfb, dgb), (fb, gb)), dyb)| {
                        let (mut e, mut s) = ([T::ZERO; BLOCK], [T::ZERO; BLOCK]);
                        let (e, s) = (&mut e[..dyb.len()], &mut s[..dyb.len()]);
                        activations(fb, gb, alpha, e, s);
                        let m = dyb.len();
                        let (dfb, dgb, fb) = (&mut dfb[..m], &mut dgb[..m], &fb[..m]);
                        // Compiled for the CPU's vectors, so that the slope's select is a blend
                        // rather than a branch on the sign of every feature value.
                        dispatch(
                            #[inline(always)]
                            || {
                                for i in 0..m {
                                    let (e, s, dy) = (e[i], s[i], dyb[i]);
                                    let slope = if fb[i] > T::ZERO { T::ONE } else { e + alpha };
                                    dfb[i].write(dy * s * slope);
                                    dgb[i].write((dy * e) * (s * (T::ONE - s)));
                                }
                            },
                        );
                    });
            });
    };
    // SAFETY: the images' chunks cover `out`, and every element of each half is written once.
    unsafe { written_vec(2 * n * half, write) }
}
