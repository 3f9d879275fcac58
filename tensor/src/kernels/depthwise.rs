//! Direct depthwise convolution (`groups == C_in`, one input channel per group, channel
//! multiplier `m = C_out / groups`), forward and backward, without GEMM.
//!
//! Output channel `co = g·m + j` reads input channel `g` only. Each kernel works on whole planes:
//! for every output row and kernel tap the valid output-column range is computed once, and the
//! multiply-add over that range is a contiguous loop (contiguous on the input too at stride 1) that
//! LLVM vectorises; [`super::simd::dispatch`] compiles the plane loops for the widest instruction set
//! of the CPU. Work is parallel over planes, so every task writes only its own plane.

use rayon::prelude::*;

use super::conv::{Activation, ConvPlan};
use super::im2col::{input_row, valid_range};
use super::simd::dispatch;
use crate::Float;

/// `y[i] += a · x[i]`.
#[inline(always)]
fn axpy<T: Float>(y: &mut [T], x: &[T], a: T) {
    for (d, &v) in y.iter_mut().zip(x) {
        *d += a * v;
    }
}

/// `y[i] += a · x[i·stride]`.
#[inline(always)]
fn axpy_strided<T: Float>(y: &mut [T], x: &[T], stride: usize, a: T) {
    for (d, &v) in y.iter_mut().zip(x.iter().step_by(stride)) {
        *d += a * v;
    }
}

/// `y[i·stride] += a · x[i]`.
#[inline(always)]
fn scatter_axpy<T: Float>(y: &mut [T], x: &[T], stride: usize, a: T) {
    for (d, &v) in y.iter_mut().step_by(stride).zip(x) {
        *d += a * v;
    }
}

/// `acc[i] += a[i] · b[i·stride]`.
#[inline(always)]
fn mul_acc<T: Float>(acc: &mut [T], a: &[T], b: &[T], stride: usize) {
    if stride == 1 {
        for ((d, &u), &v) in acc.iter_mut().zip(a).zip(b) {
            *d += u * v;
        }
    } else {
        for ((d, &u), &v) in acc.iter_mut().zip(a).zip(b.iter().step_by(stride)) {
            *d += u * v;
        }
    }
}

/// For kernel column `kx`: the valid output columns `lo..hi` and the input column `start` read
/// by output column `lo` (input column `iw = ow·sw + kx·dw - pl`). Computed once per call, so the
/// plane loops do no integer division.
#[derive(Clone, Copy, Debug)]
struct ColTap {
    lo: usize,
    hi: usize,
    start: usize,
}

fn col_taps(p: &ConvPlan) -> Vec<ColTap> {
    (0..p.kw)
        .map(|kx| {
            let off = (kx * p.dw) as isize - p.pl as isize;
            let (lo, hi) = valid_range(p.wo, p.w, p.sw, off);
            let start = if lo < hi {
                ((lo * p.sw) as isize + off) as usize
            } else {
                0
            };
            ColTap { lo, hi, start }
        })
        .collect()
}

/// Adds one output plane's convolution of input plane `xp` with taps `wk` into `yp`.
#[inline(always)]
fn forward_plane<T: Float>(p: &ConvPlan, taps: &[ColTap], xp: &[T], wk: &[T], yp: &mut [T]) {
    for oh in 0..p.ho {
        let yr = &mut yp[oh * p.wo..][..p.wo];
        for ky in 0..p.kh {
            let Some(ih) = input_row(p, oh, ky) else {
                continue;
            };
            let xr = &xp[ih * p.w..][..p.w];
            for (kx, &ColTap { lo, hi, start }) in taps.iter().enumerate() {
                if lo >= hi {
                    continue;
                }
                let wv = wk[ky * p.kw + kx];
                if p.sw == 1 {
                    axpy(&mut yr[lo..hi], &xr[start..start + (hi - lo)], wv);
                } else {
                    axpy_strided(&mut yr[lo..hi], &xr[start..], p.sw, wv);
                }
            }
        }
    }
}

/// Adds the input gradient of one output plane (`dyp`, taps `wk`) into input plane `dxp`.
#[inline(always)]
fn backward_input_plane<T: Float>(
    p: &ConvPlan,
    taps: &[ColTap],
    dyp: &[T],
    wk: &[T],
    dxp: &mut [T],
) {
    for oh in 0..p.ho {
        let dyr = &dyp[oh * p.wo..][..p.wo];
        for ky in 0..p.kh {
            let Some(ih) = input_row(p, oh, ky) else {
                continue;
            };
            let dxr = &mut dxp[ih * p.w..][..p.w];
            for (kx, &ColTap { lo, hi, start }) in taps.iter().enumerate() {
                if lo >= hi {
                    continue;
                }
                let wv = wk[ky * p.kw + kx];
                if p.sw == 1 {
                    axpy(&mut dxr[start..start + (hi - lo)], &dyr[lo..hi], wv);
                } else {
                    scatter_axpy(&mut dxr[start..], &dyr[lo..hi], p.sw, wv);
                }
            }
        }
    }
}

/// Accumulates, per tap `t`, the products `dy[oh][ow] · x[ih][iw]` into `acc[t·wo + ow]`.
#[inline(always)]
fn backward_weight_plane<T: Float>(
    p: &ConvPlan,
    taps: &[ColTap],
    xp: &[T],
    dyp: &[T],
    acc: &mut [T],
) {
    for oh in 0..p.ho {
        let dyr = &dyp[oh * p.wo..][..p.wo];
        for ky in 0..p.kh {
            let Some(ih) = input_row(p, oh, ky) else {
                continue;
            };
            let xr = &xp[ih * p.w..][..p.w];
            for (kx, &ColTap { lo, hi, start }) in taps.iter().enumerate() {
                if lo >= hi {
                    continue;
                }
                let a = &mut acc[(ky * p.kw + kx) * p.wo..][..p.wo];
                mul_acc(&mut a[lo..hi], &dyr[lo..hi], &xr[start..], p.sw);
            }
        }
    }
}

/// Depthwise forward: `y[n][co] = bias[co] + x[n][co / m] ⋆ w[co]`, then `act`.
pub(crate) fn forward<T: Float>(
    p: &ConvPlan,
    x: &[T],
    w: &[T],
    bias: Option<&[T]>,
    act: Activation,
) -> Vec<T> {
    let (c_out, m, hw, howo, taps) = (p.c_out(), p.cog, p.hw(), p.howo(), p.kh * p.kw);
    let ct = col_taps(p);
    let mut y = vec![T::ZERO; p.n * c_out * howo];
    y.par_chunks_mut(howo.max(1))
        .enumerate()
        .for_each(|(i, yp)| {
            let (ni, co) = (i / c_out, i % c_out);
            let g = co / m;
            let xp = &x[(ni * p.groups + g) * hw..][..hw];
            let wk = &w[co * taps..][..taps];
            if let Some(b) = bias {
                yp.fill(b[co]);
            }
            dispatch(
                #[inline(always)]
                || forward_plane(p, &ct, xp, wk, yp),
            );
            act.apply(yp);
        });
    y
}

/// Depthwise input gradient: `dx[n][g] = Σ_j w[g·m + j] ⋆ᵀ dy[n][g·m + j]`.
pub(crate) fn backward_input<T: Float>(p: &ConvPlan, dy: &[T], w: &[T]) -> Vec<T> {
    let (c_out, m, hw, howo, taps) = (p.c_out(), p.cog, p.hw(), p.howo(), p.kh * p.kw);
    let ct = col_taps(p);
    let mut dx = vec![T::ZERO; p.n * p.groups * hw];
    dx.par_chunks_mut(hw.max(1))
        .enumerate()
        .for_each(|(i, dxp)| {
            let (ni, g) = (i / p.groups, i % p.groups);
            for j in 0..m {
                let co = g * m + j;
                let dyp = &dy[(ni * c_out + co) * howo..][..howo];
                let wk = &w[co * taps..][..taps];
                dispatch(
                    #[inline(always)]
                    || backward_input_plane(p, &ct, dyp, wk, dxp),
                );
            }
        });
    dx
}

/// Depthwise weight gradient: `dw[co][ky][kx] = Σ_n Σ_(oh,ow) dy[n][co][oh][ow] · x[n][co/m][ih][iw]`.
pub(crate) fn backward_weight<T: Float>(p: &ConvPlan, x: &[T], dy: &[T]) -> Vec<T> {
    let (c_out, m, hw, howo, taps) = (p.c_out(), p.cog, p.hw(), p.howo(), p.kh * p.kw);
    let ct = col_taps(p);
    let mut dw = vec![T::ZERO; c_out * taps];
    dw.par_chunks_mut(taps).enumerate().for_each(|(co, dwc)| {
        let g = co / m;
        let mut acc = vec![T::ZERO; taps * p.wo];
        for ni in 0..p.n {
            let xp = &x[(ni * p.groups + g) * hw..][..hw];
            let dyp = &dy[(ni * c_out + co) * howo..][..howo];
            dispatch(
                #[inline(always)]
                || backward_weight_plane(p, &ct, xp, dyp, &mut acc),
            );
        }
        for (t, d) in dwc.iter_mut().enumerate() {
            *d = acc[t * p.wo..][..p.wo].iter().fold(T::ZERO, |a, &b| a + b);
        }
    });
    dw
}
