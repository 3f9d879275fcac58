//! Spatial resampling of NCHW planes: nearest (`mode='nearest'`) and bilinear (`mode='bilinear'`,
//! both `align_corners` settings), forward and backward, with PyTorch's coordinate rules.
//!
//! The source index (and, for bilinear, the two taps and their weights) of every output row and
//! column is computed once per call into a table; the kernels then run in parallel (rayon) over the
//! `n · c` planes. The bilinear forward interpolates each needed input row horizontally once (two
//! rows are cached) and blends rows with a vectorisable loop. [`super::interp_reference`] holds the
//! per-element loops these kernels are tested against.

use std::mem::MaybeUninit;

use rayon::prelude::*;

use super::pool::check_len;
use super::simd::dispatch;
use crate::{ensure, Float, Result};

/// PyTorch's output size for a scale factor: `floor(in · scale)` (computed in `f64`).
pub fn output_size_from_scale(input: usize, scale: f64) -> usize {
    (input as f64 * scale).floor() as usize
}

/// The shape of an interpolation from `n × c × h × w` to `n × c × out_h × out_w`, with the optional
/// scale factors PyTorch forwards to its kernels.
///
/// PyTorch: when `interpolate` is called with `scale_factor` (and `recompute_scale_factor` is not
/// set) the kernels map coordinates with `1 / scale_factor`; when it is called with `size`, they use
/// `in / out`. Set `scale_h` / `scale_w` to `Some(scale_factor)` for the former and `None` for the
/// latter ([`InterpGeometry::with_scale`] and [`InterpGeometry::with_size`]).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct InterpGeometry {
    /// Batch size.
    pub n: usize,
    /// Channels.
    pub c: usize,
    /// Input height.
    pub h: usize,
    /// Input width.
    pub w: usize,
    /// Output height.
    pub out_h: usize,
    /// Output width.
    pub out_w: usize,
    /// Height scale factor given by the caller, if any (used as `1 / scale_h` for coordinates).
    pub scale_h: Option<f64>,
    /// Width scale factor given by the caller, if any (used as `1 / scale_w` for coordinates).
    pub scale_w: Option<f64>,
}

impl InterpGeometry {
    /// Resampling to an explicit output size (`interpolate(size=(out_h, out_w))`): coordinates map
    /// with `in / out`.
    pub fn with_size(n: usize, c: usize, h: usize, w: usize, out_h: usize, out_w: usize) -> Self {
        InterpGeometry {
            n,
            c,
            h,
            w,
            out_h,
            out_w,
            scale_h: None,
            scale_w: None,
        }
    }

    /// Resampling by scale factors (`interpolate(scale_factor=(sh, sw))`, `recompute_scale_factor`
    /// unset): the output is `floor(h · sh) × floor(w · sw)` and coordinates map with `1 / scale`.
    pub fn with_scale(n: usize, c: usize, h: usize, w: usize, sh: f64, sw: f64) -> Result<Self> {
        ensure!(
            sh.is_finite() && sh > 0.0 && sw.is_finite() && sw > 0.0,
            "interpolate",
            "scale_factor must be positive and finite, got ({sh}, {sw})"
        );
        let g = InterpGeometry {
            n,
            c,
            h,
            w,
            out_h: output_size_from_scale(h, sh),
            out_w: output_size_from_scale(w, sw),
            scale_h: Some(sh),
            scale_w: Some(sw),
        };
        g.validate_for("interpolate")?;
        Ok(g)
    }

    /// Checks that input and output heights and widths are positive and any scale factor is positive
    /// and finite.
    pub fn validate(&self) -> Result<()> {
        self.validate_for("interpolate")
    }

    fn validate_for(&self, op: &'static str) -> Result<()> {
        ensure!(
            self.h > 0 && self.w > 0,
            op,
            "input height and width must be positive, got {} × {}",
            self.h,
            self.w
        );
        ensure!(
            self.out_h > 0 && self.out_w > 0,
            op,
            "output size must be positive, got {} × {} (input {} × {}, scale_factor {:?} × {:?})",
            self.out_h,
            self.out_w,
            self.h,
            self.w,
            self.scale_h,
            self.scale_w
        );
        for s in [self.scale_h, self.scale_w].into_iter().flatten() {
            ensure!(
                s.is_finite() && s > 0.0,
                op,
                "scale_factor must be positive and finite, got {s}"
            );
        }
        Ok(())
    }

    /// Number of input elements.
    pub fn input_len(&self) -> usize {
        self.n * self.c * self.h * self.w
    }

    /// For nearest resampling, the source row of every output row and the source column of
    /// every output column ([`nearest_source_index`]).
    pub fn nearest_sources(&self) -> (Vec<usize>, Vec<usize>) {
        let rows = (0..self.out_h)
            .map(|i| nearest_source_index(i, self.h, self.out_h, self.scale_h))
            .collect();
        let cols = (0..self.out_w)
            .map(|j| nearest_source_index(j, self.w, self.out_w, self.scale_w))
            .collect();
        (rows, cols)
    }

    /// Number of output elements.
    pub fn output_len(&self) -> usize {
        self.n * self.c * self.out_h * self.out_w
    }
}

/// PyTorch's `compute_scales_value<float>`: `(float)(1.0 / scale)` when a positive scale factor is
/// given, otherwise `(float)in / out`. Nearest interpolation always uses this `f32` value.
pub fn nearest_scale(input: usize, output: usize, scale: Option<f64>) -> f32 {
    match scale {
        Some(s) if s > 0.0 => (1.0 / s) as f32,
        _ => input as f32 / output as f32,
    }
}

/// PyTorch's `nearest_idx` (mode `'nearest'`): the identity when `out == in`, `dst >> 1` when
/// `out == 2 · in`, otherwise `min(floorf(dst · scale), in - 1)` with the `f32` scale of
/// [`nearest_scale`] and the product taken in `f32`.
pub fn nearest_source_index(dst: usize, input: usize, output: usize, scale: Option<f64>) -> usize {
    if output == input {
        dst
    } else if output == 2 * input {
        dst >> 1
    } else {
        let s = nearest_scale(input, output, scale);
        ((dst as f32 * s).floor() as usize).min(input - 1)
    }
}

/// The two taps and weights of one bilinear output coordinate: `out = l0 · in[i0] + l1 · in[i1]`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct LinearTap<T> {
    /// Lower source index.
    pub i0: usize,
    /// Upper source index (`i0 + 1`, or `i0` at the last input position).
    pub i1: usize,
    /// Weight of `i0`, `1 - l1`.
    pub l0: T,
    /// Weight of `i1`, `src - i0` clamped to `[0, 1]`.
    pub l1: T,
}

/// PyTorch's `area_pixel_compute_scale` in the accumulator type (`T` here; PyTorch's `opmath_t` is
/// `f32` for `f32` inputs): with `align_corners`, `(in - 1) / (out - 1)` (0 when `out == 1`; the scale
/// factor is ignored); otherwise `1 / scale` when a scale factor is given, else `in / out`.
pub fn linear_scale<T: Float>(
    input: usize,
    output: usize,
    align_corners: bool,
    scale: Option<f64>,
) -> T {
    if align_corners {
        if output > 1 {
            T::from_usize(input - 1) / T::from_usize(output - 1)
        } else {
            T::ZERO
        }
    } else {
        match scale {
            Some(s) if s > 0.0 => T::from_f64(1.0 / s),
            _ => T::from_usize(input) / T::from_usize(output),
        }
    }
}

/// PyTorch's `compute_source_index_and_lambda` for linear modes, with the coordinate computed in `T`:
/// when `out == in` the tap is the identity (`i0 = i1 = dst`, weights 1 and 0); otherwise
/// `src = scale · dst` with `align_corners`, else `src = max(scale · (dst + 0.5) - 0.5, 0)`;
/// `i0 = min(floor(src), in - 1)`, `i1 = i0 + 1` unless `i0 = in - 1`, `l1 = clamp(src - i0, 0, 1)`,
/// `l0 = 1 - l1` (PyTorch truncates `src` to an integer, the same as the floor since `src >= 0`).
pub fn linear_tap<T: Float>(
    dst: usize,
    input: usize,
    output: usize,
    align_corners: bool,
    scale: Option<f64>,
) -> LinearTap<T> {
    if output == input {
        return LinearTap {
            i0: dst,
            i1: dst,
            l0: T::ONE,
            l1: T::ZERO,
        };
    }
    let ratio = linear_scale::<T>(input, output, align_corners, scale);
    let src = if align_corners {
        ratio * T::from_usize(dst)
    } else {
        let s = ratio * (T::from_usize(dst) + T::from_f64(0.5)) - T::from_f64(0.5);
        if s < T::ZERO {
            T::ZERO
        } else {
            s
        }
    };
    let i0 = (src.floor().to_f64() as usize).min(input - 1);
    let l1 = (src - T::from_usize(i0)).max(T::ZERO).min(T::ONE);
    let i1 = if i0 < input - 1 { i0 + 1 } else { i0 };
    LinearTap {
        i0,
        i1,
        l0: T::ONE - l1,
        l1,
    }
}

fn linear_table<T: Float>(
    input: usize,
    output: usize,
    align_corners: bool,
    scale: Option<f64>,
) -> Vec<LinearTap<T>> {
    (0..output)
        .map(|o| linear_tap(o, input, output, align_corners, scale))
        .collect()
}

/// `Some(rep)` when the nearest column map `cols` of an input `w` wide repeats every input column
/// `rep` times in order (an integer upscale of the width, `cols[j] = j / rep`), else `None`.
fn width_repeat(cols: &[usize], w: usize) -> Option<usize> {
    let rep = cols.len() / w.max(1);
    (rep > 0 && cols.len() == rep * w && cols.iter().enumerate().all(|(j, &c)| c == j / rep))
        .then_some(rep)
}

/// Nearest upsampling/downsampling forward, as PyTorch's `upsample_nearest2d`:
/// `out[i, j] = in[nearest_source_index(i), nearest_source_index(j)]`.
pub fn upsample_nearest2d_forward<T: Float>(g: &InterpGeometry, x: &[T]) -> Result<Vec<T>> {
    const OP: &str = "upsample_nearest2d";
    g.validate_for(OP)?;
    check_len(OP, "input", x.len(), g.input_len())?;
    let (rows, cols) = g.nearest_sources();
    if g.output_len() == 0 {
        return Ok(Vec::new());
    }
    let (w, ow) = (g.w, g.out_w);
    // An integer upscale of the width (every input column repeated `rep` times, the common ×2):
    // rows are filled run by run instead of gathered column by column.
    let repeat = width_repeat(&cols, w);
    let fill = |out: &mut [MaybeUninit<T>]| {
        out.par_chunks_mut(g.out_h * ow)
            .zip(x.par_chunks(g.h * w))
            .for_each(|(o, plane)| {
                dispatch(
                    #[inline(always)]
                    || nearest_plane(plane, o, &rows, &cols, w, ow, repeat),
                )
            });
    };
    // SAFETY: the output is `n·c` planes of `out_h` rows of `ow` (one per input plane, which
    // `check_len` matched); `nearest_plane` writes every element of each.
    Ok(unsafe { crate::ops::written_vec(g.output_len(), fill) })
}

/// One output plane `o` (`rows.len() × ow`) of [`upsample_nearest2d_forward`] from input plane
/// `plane` (`… × w`): every row is either copied in full from the row above (same input row),
/// filled in `w` runs of `rep` when the width is an integer upscale (`ow = rep·w`; ×2 on its own
/// loop, which vectorises), or gathered through the column map `cols`.
#[inline(always)]
fn nearest_plane<T: Float>(
    plane: &[T],
    o: &mut [MaybeUninit<T>],
    rows: &[usize],
    cols: &[usize],
    w: usize,
    ow: usize,
    repeat: Option<usize>,
) {
    for (oh, &ih) in rows.iter().enumerate() {
        let (done, rest) = o.split_at_mut(oh * ow);
        let orow = &mut rest[..ow];
        if oh > 0 && rows[oh - 1] == ih {
            // The same input row as the output row above: copy that row.
            let prev = &done[(oh - 1) * ow..];
            // SAFETY: `prev` (written in the previous iteration) and `orow` are `ow`
            // elements each, in disjoint halves of the split.
            unsafe { std::ptr::copy_nonoverlapping(prev.as_ptr(), orow.as_mut_ptr(), ow) };
            continue;
        }
        let src = &plane[ih * w..ih * w + w];
        match repeat {
            Some(2) => {
                for (pair, &v) in orow.chunks_exact_mut(2).zip(src) {
                    pair[0].write(v);
                    pair[1].write(v);
                }
            }
            Some(rep) => {
                for (run, &v) in orow.chunks_exact_mut(rep).zip(src) {
                    run.iter_mut().for_each(|d| {
                        d.write(v);
                    });
                }
            }
            None => {
                for (&iw, v) in cols.iter().zip(orow.iter_mut()) {
                    v.write(src[iw]);
                }
            }
        }
    }
}

/// Nearest interpolation backward, as PyTorch's `upsample_nearest2d_backward`: every output gradient
/// is added to the input its forward copied from.
pub fn upsample_nearest2d_backward<T: Float>(g: &InterpGeometry, dy: &[T]) -> Result<Vec<T>> {
    const OP: &str = "upsample_nearest2d_backward";
    g.validate_for(OP)?;
    check_len(OP, "grad_output", dy.len(), g.output_len())?;
    let (rows, cols) = g.nearest_sources();
    let mut dx = vec![T::ZERO; g.input_len()];
    if dx.is_empty() {
        return Ok(dx);
    }
    let (w, ow) = (g.w, g.out_w);
    // An integer upscale of the width adds each run of `rep` gradients into one input column,
    // in the same order as the general scatter (so the sums are bit-identical).
    let repeat = width_repeat(&cols, w);
    dx.par_chunks_mut(g.h * w)
        .zip(dy.par_chunks(g.out_h * ow))
        .for_each(|(d, gy)| {
            for (&ih, grow) in rows.iter().zip(gy.chunks_exact(ow)) {
                let dst = &mut d[ih * w..ih * w + w];
                match repeat {
                    Some(2) => {
                        // Pairs of a fixed size, so the loop vectorises (de-interleaving loads).
                        for (t, pair) in dst.iter_mut().zip(grow.chunks_exact(2)) {
                            *t = *t + pair[0] + pair[1];
                        }
                    }
                    Some(rep) => {
                        for (t, run) in dst.iter_mut().zip(grow.chunks_exact(rep)) {
                            for &v in run {
                                *t += v;
                            }
                        }
                    }
                    None => {
                        for (&iw, &v) in cols.iter().zip(grow) {
                            dst[iw] += v;
                        }
                    }
                }
            }
        });
    Ok(dx)
}

fn hinterp<T: Float>(src: &[T], cols: &[LinearTap<T>], dst: &mut [T]) {
    for (c, d) in cols.iter().zip(dst.iter_mut()) {
        *d = c.l0 * src[c.i0] + c.l1 * src[c.i1];
    }
}

/// Bilinear interpolation forward, as PyTorch's `upsample_bilinear2d` on CPU: with the row tap
/// `(i0, i1, a0, a1)` and column tap `(j0, j1, b0, b1)` of [`linear_tap`],
/// `out = a0 · (b0 · in[i0, j0] + b1 · in[i0, j1]) + a1 · (b0 · in[i1, j0] + b1 · in[i1, j1])`,
/// evaluated in that order in `T` (PyTorch's order; coordinates in PyTorch's `opmath_t`, which is
/// `T` for `f32` and `f64`).
pub fn upsample_bilinear2d_forward<T: Float>(
    g: &InterpGeometry,
    x: &[T],
    align_corners: bool,
) -> Result<Vec<T>> {
    const OP: &str = "upsample_bilinear2d";
    g.validate_for(OP)?;
    check_len(OP, "input", x.len(), g.input_len())?;
    let rows = linear_table::<T>(g.h, g.out_h, align_corners, g.scale_h);
    let cols = linear_table::<T>(g.w, g.out_w, align_corners, g.scale_w);
    if g.output_len() == 0 {
        return Ok(Vec::new());
    }
    let (w, ow) = (g.w, g.out_w);
    let fill = |out: &mut [MaybeUninit<T>]| {
        out.par_chunks_mut(g.out_h * ow)
            .zip(x.par_chunks(g.h * w))
            .for_each_init(
                || [vec![T::ZERO; ow], vec![T::ZERO; ow]],
                |bufs, (o, plane)| {
                    // Two cached horizontally interpolated input rows, keyed by input row index.
                    let mut keys = [usize::MAX; 2];
                    for (r, orow) in rows.iter().zip(o.chunks_exact_mut(ow)) {
                        for (key, other) in [(r.i0, r.i1), (r.i1, r.i0)] {
                            if keys[0] != key && keys[1] != key {
                                let victim = if keys[0] == other { 1 } else { 0 };
                                hinterp(&plane[key * w..key * w + w], &cols, &mut bufs[victim]);
                                keys[victim] = key;
                            }
                        }
                        let a = &bufs[if keys[0] == r.i0 { 0 } else { 1 }];
                        let b = &bufs[if keys[0] == r.i1 { 0 } else { 1 }];
                        for ((v, &p), &q) in orow.iter_mut().zip(a.iter()).zip(b.iter()) {
                            v.write(r.l0 * p + r.l1 * q);
                        }
                    }
                },
            );
    };
    // SAFETY: the output is `n·c` planes of `out_h` rows of `ow` (one per input plane, which
    // `check_len` matched), every row is zipped with the two `ow`-long row buffers and written in
    // full.
    Ok(unsafe { crate::ops::written_vec(g.output_len(), fill) })
}

/// Bilinear interpolation backward, as PyTorch's `upsample_bilinear2d_backward`: each output gradient
/// `g` adds `a0·b0·g`, `a0·b1·g`, `a1·b0·g`, `a1·b1·g` to its four taps (the adjoint of
/// [`upsample_bilinear2d_forward`]).
pub fn upsample_bilinear2d_backward<T: Float>(
    g: &InterpGeometry,
    dy: &[T],
    align_corners: bool,
) -> Result<Vec<T>> {
    const OP: &str = "upsample_bilinear2d_backward";
    g.validate_for(OP)?;
    check_len(OP, "grad_output", dy.len(), g.output_len())?;
    let rows = linear_table::<T>(g.h, g.out_h, align_corners, g.scale_h);
    let cols = linear_table::<T>(g.w, g.out_w, align_corners, g.scale_w);
    let mut dx = vec![T::ZERO; g.input_len()];
    if dx.is_empty() {
        return Ok(dx);
    }
    let (w, ow) = (g.w, g.out_w);
    // Separably: each output row's gradient is first spread over one input-width row (the
    // column taps, two scatters per element instead of four), which is then added to its two
    // input rows with the row weights (two vector passes of width w).
    dx.par_chunks_mut(g.h * w)
        .zip(dy.par_chunks(g.out_h * ow))
        .for_each_init(
            || vec![T::ZERO; w],
            |row, (d, gy)| {
                for (r, grow) in rows.iter().zip(gy.chunks_exact(ow)) {
                    row.fill(T::ZERO);
                    for (c, &v) in cols.iter().zip(grow) {
                        row[c.i0] += c.l0 * v;
                        row[c.i1] += c.l1 * v;
                    }
                    for (dst, &v) in d[r.i0 * w..r.i0 * w + w].iter_mut().zip(row.iter()) {
                        *dst += r.l0 * v;
                    }
                    for (dst, &v) in d[r.i1 * w..r.i1 * w + w].iter_mut().zip(row.iter()) {
                        *dst += r.l1 * v;
                    }
                }
            },
        );
    Ok(dx)
}
