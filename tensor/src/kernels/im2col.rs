//! Tiled im2col and col2im for one image and one group.
//!
//! A tile is the output pixels `p0..p0+plen` in row-major order over `Ho × Wo` (it may start and end
//! mid-row). Its column matrix is `K × plen` row-major with `K = cig·kh·kw`, row
//! `(ci·kh + ky)·kw + kx`, the same order as the flattened weight `C_out/g × K`. Entry
//! `(row, p)` is `x[ci][oh·sh + ky·dh - pt][ow·sw + kx·dw - pl]`, zero outside the input.
//!
//! For every output row and kernel tap the valid `ow` range is computed once ([`valid_range`]); the
//! copy in between is contiguous for stride 1 and a strided gather otherwise.

use std::cell::Cell;

use rayon::prelude::*;

use super::conv::ConvPlan;
use crate::Float;

thread_local! {
    /// Per-thread scratch memory for column tiles, kept between calls so that repeated convs do
    /// not pay for fresh (page-faulting) allocations. Stored as `f64` words, which are aligned for
    /// every [`Float`].
    static SCRATCH: Cell<Vec<f64>> = const { Cell::new(Vec::new()) };
}

/// Runs `f` on a per-thread scratch slice of `len` elements with unspecified contents.
///
/// The buffer is taken out of the thread-local slot for the duration of `f`, so a nested or
/// re-entrant call (e.g. a rayon job stolen while `f` waits) just allocates its own buffer.
pub(crate) fn with_scratch<T: Float, R>(len: usize, f: impl FnOnce(&mut [T]) -> R) -> R {
    let mut buf = SCRATCH.with(|c| c.take());
    let words = (len * std::mem::size_of::<T>()).div_ceil(8);
    if buf.len() < words {
        buf.resize(words, 0.0);
    }
    let r = f(&mut bytemuck::cast_slice_mut::<f64, T>(&mut buf[..words])[..len]);
    SCRATCH.with(|c| {
        let other = c.take();
        c.set(if other.len() > buf.len() { other } else { buf });
    });
    r
}

/// The outputs `o` in `0..out_len` for which `o·stride + offset` lies in `0..in_len`, as a range
/// `lo..hi` (empty when `lo >= hi`).
#[inline(always)]
pub(crate) fn valid_range(
    out_len: usize,
    in_len: usize,
    stride: usize,
    offset: isize,
) -> (usize, usize) {
    let lo = if offset >= 0 { 0 } else { (-offset) as usize }.div_ceil(stride);
    let last = in_len as isize - 1 - offset;
    if last < 0 {
        return (0, 0);
    }
    let hi = (last as usize / stride + 1).min(out_len);
    if lo >= hi {
        (0, 0)
    } else {
        (lo, hi)
    }
}

/// Calls `f(oh, ow_start, ow_end, offset_in_tile)` for each output-row segment of the tile.
#[inline(always)]
fn for_segments(wo: usize, p0: usize, plen: usize, mut f: impl FnMut(usize, usize, usize, usize)) {
    let end = p0 + plen;
    let mut p = p0;
    while p < end {
        let oh = p / wo;
        let ow0 = p % wo;
        let ow1 = wo.min(ow0 + (end - p));
        f(oh, ow0, ow1, p - p0);
        p += ow1 - ow0;
    }
}

/// The input row read by output row `oh` at kernel row `ky`, if it lies inside the input.
#[inline(always)]
pub(crate) fn input_row(p: &ConvPlan, oh: usize, ky: usize) -> Option<usize> {
    let ih = (oh * p.sh + ky * p.dh) as isize - p.pt as isize;
    if ih >= 0 && (ih as usize) < p.h {
        Some(ih as usize)
    } else {
        None
    }
}

/// `out[j] = src[j·stride]` (`stride >= 2`); stride 2 gets a loop LLVM vectorises.
#[inline(always)]
fn gather<T: Float>(out: &mut [T], src: &[T], stride: usize) {
    if stride == 2 {
        let full = (src.len() / 2).min(out.len());
        for (o, c) in out[..full].iter_mut().zip(src.chunks_exact(2)) {
            *o = c[0];
        }
        if full < out.len() {
            out[full] = src[2 * full];
        }
    } else {
        for (o, &v) in out.iter_mut().zip(src.iter().step_by(stride)) {
            *o = v;
        }
    }
}

/// `dst[j·stride] += v[j]` (`stride >= 2`); stride 2 gets a loop LLVM vectorises.
#[inline(always)]
fn scatter_add<T: Float>(dst: &mut [T], v: &[T], stride: usize) {
    if stride == 2 {
        let full = (dst.len() / 2).min(v.len());
        for (c, &x) in dst.chunks_exact_mut(2).zip(&v[..full]) {
            c[0] += x;
        }
        if full < v.len() {
            dst[2 * full] += v[full];
        }
    } else {
        for (d, &x) in dst.iter_mut().step_by(stride).zip(v) {
            *d += x;
        }
    }
}

/// Fills `col` (`K × plen`, row-major) with the column matrix of pixels `p0..p0+plen` of `x_img`
/// (`cig × H × W`, one image's channels of one group).
pub(crate) fn im2col_tile<T: Float>(
    p: &ConvPlan,
    x_img: &[T],
    p0: usize,
    plen: usize,
    col: &mut [T],
) {
    debug_assert!(col.len() >= p.k() * plen && x_img.len() >= p.cig * p.hw());
    if is_patchify(p) {
        return im2col_patches(p, x_img, p0, plen, col);
    }
    im2col_channels(p, x_img, p0, plen, 0..p.cig, col);
}

/// [`im2col_tile`] on all threads: in slabs of input channels (two per thread), for the few
/// tiles of a batch-1 conv whose column matrix several tasks share; a patch embedding's tile
/// is built whole.
pub(crate) fn im2col_tile_parallel<T: Float>(
    p: &ConvPlan,
    x_img: &[T],
    p0: usize,
    plen: usize,
    col: &mut [T],
) {
    let slabs = (2 * rayon::current_num_threads()).min(p.cig);
    if is_patchify(p) || slabs <= 1 {
        return im2col_tile(p, x_img, p0, plen, col);
    }
    let chans_per = p.cig.div_ceil(slabs);
    col[..p.k() * plen]
        .par_chunks_mut(chans_per * p.kh * p.kw * plen)
        .enumerate()
        .for_each(|(si, slab)| {
            let c0 = si * chans_per;
            im2col_channels(p, x_img, p0, plen, c0..(c0 + chans_per).min(p.cig), slab);
        });
}

/// The rows of input channels `chans` of [`im2col_tile`]'s column matrix (`kh·kw` rows per
/// channel, in order), into `col` (`chans.len()·kh·kw × plen`): a slab of the full matrix that
/// another thread can build beside the rest.
fn im2col_channels<T: Float>(
    p: &ConvPlan,
    x_img: &[T],
    p0: usize,
    plen: usize,
    chans: std::ops::Range<usize>,
    col: &mut [T],
) {
    let (kh, kw, hw) = (p.kh, p.kw, p.hw());
    for (cj, ci) in chans.enumerate() {
        let xc = &x_img[ci * hw..][..hw];
        for ky in 0..kh {
            for kx in 0..kw {
                let row = (cj * kh + ky) * kw + kx;
                let dst = &mut col[row * plen..][..plen];
                let off = (kx * p.dw) as isize - p.pl as isize;
                let (lo, hi) = valid_range(p.wo, p.w, p.sw, off);
                for_segments(p.wo, p0, plen, |oh, ow0, ow1, at| {
                    let seg = &mut dst[at..at + (ow1 - ow0)];
                    let Some(ih) = input_row(p, oh, ky) else {
                        seg.fill(T::ZERO);
                        return;
                    };
                    let a = lo.clamp(ow0, ow1);
                    let b = hi.clamp(a, ow1);
                    seg[..a - ow0].fill(T::ZERO);
                    seg[b - ow0..].fill(T::ZERO);
                    if a < b {
                        let xr = &xc[ih * p.w..][..p.w];
                        let start = (a * p.sw) as isize + off;
                        let out = &mut seg[a - ow0..b - ow0];
                        if p.sw == 1 {
                            out.copy_from_slice(&xr[start as usize..][..b - a]);
                        } else {
                            gather(out, &xr[start as usize..], p.sw);
                        }
                    }
                });
            }
        }
    }
}

/// True for non-overlapping patches that all lie inside the input: stride = kernel, no padding
/// read, no dilation (a ViT-style patch embedding, UwDepth's 16×16 stride-16 conv).
fn is_patchify(p: &ConvPlan) -> bool {
    (p.sh, p.sw) == (p.kh, p.kw)
        && (p.dh, p.dw, p.pt, p.pl) == (1, 1, 0, 0)
        && p.ho * p.kh <= p.h
        && p.wo * p.kw <= p.w
}

/// [`im2col_tile`] for [`is_patchify`] geometries. Per input channel, kernel row and output row,
/// the patches' rows are one contiguous input run, dealt out to the `kw` column-matrix rows of
/// that kernel row. The general path gathers each of those rows with stride `kw` in a separate
/// pass over the segments, which made the im2col two thirds of a 48→48 16×16 conv at 112×128.
fn im2col_patches<T: Float>(p: &ConvPlan, x_img: &[T], p0: usize, plen: usize, col: &mut [T]) {
    let (kh, kw, hw) = (p.kh, p.kw, p.hw());
    for ci in 0..p.cig {
        let xc = &x_img[ci * hw..][..hw];
        for ky in 0..kh {
            let rows = &mut col[(ci * kh + ky) * kw * plen..][..kw * plen];
            for_segments(p.wo, p0, plen, |oh, ow0, ow1, at| {
                let run = &xc[(oh * kh + ky) * p.w + ow0 * kw..][..(ow1 - ow0) * kw];
                for (j, patch) in run.chunks_exact(kw).enumerate() {
                    for (kx, &v) in patch.iter().enumerate() {
                        rows[kx * plen + at + j] = v;
                    }
                }
            });
        }
    }
}

/// Adds the column matrix `dcol` (`K × plen`, row-major) of pixels `p0..p0+plen` back into
/// `dx_img` (`cig × H × W`): the adjoint of [`im2col_tile`].
pub(crate) fn col2im_tile_add<T: Float>(
    p: &ConvPlan,
    dcol: &[T],
    p0: usize,
    plen: usize,
    dx_img: &mut [T],
) {
    let (kh, kw, hw) = (p.kh, p.kw, p.hw());
    debug_assert!(dcol.len() >= p.k() * plen && dx_img.len() >= p.cig * hw);
    for ci in 0..p.cig {
        let xc = &mut dx_img[ci * hw..][..hw];
        for ky in 0..kh {
            for kx in 0..kw {
                let row = (ci * kh + ky) * kw + kx;
                let src = &dcol[row * plen..][..plen];
                let off = (kx * p.dw) as isize - p.pl as isize;
                let (lo, hi) = valid_range(p.wo, p.w, p.sw, off);
                for_segments(p.wo, p0, plen, |oh, ow0, ow1, at| {
                    let Some(ih) = input_row(p, oh, ky) else {
                        return;
                    };
                    let a = lo.clamp(ow0, ow1);
                    let b = hi.clamp(a, ow1);
                    if a < b {
                        let xr = &mut xc[ih * p.w..][..p.w];
                        let start = ((a * p.sw) as isize + off) as usize;
                        let s = &src[at + a - ow0..at + b - ow0];
                        if p.sw == 1 {
                            xr[start..start + (b - a)]
                                .iter_mut()
                                .zip(s)
                                .for_each(|(d, &v)| *d += v);
                        } else {
                            scatter_add(&mut xr[start..], s, p.sw);
                        }
                    }
                });
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn valid_range_matches_brute_force() {
        for out_len in 0..7 {
            for in_len in 1..7 {
                for stride in 1..4 {
                    for offset in -6isize..6 {
                        let (lo, hi) = valid_range(out_len, in_len, stride, offset);
                        let want: Vec<usize> = (0..out_len)
                            .filter(|&o| {
                                let i = o as isize * stride as isize + offset;
                                i >= 0 && i < in_len as isize
                            })
                            .collect();
                        let got: Vec<usize> = (lo..hi).collect();
                        assert_eq!(
                            got, want,
                            "out {out_len} in {in_len} s {stride} off {offset}"
                        );
                    }
                }
            }
        }
    }
}
