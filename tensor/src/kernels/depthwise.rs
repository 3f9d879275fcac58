//! Direct depthwise convolution (`groups == C_in`, one input channel per group, channel
//! multiplier `m = C_out / groups`), forward and backward, without GEMM.
//!
//! Output channel `co = g·m + j` reads input channel `g` only.
//!
//! **Channel-blocked kernels** (vectorised across channels, as oneDNN's nChw16c depthwise): a
//! task packs one image's block of `L` channels (`L` = 64 bytes of `T`: 16 f32 / 8 f64) into a
//! zero-padded channel-last scratch `[Hp][Wp][L]`, computes `acc[L] += w[ky][kx][L] · in[..][L]`
//! for several output pixels at a time, and transposes the result back to NCHW row by row. For a
//! multiplier `m > 1` the packing expands the input channels (`oc` reads `oc / m`), so all blocks
//! run over the `C_out` output channels; the last block is partial (its extra lanes are
//! computed and dropped). With AVX2 (or AVX-512) the f32 packing and unpacking use 8×8 register
//! transposes.
//!
//! Which path runs:
//! * forward: the NCHW row kernel of [`super::depthwise_rows`] (any stride, dilation, padding,
//!   multiplier), which needs no repacking;
//! * input gradient: a forward of `dy` with the flipped kernel and padding `d·(k-1) - p` when
//!   the stride is 1 and `p ≤ d·(k-1)` on both axes — on the row kernel for `m = 1`, on the
//!   blocked forward kernel for `m > 1` (one plane per output channel, summed over each input
//!   channel's `m` planes); otherwise (stride > 1, or larger padding) the direct per-plane
//!   scatter kernel `backward_input_direct`;
//! * weight gradient: always the blocked kernel, parallel over channel blocks, each task looping
//!   over the batch; with fewer blocks than threads the batch is split as well and the partial
//!   sums of each block are added at the end.
//!
//! The plane loops run under [`super::simd::dispatch`], compiled for the widest instruction set
//! of the CPU. Forward and input-gradient tasks are `(image, channel block)` pairs.

use std::mem::MaybeUninit;

use rayon::prelude::*;

use super::conv::{Activation, ConvPlan};
use super::im2col::{input_row, valid_range, with_scratch};
use super::simd::{dispatch, lanes};
use crate::Float;

/// `y[i] += a · x[i]`.
#[inline(always)]
fn axpy<T: Float>(y: &mut [T], x: &[T], a: T) {
    for (d, &v) in y.iter_mut().zip(x) {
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

/// Direct (scatter) depthwise input gradient: `dx[n][g] = Σ_j w[g·m + j] ⋆ᵀ dy[n][g·m + j]`,
/// parallel over input planes. Used when the gradient is not a stride-1 forward conv.
fn backward_input_direct<T: Float>(p: &ConvPlan, dy: &[T], w: &[T]) -> Vec<T> {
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

// ---------------------------------------------------------------------------------------------
// Channel-blocked kernels.
//
// A task takes one image and one block of `L` channels (`L` = 64 bytes of `T`: 16 f32 or 8 f64,
// one AVX-512 register). It repacks the block's input planes into a zero-padded, channel-last
// scratch `[Hp][Wp][L]` (borders written once per thread, so the inner loops have no bounds
// logic), and every output pixel is then `acc[L] += w[ky][kx][L] · in[ih][iw][L]` over the taps:
// fixed-size lane loops that LLVM turns into full-width vector multiply-adds under
// [`dispatch`]. `R` output pixels along a row are computed together so each weight vector is
// loaded once per `R` pixels. Results are transposed back to NCHW one output row at a time.
// Channels past the last full block are lanes whose results are dropped.
// ---------------------------------------------------------------------------------------------

/// True when the AVX2 transposes may run (the CPU has AVX2 and `FATHOM_SIMD` is not
/// `portable`).
#[inline]
fn avx2_enabled() -> bool {
    super::simd::level() != super::simd::SimdLevel::Portable
}

/// Padded scratch extent of a plan: `(Hp, Wp)`, enough for every `ih + pt`, `iw + pl` that any
/// output pixel reads, and for the whole input plane.
fn padded_hw(p: &ConvPlan) -> (usize, usize) {
    let hp = (p.h + p.pt).max((p.ho - 1) * p.sh + (p.kh - 1) * p.dh + 1);
    let wp = (p.w + p.pl).max((p.wo - 1) * p.sw + (p.kw - 1) * p.dw + 1);
    (hp, wp)
}

/// Copies up to `L` planes (`planes[l]`, each `h × w`) into the channel-last scratch `dst`
/// (`[hp][wp][L]`) at offset `(pt, pl)`. Lanes past `planes.len()` and the borders are untouched.
#[inline(always)]
fn pack_block<T: Float, const L: usize>(
    planes: &[&[T]],
    h: usize,
    w: usize,
    pt: usize,
    pl: usize,
    wp: usize,
    dst: &mut [T],
) {
    #[cfg(target_arch = "x86_64")]
    if L == 16 && std::mem::size_of::<T>() == 4 && avx2_enabled() {
        // SAFETY: T is f32 (the only 4-byte Float; `pack` reinterprets it as f32), AVX2
        // was detected, and `pack` checks the lengths.
        unsafe { avx2::pack(planes, h, w, pt, pl, wp, dst) };
        return;
    }
    for ih in 0..h {
        let drow = &mut dst[((ih + pt) * wp + pl) * L..][..w * L];
        for (l, src) in planes.iter().enumerate() {
            let srow = &src[ih * w..][..w];
            for (d, &v) in drow.chunks_exact_mut(L).zip(srow) {
                d[l] = v;
            }
        }
    }
}

/// Writes lane `l` of the channel-last row `row` (`[wo][L]`) into `out[l]` at `off`.
#[inline(always)]
fn unpack_row<T: Float, const L: usize>(row: &[T], out: &mut [&mut [T]], off: usize, wo: usize) {
    #[cfg(target_arch = "x86_64")]
    if L == 16 && std::mem::size_of::<T>() == 4 && avx2_enabled() {
        // SAFETY: as in `pack_block`.
        unsafe { avx2::unpack(row, out, off, wo) };
        return;
    }
    for (l, o) in out.iter_mut().enumerate() {
        let o = &mut o[off..][..wo];
        for (d, s) in o.iter_mut().zip(row.chunks_exact(L)) {
            *d = s[l];
        }
    }
}

/// `R` consecutive output pixels `ow0..ow0+R` of padded output row `oh` into `orow`.
#[inline(always)]
#[allow(clippy::too_many_arguments)]
fn fwd_pixels<T: Float, const L: usize, const R: usize>(
    p: &ConvPlan,
    wp: usize,
    xb: &[T],
    wb: &[T],
    bias: &[T; L],
    oh: usize,
    ow0: usize,
    orow: &mut [T],
) {
    let mut acc = [*bias; R];
    for ky in 0..p.kh {
        let xr = &xb[(oh * p.sh + ky * p.dh) * wp * L..][..wp * L];
        for kx in 0..p.kw {
            let wv: &[T; L] = wb[(ky * p.kw + kx) * L..][..L].try_into().unwrap();
            for (r, a) in acc.iter_mut().enumerate() {
                let xi: &[T; L] = xr[((ow0 + r) * p.sw + kx * p.dw) * L..][..L]
                    .try_into()
                    .unwrap();
                for l in 0..L {
                    a[l] += wv[l] * xi[l];
                }
            }
        }
    }
    for (r, a) in acc.iter().enumerate() {
        orow[(ow0 + r) * L..][..L].copy_from_slice(a);
    }
}

/// One output row of a channel block.
#[inline(always)]
fn fwd_row<T: Float, const L: usize, const R: usize>(
    p: &ConvPlan,
    wp: usize,
    xb: &[T],
    wb: &[T],
    bias: &[T; L],
    oh: usize,
    orow: &mut [T],
) {
    let mut ow = 0;
    while ow + R <= p.wo {
        fwd_pixels::<T, L, R>(p, wp, xb, wb, bias, oh, ow, orow);
        ow += R;
    }
    // The remainder in one pass with as many accumulators as pixels (a one-pixel loop would be
    // bound by the latency of its single add chain).
    macro_rules! tail {
        ($($k:literal)*) => {
            match p.wo - ow {
                $($k => fwd_pixels::<T, L, $k>(p, wp, xb, wb, bias, oh, ow, orow),)*
                _ => {
                    for o in ow..p.wo {
                        fwd_pixels::<T, L, 1>(p, wp, xb, wb, bias, oh, o, orow);
                    }
                }
            }
        };
    }
    if R > 4 {
        tail!(0 1 2 3 4 5 6 7);
    } else {
        tail!(0 1 2 3);
    }
}

/// Zeroes the border of the padded channel-last block `xb` (`[hp][wp][L]`) around the interior
/// rows `pt..pt+h` and columns `pl..pl+w`; with `all`, the whole block.
#[inline(always)]
#[allow(clippy::too_many_arguments)]
fn clear_border<T: Float, const L: usize>(
    xb: &mut [T],
    hp: usize,
    wp: usize,
    h: usize,
    w: usize,
    pt: usize,
    pl: usize,
    all: bool,
) {
    if all {
        xb.iter_mut().for_each(|v| *v = T::ZERO);
        return;
    }
    let row = wp * L;
    xb[..pt * row].iter_mut().for_each(|v| *v = T::ZERO);
    xb[((pt + h) * row).min(hp * row)..hp * row]
        .iter_mut()
        .for_each(|v| *v = T::ZERO);
    for r in pt..(pt + h).min(hp) {
        let rr = &mut xb[r * row..][..row];
        rr[..pl * L].iter_mut().for_each(|v| *v = T::ZERO);
        rr[((pl + w) * L).min(row)..]
            .iter_mut()
            .for_each(|v| *v = T::ZERO);
    }
}

/// Blocked forward over `c` channels: output channel `oc` of image `ni` is
/// `bias[oc] + src[ni][src_ch(oc)] ⋆ w[oc]` (`w` flipped spatially when `flip`), written into
/// `y` (`N × c × ho × wo`, every element overwritten).
///
/// The padded input block and the output row live in the per-thread scratch of
/// [`with_scratch`] (reused across calls, so a steady-state call allocates no large buffers);
/// its border is cleared for every task.
#[allow(clippy::too_many_arguments)]
fn blocked_forward<T: Float, const L: usize, const R: usize>(
    p: &ConvPlan,
    c: usize,
    src: &[T],
    src_c: usize,
    src_ch: impl Fn(usize) -> usize + Sync,
    w: &[T],
    flip: bool,
    bias: Option<&[T]>,
    act: Activation,
    y: &mut [T],
) {
    let (hw, howo, taps) = (p.hw(), p.howo(), p.kh * p.kw);
    let cb = c.div_ceil(L);
    let (hp, wp) = padded_hw(p);
    // Weights and bias, channel-last per block: wb[b][tap][l], bb[b][l].
    let mut wb = vec![T::ZERO; cb * taps * L];
    let mut bb = vec![[T::ZERO; L]; cb];
    for oc in 0..c {
        let (b, l) = (oc / L, oc % L);
        for t in 0..taps {
            let st = if flip { taps - 1 - t } else { t };
            wb[(b * taps + t) * L + l] = w[oc * taps + st];
        }
        if let Some(bs) = bias {
            bb[b][l] = bs[oc];
        }
    }
    assert_eq!(y.len(), p.n * c * howo, "depthwise forward: output length");
    let xlen = hp * wp * L;
    y.par_chunks_mut((c * howo).max(1))
        .enumerate()
        .flat_map(|(ni, yi)| {
            yi.par_chunks_mut((L * howo).max(1))
                .enumerate()
                .map(move |(b, yb)| (ni, b, yb))
        })
        .for_each(|(ni, b, yb)| {
            let lc = (c - b * L).min(L);
            let planes: Vec<&[T]> = (0..lc)
                .map(|l| &src[(ni * src_c + src_ch(b * L + l)) * hw..][..hw])
                .collect();
            let mut outs: Vec<&mut [T]> = yb.chunks_mut(howo).collect();
            let wk = &wb[b * taps * L..][..taps * L];
            let bk = &bb[b];
            with_scratch(xlen + p.wo * L, |buf: &mut [T]| {
                let (xb, row) = buf.split_at_mut(xlen);
                dispatch(
                    #[inline(always)]
                    || {
                        clear_border::<T, L>(xb, hp, wp, p.h, p.w, p.pt, p.pl, lc < L);
                        pack_block::<T, L>(&planes, p.h, p.w, p.pt, p.pl, wp, xb);
                        for oh in 0..p.ho {
                            fwd_row::<T, L, R>(p, wp, xb, wk, bk, oh, row);
                            act.apply(row);
                            unpack_row::<T, L>(row, &mut outs, oh * p.wo, p.wo);
                        }
                    },
                );
            });
        });
}

/// Runs `blocked_forward` with the lane count of `T` and the row blocking of the SIMD level.
#[allow(clippy::too_many_arguments)]
fn blocked_forward_any<T: Float>(
    p: &ConvPlan,
    c: usize,
    src: &[T],
    src_c: usize,
    src_ch: impl Fn(usize) -> usize + Sync,
    w: &[T],
    flip: bool,
    bias: Option<&[T]>,
    act: Activation,
    y: &mut [T],
) {
    // 8 accumulators fill half of AVX-512's 32 registers; with 16 registers (AVX2, two per
    // 64-byte block) 4 pixels leave room for the weights and inputs.
    let wide = super::simd::level() == super::simd::SimdLevel::Avx512;
    match (lanes::<T>(), wide) {
        (16, true) => blocked_forward::<T, 16, 8>(p, c, src, src_c, src_ch, w, flip, bias, act, y),
        (16, false) => blocked_forward::<T, 16, 4>(p, c, src, src_c, src_ch, w, flip, bias, act, y),
        (8, true) => blocked_forward::<T, 8, 8>(p, c, src, src_c, src_ch, w, flip, bias, act, y),
        _ => blocked_forward::<T, 8, 4>(p, c, src, src_c, src_ch, w, flip, bias, act, y),
    }
}

/// Blocked weight gradient over the `c_out` (virtual input) channels: a task owns one channel
/// block and loops over the batch, accumulating `dw[tap][L] += Σ dy[oh][ow][L] · x[ih][iw][L]`.
fn blocked_backward_weight<T: Float, const L: usize>(p: &ConvPlan, x: &[T], dy: &[T]) -> Vec<T> {
    let (c, m, hw, howo, taps) = (p.c_out(), p.cog, p.hw(), p.howo(), p.kh * p.kw);
    let cb = c.div_ceil(L);
    let (hp, wp) = padded_hw(p);
    // With fewer channel blocks than threads, the batch of each block is split too; the
    // partial sums of a block's splits are added afterwards (in split order, so the result does
    // not depend on scheduling).
    let threads = rayon::current_num_threads().max(1);
    let splits = if cb >= threads {
        1
    } else {
        threads.div_ceil(cb).min(p.n)
    };
    let mut parts = vec![T::ZERO; cb * splits * taps * L];
    parts.par_chunks_mut(taps * L).enumerate().for_each_init(
        || (vec![T::ZERO; hp * wp * L], vec![T::ZERO; howo.max(1) * L]),
        |(xb, db), (task, acc)| {
            let (b, sp) = (task / splits, task % splits);
            let lc = (c - b * L).min(L);
            for ni in sp * p.n / splits..(sp + 1) * p.n / splits {
                let xs: Vec<&[T]> = (0..lc)
                    .map(|l| &x[(ni * p.groups + (b * L + l) / m) * hw..][..hw])
                    .collect();
                let ds: Vec<&[T]> = (0..lc)
                    .map(|l| &dy[(ni * c + b * L + l) * howo..][..howo])
                    .collect();
                dispatch(
                    #[inline(always)]
                    || {
                        pack_block::<T, L>(&xs, p.h, p.w, p.pt, p.pl, wp, xb);
                        pack_block::<T, L>(&ds, p.ho, p.wo, 0, 0, p.wo, db);
                        bw_block::<T, L>(p, wp, xb, db, acc);
                    },
                );
            }
        },
    );
    let mut dwb = vec![T::ZERO; cb * taps * L];
    for (b, d) in dwb.chunks_mut(taps * L).enumerate() {
        for part in parts[b * splits * taps * L..][..splits * taps * L].chunks(taps * L) {
            d.iter_mut().zip(part).for_each(|(a, &v)| *a += v);
        }
    }
    let mut dw = vec![T::ZERO; c * taps];
    for oc in 0..c {
        let (b, l) = (oc / L, oc % L);
        for t in 0..taps {
            dw[oc * taps + t] = dwb[(b * taps + t) * L + l];
        }
    }
    dw
}

/// `a + b · c` lane-wise (`b`, `c` of length `L`); by value so the accumulators stay in registers.
#[inline(always)]
fn madd<T: Float, const L: usize>(a: [T; L], b: &[T], c: &[T]) -> [T; L] {
    let b: &[T; L] = b.try_into().unwrap();
    let c: &[T; L] = c.try_into().unwrap();
    std::array::from_fn(|l| a[l] + b[l] * c[l])
}

/// Adds one image's weight gradient of a channel block into `acc` (`[tap][L]`).
#[inline(always)]
fn bw_block<T: Float, const L: usize>(p: &ConvPlan, wp: usize, xb: &[T], db: &[T], acc: &mut [T]) {
    let st = p.sw * L;
    for ky in 0..p.kh {
        for kx in 0..p.kw {
            // Four independent partial sums break the add dependency chain.
            let z = [T::ZERO; L];
            let (mut s0, mut s1, mut s2, mut s3) = (z, z, z, z);
            for oh in 0..p.ho {
                let xr = &xb[((oh * p.sh + ky * p.dh) * wp + kx * p.dw) * L..];
                let dr = &db[oh * p.wo * L..][..p.wo * L];
                let mut ow = 0;
                while ow + 4 <= p.wo {
                    let (d, x) = (&dr[ow * L..], &xr[ow * st..]);
                    s0 = madd(s0, &d[..L], &x[..L]);
                    s1 = madd(s1, &d[L..2 * L], &x[st..st + L]);
                    s2 = madd(s2, &d[2 * L..3 * L], &x[2 * st..2 * st + L]);
                    s3 = madd(s3, &d[3 * L..4 * L], &x[3 * st..3 * st + L]);
                    ow += 4;
                }
                while ow < p.wo {
                    s0 = madd(s0, &dr[ow * L..][..L], &xr[ow * st..][..L]);
                    ow += 1;
                }
            }
            let a = &mut acc[(ky * p.kw + kx) * L..][..L];
            for l in 0..L {
                a[l] += (s0[l] + s1[l]) + (s2[l] + s3[l]);
            }
        }
    }
}

/// Depthwise forward: `y[n][co] = bias[co] + x[n][co / m] ⋆ w[co]`, then `act`, on the NCHW
/// row kernel ([`super::depthwise_rows`]).
pub(crate) fn forward<T: Float>(
    p: &ConvPlan,
    x: &[T],
    w: &[T],
    bias: Option<&[T]>,
    act: Activation,
) -> Vec<T> {
    // SAFETY: the row kernel writes every output element (every plane, every row of `wo`).
    unsafe {
        crate::ops::written_vec(p.n * p.c_out() * p.howo(), |y| {
            forward_uninit(p, x, w, bias, act, y)
        })
    }
}

/// [`forward`] into a caller-provided output `y` (`N × C_out × Ho × Wo`), every element of which
/// is written and none read.
pub(crate) fn forward_uninit<T: Float>(
    p: &ConvPlan,
    x: &[T],
    w: &[T],
    bias: Option<&[T]>,
    act: Activation,
    y: &mut [MaybeUninit<T>],
) {
    super::depthwise_rows::forward_uninit(p, x, w, bias, act, y)
}

/// Depthwise input gradient: `dx[n][g] = Σ_j w[g·m + j] ⋆ᵀ dy[n][g·m + j]`.
///
/// Rule: at stride 1 with padding within the dilated kernel extent (`pt ≤ dh·(kh-1)`,
/// `pl ≤ dw·(kw-1)`) the gradient is a stride-1 depthwise forward of `dy` with the spatially
/// flipped kernel and padding `d·(k-1) - p`: for a multiplier `m = 1` on the NCHW row kernel
/// ([`super::depthwise_rows`]), for `m > 1` on the channel-blocked forward kernel, which produces
/// one plane per output channel, and the `m` planes of each input channel are summed. Otherwise (stride > 1, or larger padding) the direct scatter kernel runs.
pub(crate) fn backward_input<T: Float>(p: &ConvPlan, dy: &[T], w: &[T]) -> Vec<T> {
    let (c_out, m, hw) = (p.c_out(), p.cog, p.hw());
    let (eh, ew) = (p.dh * (p.kh - 1), p.dw * (p.kw - 1));
    if p.sh != 1 || p.sw != 1 || p.pt > eh || p.pl > ew || p.ho == 0 || p.wo == 0 {
        return backward_input_direct(p, dy, w);
    }
    let q = ConvPlan {
        h: p.ho,
        w: p.wo,
        ho: p.h,
        wo: p.w,
        pt: eh - p.pt,
        pl: ew - p.pl,
        ..*p
    };
    if m == 1 {
        // One output channel per input channel: the NCHW row kernel, with the kernel flipped.
        let taps = p.kh * p.kw;
        let flipped: Vec<T> = w
            .chunks_exact(taps)
            .flat_map(|k| k.iter().rev().copied())
            .collect();
        return forward(&q, dy, &flipped, None, Activation::None);
    }
    let mut v = vec![T::ZERO; p.n * c_out * hw];
    blocked_forward_any(
        &q,
        c_out,
        dy,
        c_out,
        |oc| oc,
        w,
        true,
        None,
        Activation::None,
        &mut v,
    );
    if m == 1 {
        return v;
    }
    let mut dx = vec![T::ZERO; p.n * p.groups * hw];
    dx.par_chunks_mut(hw.max(1))
        .enumerate()
        .for_each(|(i, dxp)| {
            let (ni, g) = (i / p.groups, i % p.groups);
            for j in 0..m {
                let vp = &v[(ni * c_out + g * m + j) * hw..][..hw];
                dxp.iter_mut().zip(vp).for_each(|(d, &s)| *d += s);
            }
        });
    dx
}

/// Depthwise weight gradient: `dw[co][ky][kx] = Σ_n Σ_(oh,ow) dy[n][co][oh][ow] · x[n][co/m][ih][iw]`.
/// Always the channel-blocked kernel.
pub(crate) fn backward_weight<T: Float>(p: &ConvPlan, x: &[T], dy: &[T]) -> Vec<T> {
    if p.ho == 0 || p.wo == 0 {
        return vec![T::ZERO; p.c_out() * p.kh * p.kw];
    }
    if lanes::<T>() == 16 {
        blocked_backward_weight::<T, 16>(p, x, dy)
    } else {
        blocked_backward_weight::<T, 8>(p, x, dy)
    }
}

/// AVX2 8×8 f32 transposes for packing and unpacking the 16-lane f32 blocks (the portable lane
/// loops compile to gathers and scatters, which cost more than the convolution itself). AVX2
/// rather than AVX-512 intrinsics keeps the crate within its MSRV; a 16-lane block is two 8×8
/// halves.
#[cfg(target_arch = "x86_64")]
mod avx2 {
    use std::arch::x86_64::*;

    /// Transposes the 8×8 matrix whose rows are `r[0..8]`.
    #[target_feature(enable = "avx2")]
    #[inline]
    unsafe fn tr8(r: &mut [__m256; 8]) {
        let mut t = [_mm256_setzero_ps(); 8];
        for i in 0..4 {
            t[2 * i] = _mm256_unpacklo_ps(r[2 * i], r[2 * i + 1]);
            t[2 * i + 1] = _mm256_unpackhi_ps(r[2 * i], r[2 * i + 1]);
        }
        for i in 0..2 {
            let b = 4 * i;
            r[b] = _mm256_shuffle_ps::<0x44>(t[b], t[b + 2]);
            r[b + 1] = _mm256_shuffle_ps::<0xEE>(t[b], t[b + 2]);
            r[b + 2] = _mm256_shuffle_ps::<0x44>(t[b + 1], t[b + 3]);
            r[b + 3] = _mm256_shuffle_ps::<0xEE>(t[b + 1], t[b + 3]);
        }
        for i in 0..4 {
            t[i] = _mm256_permute2f128_ps::<0x20>(r[i], r[4 + i]);
            t[4 + i] = _mm256_permute2f128_ps::<0x31>(r[i], r[4 + i]);
        }
        *r = t;
    }

    /// Lane mask selecting the first `n` of 8 elements.
    #[target_feature(enable = "avx2")]
    #[inline]
    unsafe fn mask(n: usize) -> __m256i {
        _mm256_cmpgt_epi32(
            _mm256_set1_epi32(n.min(8) as i32),
            _mm256_setr_epi32(0, 1, 2, 3, 4, 5, 6, 7),
        )
    }

    /// [`super::pack_block`] for 4-byte `T` (f32) and 16 lanes. Lanes past `planes.len()` are
    /// zeroed.
    ///
    /// # Safety
    /// The CPU must support AVX2 and `T` must be f32; lengths are checked.
    #[target_feature(enable = "avx2")]
    pub unsafe fn pack<T: Copy>(
        planes: &[&[T]],
        h: usize,
        w: usize,
        pt: usize,
        pl: usize,
        wp: usize,
        dst: &mut [T],
    ) {
        assert_eq!(std::mem::size_of::<T>(), 4);
        assert!(planes.len() <= 16 && planes.iter().all(|s| s.len() >= h * w));
        assert!(h == 0 || dst.len() >= ((h - 1 + pt) * wp + pl + w) * 16);
        let d = dst.as_mut_ptr().cast::<f32>();
        for ih in 0..h {
            let base = ((ih + pt) * wp + pl) * 16;
            let mut iw = 0;
            while iw < w {
                let n = (w - iw).min(8);
                let k = mask(n);
                for half in 0..2 {
                    let mut r = [_mm256_setzero_ps(); 8];
                    for (j, v) in r.iter_mut().enumerate() {
                        if let Some(s) = planes.get(8 * half + j) {
                            *v = _mm256_maskload_ps(s.as_ptr().add(ih * w + iw).cast::<f32>(), k);
                        }
                    }
                    tr8(&mut r);
                    for (j, v) in r.iter().enumerate().take(n) {
                        _mm256_storeu_ps(d.add(base + (iw + j) * 16 + 8 * half), *v);
                    }
                }
                iw += 8;
            }
        }
    }

    /// [`super::unpack_row`] for 4-byte `T` (f32) and 16 lanes.
    ///
    /// # Safety
    /// The CPU must support AVX2 and `T` must be f32; lengths are checked.
    #[target_feature(enable = "avx2")]
    pub unsafe fn unpack<T: Copy>(row: &[T], out: &mut [&mut [T]], off: usize, wo: usize) {
        assert_eq!(std::mem::size_of::<T>(), 4);
        assert!(out.len() <= 16 && row.len() >= wo * 16);
        assert!(out.iter().all(|o| o.len() >= off + wo));
        let src = row.as_ptr().cast::<f32>();
        let mut ow = 0;
        while ow < wo {
            let n = (wo - ow).min(8);
            let k = mask(n);
            for half in 0..2 {
                let mut r = [_mm256_setzero_ps(); 8];
                for (j, v) in r.iter_mut().enumerate().take(n) {
                    *v = _mm256_loadu_ps(src.add((ow + j) * 16 + 8 * half));
                }
                tr8(&mut r);
                for (j, v) in r.iter().enumerate() {
                    if let Some(o) = out.get_mut(8 * half + j) {
                        _mm256_maskstore_ps(o.as_mut_ptr().add(off + ow).cast::<f32>(), k, *v);
                    }
                }
            }
            ow += 8;
        }
    }

    #[cfg(test)]
    mod tests {
        #[test]
        fn pack_and_unpack_transpose() {
            if !is_x86_feature_detected!("avx2") {
                return;
            }
            // 11 planes of 3 × 21: a full and a partial 16-column chunk, 5 missing lanes.
            let (h, w, pt, pl, wp) = (3, 21, 1, 2, 25);
            let planes: Vec<Vec<f32>> = (0..11)
                .map(|l| (0..h * w).map(|i| (l * 1000 + i) as f32).collect())
                .collect();
            let refs: Vec<&[f32]> = planes.iter().map(|p| &p[..]).collect();
            let mut dst = vec![-1.0f32; (h + pt) * wp * 16];
            unsafe { super::pack(&refs, h, w, pt, pl, wp, &mut dst) };
            for ih in 0..h {
                for iw in 0..w {
                    for l in 0..16 {
                        let want = if l < 11 { planes[l][ih * w + iw] } else { 0.0 };
                        assert_eq!(dst[((ih + pt) * wp + pl + iw) * 16 + l], want);
                    }
                }
            }
            assert_eq!(dst[0], -1.0);
            let row: Vec<f32> = (0..w * 16).map(|i| i as f32).collect();
            let mut outs: Vec<Vec<f32>> = vec![vec![-1.0; w + 3]; 11];
            let mut o: Vec<&mut [f32]> = outs.iter_mut().map(|v| &mut v[..]).collect();
            unsafe { super::unpack(&row, &mut o, 2, w) };
            for (l, v) in outs.iter().enumerate() {
                assert_eq!(v[..2], [-1.0, -1.0]);
                assert_eq!(v[w + 2], -1.0);
                for ow in 0..w {
                    assert_eq!(v[2 + ow], row[ow * 16 + l]);
                }
            }
        }
    }
}
