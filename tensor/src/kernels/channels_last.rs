//! Inference kernels on channels-last (NHWC) activations: the transposes to and from NCHW, the
//! depthwise convolution vectorised across channels, the 1×1 convolution as one GEMM per pixel
//! tile, and nearest resampling.
//!
//! A depthwise convolution over NCHW planes vectorises along an output row, which wastes most of
//! a vector on the 7×7 and 14×14 planes of a mobile network at batch 1. Over NHWC every tap is
//! `acc[c..c+L] += w[tap][c..c+L] · x[pixel][c..c+L]`: whole vectors of channels whatever the
//! plane size (the input band a task reads is copied once into a zero-padded scratch, so that
//! no tap checks a border). A 1×1 convolution over NHWC is a GEMM of the
//! pixels × input channels matrix with the transposed weights, whose output is NHWC again, so a
//! chain of depthwise-separable blocks stays channels-last from its first depthwise conv to
//! the end of the chain (`Tensor`'s channels-last storage; see `docs/conv_algorithms.md`,
//! "Channels-last inference").
//!
//! The depthwise kernel sums each output's taps in the order of the NCHW row kernel (the bias,
//! then `ky`, then `kx`), so it gives the same values; the 1×1 conv sums in GEMM order, as the
//! NCHW GEMM path does.

use std::mem::MaybeUninit;

use rayon::prelude::*;

use super::activation::Activation;
use super::conv::{ConvPlan, SendPtr};
use super::im2col::with_scratch;
use super::interp::InterpGeometry;
use super::simd::{dispatch, lanes, load_lanes};
use crate::{Float, MatLayout};

/// Elements per transpose tile side.
const TILE: usize = 16;

/// Transposes `rows × cols` row-major `src` into `cols × rows` row-major `dst`, in tiles.
#[inline(always)]
fn transpose<T: Copy>(src: &[T], rows: usize, cols: usize, dst: &mut [MaybeUninit<T>]) {
    for r0 in (0..rows).step_by(TILE) {
        for c0 in (0..cols).step_by(TILE) {
            for c in c0..(c0 + TILE).min(cols) {
                let d = &mut dst[c * rows..][..rows];
                for r in r0..(r0 + TILE).min(rows) {
                    d[r].write(src[r * cols + c]);
                }
            }
        }
    }
}

/// `n` images of `rows × cols` transposed image by image (parallel over images and row bands).
fn transpose_images<T: Float>(src: &[T], n: usize, rows: usize, cols: usize) -> Vec<T> {
    let len = rows * cols;
    assert_eq!(src.len(), n * len, "channels-last transpose: length");
    if len == 0 {
        return Vec::new();
    }
    // Bands of source rows, so that a single large image is split across threads: band `b` of
    // image `i` writes the columns `b·band..` of every destination row, which are not
    // contiguous, through a raw pointer.
    let bands = if n >= 2 * rayon::current_num_threads() || rows < 2 * TILE {
        1
    } else {
        2 * rayon::current_num_threads()
    };
    let band = rows.div_ceil(bands).div_ceil(TILE) * TILE;
    let fill = |out: &mut [MaybeUninit<T>]| {
        if bands == 1 {
            out.par_chunks_mut(len)
                .zip(src.par_chunks(len))
                .for_each(|(o, s)| {
                    dispatch(
                        #[inline(always)]
                        || transpose(s, rows, cols, o),
                    )
                });
            return;
        }
        let yp = SendPtr(out.as_mut_ptr().cast::<T>());
        (0..n * rows.div_ceil(band)).into_par_iter().for_each(|t| {
            let (i, b) = (t / rows.div_ceil(band), t % rows.div_ceil(band));
            let (r0, r1) = (b * band, ((b + 1) * band).min(rows));
            let s = &src[i * len + r0 * cols..][..(r1 - r0) * cols];
            for c in 0..cols {
                for (k, r) in (r0..r1).enumerate() {
                    let dst = i * len + c * rows + r;
                    // SAFETY: `dst < n·len`; task (i, b) writes only rows r0..r1 of column
                    // block c of image i, disjoint from every other task's.
                    unsafe { yp.get().add(dst).write(s[k * cols + c]) };
                }
            }
        });
    };
    // SAFETY: every element of each image is written once (`transpose` covers all
    // `rows × cols` positions; the banded path writes every (c, r) pair).
    unsafe { crate::ops::written_vec(n * len, fill) }
}

/// NCHW → NHWC: `n` images of `c` channel planes of `hw` pixels.
pub fn nchw_to_nhwc<T: Float>(x: &[T], n: usize, c: usize, hw: usize) -> Vec<T> {
    transpose_images(x, n, c, hw)
}

/// NHWC → NCHW: `n` images of `hw` pixels of `c` channels.
pub fn nhwc_to_nchw<T: Float>(x: &[T], n: usize, c: usize, hw: usize) -> Vec<T> {
    transpose_images(x, n, hw, c)
}

/// [`nhwc_to_nchw`] on the calling thread only: what a channels-last tensor's row-major copy is
/// made with inside its `OnceLock`, where a rayon job could wait for a worker that is itself
/// blocked on the same lock.
pub(crate) fn nhwc_to_nchw_serial<T: Float>(x: &[T], n: usize, c: usize, hw: usize) -> Vec<T> {
    assert_eq!(x.len(), n * c * hw, "channels-last transpose: length");
    let mut out = Vec::with_capacity(x.len());
    for img in x.chunks_exact((c * hw).max(1)).take(n) {
        let start = out.len();
        // SAFETY: `transpose` writes all `c · hw` elements of the spare capacity it is given
        // before `set_len` exposes them.
        unsafe {
            transpose(img, hw, c, &mut out.spare_capacity_mut()[..c * hw]);
            out.set_len(start + c * hw);
        }
    }
    out
}

/// One depthwise task's band: a zero-padded copy of the input rows and columns its output
/// rows read, for its chunk of channels, the transposed taps (`wt[tap·c + ch]`) and bias, and
/// where its outputs go.
struct DwBand<'a, T> {
    p: &'a ConvPlan,
    /// All channels of the layer (the row stride of `wt` and `bias`, the pixel stride of `y`).
    c: usize,
    wt: &'a [T],
    bias: &'a [T],
    act: Activation,
    /// `rows × wp × cn`: padded input, channel `c_base + j` at lane `j`.
    s: &'a [T],
    wp: usize,
    cn: usize,
    c_base: usize,
    /// The output (NHWC) and the index in it of the band's first pixel's channel `c_base`.
    y: SendPtr<T>,
    y0: usize,
}

/// `acc[l] += w[l] · x[l]` over the lanes.
#[inline(always)]
fn mac<T: Float, const L: usize>(acc: &mut [T; L], w: &[T; L], x: &[T; L]) {
    for ((a, &w), &x) in acc.iter_mut().zip(w).zip(x) {
        *a += w * x;
    }
}

/// `R` (1 to 8) consecutive output pixels from `ox0` of band row `r` for the `L` channels
/// from lane `j0` of the chunk: the bias, then every tap in `ky`, `kx` order (the order of the
/// NCHW row kernel), then the activation, stored straight into the output. The eight
/// accumulators are separate variables, not an array indexed by a loop: LLVM vectorised such
/// a loop across the pixels, with gathers, instead of across the lanes.
#[inline(always)]
fn dw_pixels<T: Float, const L: usize, const R: usize>(
    t: &DwBand<'_, T>,
    r: usize,
    ox0: usize,
    j0: usize,
) {
    let (p, cn) = (t.p, t.cn);
    let (row, px) = (t.wp * cn, p.sw * cn);
    let base = r * p.sh * row + ox0 * px + j0;
    let far = (p.kh - 1) * p.dh * row + (p.kw - 1) * p.dw * cn + (R - 1) * px + L;
    // One check of the block's whole window, so that the tap loops load without any.
    assert!(
        base + far <= t.s.len(),
        "channels-last depthwise: band window"
    );
    let wt = &t.wt[t.c_base + j0..];
    assert!(
        (p.kh * p.kw - 1) * t.c + L <= wt.len(),
        "channels-last depthwise: taps"
    );
    let b: [T; L] = t.bias[t.c_base + j0..][..L].try_into().unwrap();
    let (mut a0, mut a1, mut a2, mut a3) = (b, b, b, b);
    let (mut a4, mut a5, mut a6, mut a7) = (b, b, b, b);
    for ky in 0..p.kh {
        for kx in 0..p.kw {
            let tap = base + ky * p.dh * row + kx * p.dw * cn;
            // SAFETY: the tap's weights end at (kh·kw − 1)·c + L ≤ wt.len(), and every input
            // load ends at most at tap + (R − 1)·px + L ≤ base + far ≤ s.len() (ky < kh,
            // kx < kw), both asserted above: pixel i loads only when i < R.
            unsafe {
                let wv = load_lanes::<T, L>(wt, (ky * p.kw + kx) * t.c);
                mac(&mut a0, &wv, &load_lanes::<T, L>(t.s, tap));
                if R > 1 {
                    mac(&mut a1, &wv, &load_lanes::<T, L>(t.s, tap + px));
                }
                if R > 2 {
                    mac(&mut a2, &wv, &load_lanes::<T, L>(t.s, tap + 2 * px));
                }
                if R > 3 {
                    mac(&mut a3, &wv, &load_lanes::<T, L>(t.s, tap + 3 * px));
                }
                if R > 4 {
                    mac(&mut a4, &wv, &load_lanes::<T, L>(t.s, tap + 4 * px));
                }
                if R > 5 {
                    mac(&mut a5, &wv, &load_lanes::<T, L>(t.s, tap + 5 * px));
                }
                if R > 6 {
                    mac(&mut a6, &wv, &load_lanes::<T, L>(t.s, tap + 6 * px));
                }
                if R > 7 {
                    mac(&mut a7, &wv, &load_lanes::<T, L>(t.s, tap + 7 * px));
                }
            }
        }
    }
    let mut acc = [a0, a1, a2, a3, a4, a5, a6, a7];
    for (i, a) in acc.iter_mut().enumerate().take(R) {
        t.act.apply_lanes(a);
        let at = t.y0 + ((r * p.wo) + ox0 + i) * t.c + j0;
        // SAFETY: output pixel (band row r, column ox0 + i)'s channels c_base + j0 .. + L lie
        // inside the output and belong to this task's (image, band, chunk) alone.
        unsafe { std::ptr::copy_nonoverlapping(a.as_ptr(), t.y.get().add(at), L) };
    }
}

/// `R` pixels from `ox0` of band row `r`, every channel of the chunk: vectors of 16, then 8,
/// then single channels (the pixels' input window stays in L1 across the channel blocks).
#[inline(always)]
fn dw_block<T: Float, const R: usize>(t: &DwBand<'_, T>, r: usize, ox0: usize) {
    let mut j = 0;
    if lanes::<T>() == 16 {
        while j + 16 <= t.cn {
            dw_pixels::<T, 16, R>(t, r, ox0, j);
            j += 16;
        }
    }
    while j + 8 <= t.cn {
        dw_pixels::<T, 8, R>(t, r, ox0, j);
        j += 8;
    }
    while j < t.cn {
        dw_pixels::<T, 1, R>(t, r, ox0, j);
        j += 1;
    }
}

/// Every output pixel of the band's `rows` rows: blocks of 8 pixels, then one of the rest.
#[inline(always)]
fn dw_band<T: Float>(t: &DwBand<'_, T>, rows: usize) {
    let wo = t.p.wo;
    for r in 0..rows {
        let mut ox = 0;
        while ox + 8 <= wo {
            dw_block::<T, 8>(t, r, ox);
            ox += 8;
        }
        match wo - ox {
            0 => {}
            1 => dw_block::<T, 1>(t, r, ox),
            2 => dw_block::<T, 2>(t, r, ox),
            3 => dw_block::<T, 3>(t, r, ox),
            4 => dw_block::<T, 4>(t, r, ox),
            5 => dw_block::<T, 5>(t, r, ox),
            6 => dw_block::<T, 6>(t, r, ox),
            _ => dw_block::<T, 7>(t, r, ox),
        }
    }
}

/// Copies the input rows that band rows read (padded row `pr` is input row `first + pr − pt`),
/// channels `c_base..c_base + cn` of every pixel, into `s` (`rows × wp × cn`, column `q` is
/// input column `q − pl`), and zeroes the padding around them. `x` is one image, NHWC, or
/// NCHW when `nchw` (then the copy is the transpose, band by band).
#[allow(clippy::too_many_arguments)]
fn fill_band<T: Float>(
    p: &ConvPlan,
    x: &[T],
    nchw: bool,
    c: usize,
    first: usize,
    rows: usize,
    wp: usize,
    c_base: usize,
    cn: usize,
    s: &mut [T],
) {
    let cols = p.w.min(wp.saturating_sub(p.pl));
    for pr in 0..rows {
        let dst = &mut s[pr * wp * cn..][..wp * cn];
        let Some(iy) = (first + pr).checked_sub(p.pt).filter(|&iy| iy < p.h) else {
            dst.fill(T::ZERO);
            continue;
        };
        dst[..p.pl.min(wp) * cn].fill(T::ZERO);
        dst[(p.pl + cols).min(wp) * cn..].fill(T::ZERO);
        if cols == 0 {
            // The left padding covers every column the band reads (a wide stride).
            continue;
        }
        if nchw {
            for j in 0..cn {
                let src = &x[(c_base + j) * p.hw() + iy * p.w..][..cols];
                for (ix, &v) in src.iter().enumerate() {
                    dst[(ix + p.pl) * cn + j] = v;
                }
            }
            continue;
        }
        let src = &x[iy * p.w * c..][..p.w * c];
        if cn == c {
            dst[p.pl * cn..][..cols * cn].copy_from_slice(&src[..cols * c]);
        } else {
            for ix in 0..cols {
                dst[(ix + p.pl) * cn..][..cn].copy_from_slice(&src[ix * c + c_base..][..cn]);
            }
        }
    }
}

/// Depthwise convolution (multiplier 1: `groups == C_in == C_out`) of `x` (NHWC, or NCHW when
/// `nchw`) into NHWC output, `y = act(bias + Σ_taps w · x)`. `w` is PyTorch's `C × 1 × kh × kw`.
///
/// Tasks are `(image, band of output rows, chunk of channels)`; each copies the input its band
/// reads into a zero-padded scratch (so no tap checks a border), then computes its pixels'
/// channel runs in registers, eight pixels at a time, and stores them activated.
pub(crate) fn depthwise_forward<T: Float>(
    p: &ConvPlan,
    x: &[T],
    nchw: bool,
    w: &[T],
    bias: Option<&[T]>,
    act: Activation,
) -> Vec<T> {
    assert!(
        p.cig == 1 && p.cog == 1,
        "channels-last depthwise: multiplier 1 only"
    );
    let (c, taps) = (p.groups, p.kh * p.kw);
    assert_eq!(x.len(), p.n * p.hw() * c, "channels-last depthwise: input");
    let mut wt = vec![T::ZERO; taps * c];
    for (t, row) in wt.chunks_exact_mut(c).enumerate() {
        for (ch, v) in row.iter_mut().enumerate() {
            *v = w[ch * taps + t];
        }
    }
    let zeros;
    let bias = match bias {
        Some(b) => b,
        None => {
            zeros = vec![T::ZERO; c];
            &zeros
        }
    };
    let l = lanes::<T>();
    let threads = rayon::current_num_threads().max(1);
    let wp = (p.wo - 1) * p.sw + (p.kw - 1) * p.dw + 1;
    // Channel chunks of whole vectors and bands of rows: about 256 KiB of padded input per
    // band at stride 1 (a band of `b` output rows reads `(b − 1)·sh + (kh − 1)·dh + 1` input
    // rows), and enough tasks for every thread to get several.
    let mut chunks = 1;
    while p.n * p.ho * chunks < 4 * threads && c / (2 * chunks) >= 4 * l {
        chunks *= 2;
    }
    let cc = if chunks == 1 {
        c
    } else {
        c.div_ceil(chunks).div_ceil(l) * l
    };
    let chunks = c.div_ceil(cc);
    let row_bytes = wp * cc * std::mem::size_of::<T>();
    let mut band = p.ho.min(((256 << 10) / row_bytes.max(1)).max(1));
    while band > 1 && p.n * p.ho.div_ceil(band) * chunks < 4 * threads {
        band = band.div_ceil(2);
    }
    let bands = p.ho.div_ceil(band);
    let out_len = p.n * p.howo() * c;
    let fill = |y: &mut [MaybeUninit<T>]| {
        let yp = SendPtr(y.as_mut_ptr().cast::<T>());
        (0..p.n * bands * chunks).into_par_iter().for_each(|task| {
            let (ni, rest) = (task / (bands * chunks), task % (bands * chunks));
            let (bi, ch) = (rest / chunks, rest % chunks);
            let (oy0, rows) = (bi * band, band.min(p.ho - bi * band));
            let (c_base, cn) = (ch * cc, cc.min(c - ch * cc));
            let in_rows = (rows - 1) * p.sh + (p.kh - 1) * p.dh + 1;
            with_scratch(in_rows * wp * cn, |s: &mut [T]| {
                let xi = &x[ni * p.hw() * c..][..p.hw() * c];
                fill_band(p, xi, nchw, c, oy0 * p.sh, in_rows, wp, c_base, cn, s);
                let t = DwBand {
                    p,
                    c,
                    wt: &wt,
                    bias,
                    act,
                    s,
                    wp,
                    cn,
                    c_base,
                    y: yp,
                    y0: (ni * p.ho + oy0) * p.wo * c + c_base,
                };
                dispatch(
                    #[inline(always)]
                    || dw_band(&t, rows),
                );
            });
        });
    };
    // SAFETY: the tasks cover every (image, band, chunk), and each stores every channel of its
    // chunk for every pixel of its band (`dw_band` walks all rows, pixels and lanes).
    unsafe { crate::ops::written_vec(out_len, fill) }
}

/// Pixels per GEMM tile of the 1×1 convolution.
const PW_TILE: usize = 256;

/// 1×1 convolution (stride 1, no padding, one group) of NHWC `x` (`n·hw × c_in`) into NHWC
/// output (`n·hw × c_out`): per tile of pixels, `Yᵀ = W · Xᵀ` with `w` PyTorch's
/// `c_out × c_in × 1 × 1`, then `act(y + bias[co])`.
pub(crate) fn pointwise_forward<T: Float>(
    p: &ConvPlan,
    x: &[T],
    w: &[T],
    bias: Option<&[T]>,
    act: Activation,
) -> Vec<T> {
    assert!(
        p.is_pointwise() && p.groups == 1,
        "channels-last 1×1: pointwise plan"
    );
    let (ci, co, pixels) = (p.c_in(), p.c_out(), p.n * p.hw());
    assert_eq!(x.len(), pixels * ci, "channels-last 1×1: input");
    let tiles = pixels.div_ceil(PW_TILE);
    // Split the output channels as well when there are too few pixel tiles for the threads.
    let threads = rayon::current_num_threads().max(1);
    let mut blocks = 1;
    while tiles * blocks < 2 * threads && co / (2 * blocks) >= 32 {
        blocks *= 2;
    }
    let cb = co.div_ceil(blocks).div_ceil(16) * 16;
    let blocks = co.div_ceil(cb);
    let fill = |y: &mut [MaybeUninit<T>]| {
        let yp = SendPtr(y.as_mut_ptr().cast::<T>());
        (0..tiles * blocks).into_par_iter().for_each(|task| {
            let (tile, b) = (task / blocks, task % blocks);
            let (p0, pn) = (tile * PW_TILE, PW_TILE.min(pixels - tile * PW_TILE));
            let (c0, cn) = (b * cb, cb.min(co - b * cb));
            with_scratch(pn * cn, |out: &mut [T]| {
                // `out` is the tile's `pn × cn` NHWC block, written as the transpose of
                // `W · Xᵀ` (`cn × pn`).
                T::gemm(
                    out,
                    MatLayout::row_major(pn, cn).t(),
                    &w[c0 * ci..][..cn * ci],
                    MatLayout::row_major(cn, ci),
                    &x[p0 * ci..][..pn * ci],
                    MatLayout::row_major(pn, ci).t(),
                    T::ONE,
                    false,
                    false,
                );
                if let Some(b) = bias {
                    for px in out.chunks_exact_mut(cn) {
                        for (v, &bv) in px.iter_mut().zip(&b[c0..c0 + cn]) {
                            *v += bv;
                        }
                    }
                }
                act.apply(out);
                for (k, px) in out.chunks_exact(cn).enumerate() {
                    // SAFETY: pixel p0 + k's channels c0..c0+cn lie inside the output and are
                    // written by this (tile, block) task only.
                    unsafe {
                        std::ptr::copy_nonoverlapping(
                            px.as_ptr(),
                            yp.get().add((p0 + k) * co + c0),
                            cn,
                        )
                    };
                }
            });
        });
    };
    // SAFETY: the tasks cover every (pixel tile, channel block) and write all of its elements.
    unsafe { crate::ops::written_vec(pixels * co, fill) }
}

/// Nearest resampling of NHWC `x` (`n × h × w × c`) to `n × out_h × out_w × c`, with PyTorch's
/// source indices ([`InterpGeometry::nearest_sources`]).
pub(crate) fn nearest_forward<T: Float>(g: &InterpGeometry, x: &[T]) -> Vec<T> {
    let (rows, cols) = g.nearest_sources();
    let (c, oh, ow, w) = (g.c, g.out_h, g.out_w, g.w);
    assert_eq!(x.len(), g.input_len(), "channels-last nearest: input");
    let fill = |y: &mut [MaybeUninit<T>]| {
        y.par_chunks_mut((ow * c).max(1))
            .enumerate()
            .for_each(|(r, out)| {
                let (ni, oy) = (r / oh, r % oh);
                let src = &x[(ni * g.h + rows[oy]) * w * c..][..w * c];
                for (o, &ix) in out.chunks_exact_mut(c).zip(&cols) {
                    for (d, &v) in o.iter_mut().zip(&src[ix * c..][..c]) {
                        d.write(v);
                    }
                }
            });
    };
    // SAFETY: every output row (`ow · c` elements) is written in full.
    unsafe { crate::ops::written_vec(g.output_len(), fill) }
}
