//! 2-D pooling over NCHW planes: max (with argmax indices), min, average, adaptive average and global
//! average pooling, forward and backward, with PyTorch's shape and divisor rules.
//!
//! Every kernel works on contiguous row-major slices and runs in parallel (rayon) over the `n · c`
//! planes. Window bounds are computed once per output row and once per output column, so the inner
//! loops carry no bounds arithmetic. [`super::pool_reference`] holds the obvious loops these kernels
//! are tested against.

use rayon::prelude::*;

use crate::{ensure, Float, Result};

/// Checks that a slice has the length its shape implies.
pub(crate) fn check_len(op: &'static str, what: &str, got: usize, want: usize) -> Result<()> {
    ensure!(
        got == want,
        op,
        "{what} has {got} elements, expected {want}"
    );
    Ok(())
}

/// PyTorch's `pooling_output_shape` for one spatial dimension:
/// `out = floor((in + 2p - d(k-1) - 1 + (ceil_mode ? s-1 : 0)) / s) + 1`, and with `ceil_mode`, when
/// the last window would start at or past `in + p` (entirely in the right padding), `out -= 1`.
///
/// The division rounds towards negative infinity (`div_rtn`), so the result can be zero or negative
/// for a kernel larger than the padded input; [`Pool2dGeometry::validate`] rejects those.
pub fn pooling_output_size(
    input: usize,
    k: usize,
    s: usize,
    p: usize,
    d: usize,
    ceil_mode: bool,
) -> i64 {
    let (input, k, s, p, d) = (input as i64, k as i64, s as i64, p as i64, d as i64);
    let num = input + 2 * p - d * (k - 1) - 1 + if ceil_mode { s - 1 } else { 0 };
    let mut out = num.div_euclid(s) + 1;
    if ceil_mode && (out - 1) * s >= input + p {
        out -= 1;
    }
    out
}

/// The shape and parameters of a 2-D pooling over an `n × c × h × w` input, as PyTorch's
/// `max_pool2d` / `avg_pool2d` take them: kernel `kh × kw`, `stride`, symmetric zero `padding`,
/// `dilation` (max pooling only) and `ceil_mode`. Pairs are `(height, width)`.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Pool2dGeometry {
    /// Batch size.
    pub n: usize,
    /// Channels.
    pub c: usize,
    /// Input height.
    pub h: usize,
    /// Input width.
    pub w: usize,
    /// Kernel height.
    pub kh: usize,
    /// Kernel width.
    pub kw: usize,
    /// Stride `(sh, sw)`.
    pub stride: (usize, usize),
    /// Zero padding `[top, bottom, left, right]`, the same on both sides of each axis (as
    /// PyTorch's `(ph, pw)`).
    pub padding: [usize; 4],
    /// Dilation `(dh, dw)`; must be `(1, 1)` for average pooling.
    pub dilation: (usize, usize),
    /// Round the output size up instead of down (PyTorch `ceil_mode`).
    pub ceil_mode: bool,
}

impl Pool2dGeometry {
    /// A geometry with PyTorch's defaults: stride equal to the kernel, no padding, dilation 1,
    /// `ceil_mode = false`.
    pub fn new(n: usize, c: usize, h: usize, w: usize, kh: usize, kw: usize) -> Self {
        Pool2dGeometry {
            n,
            c,
            h,
            w,
            kh,
            kw,
            stride: (kh, kw),
            padding: [0, 0, 0, 0],
            dilation: (1, 1),
            ceil_mode: false,
        }
    }

    /// Checks the parameters as PyTorch's `pool2d_shape_check` does: kernel, stride and dilation
    /// positive, input height and width positive, padding at most half the kernel
    /// (`padding <= kernel / 2`, integer division) and an output of at least 1 × 1.
    pub fn validate(&self) -> Result<()> {
        self.validate_for("pool2d")
    }

    pub(crate) fn validate_for(&self, op: &'static str) -> Result<()> {
        let g = self;
        ensure!(
            g.padding[0] == g.padding[1] && g.padding[2] == g.padding[3],
            op,
            "pooling pads both sides alike (PyTorch's padding = (ph, pw)), got [top, bottom, left, right] = {:?}",
            g.padding
        );
        ensure!(
            g.kh > 0 && g.kw > 0,
            op,
            "kernel_size must be positive, got ({}, {})",
            g.kh,
            g.kw
        );
        ensure!(
            g.stride.0 > 0 && g.stride.1 > 0,
            op,
            "stride must be positive, got ({}, {})",
            g.stride.0,
            g.stride.1
        );
        ensure!(
            g.dilation.0 > 0 && g.dilation.1 > 0,
            op,
            "dilation must be positive, got ({}, {})",
            g.dilation.0,
            g.dilation.1
        );
        ensure!(
            g.h > 0 && g.w > 0,
            op,
            "input height and width must be positive, got {} × {}",
            g.h,
            g.w
        );
        ensure!(
            g.padding[0] <= g.kh / 2 && g.padding[2] <= g.kw / 2,
            op,
            "padding ({}, {}) must be at most half the kernel_size ({}, {})",
            g.padding[0],
            g.padding[2],
            g.kh,
            g.kw
        );
        let oh = pooling_output_size(
            g.h,
            g.kh,
            g.stride.0,
            g.padding[0],
            g.dilation.0,
            g.ceil_mode,
        );
        let ow = pooling_output_size(
            g.w,
            g.kw,
            g.stride.1,
            g.padding[2],
            g.dilation.1,
            g.ceil_mode,
        );
        ensure!(
            oh >= 1 && ow >= 1,
            op,
            "output size is too small: input {} × {}, kernel_size ({}, {}), stride ({}, {}), padding ({}, {}), \
             dilation ({}, {}) give an output of {oh} × {ow}",
            g.h,
            g.w,
            g.kh,
            g.kw,
            g.stride.0,
            g.stride.1,
            g.padding[0],
            g.padding[2],
            g.dilation.0,
            g.dilation.1
        );
        Ok(())
    }

    /// Output height and width by [`pooling_output_size`]; a non-positive size is reported as 0
    /// (such geometries fail [`Pool2dGeometry::validate`]).
    pub fn out_hw(&self) -> (usize, usize) {
        let g = self;
        let oh = pooling_output_size(
            g.h,
            g.kh,
            g.stride.0,
            g.padding[0],
            g.dilation.0,
            g.ceil_mode,
        );
        let ow = pooling_output_size(
            g.w,
            g.kw,
            g.stride.1,
            g.padding[2],
            g.dilation.1,
            g.ceil_mode,
        );
        (oh.max(0) as usize, ow.max(0) as usize)
    }

    /// Number of input elements, `n · c · h · w`.
    pub fn input_len(&self) -> usize {
        self.n * self.c * self.h * self.w
    }

    /// Number of output elements, `n · c · out_h · out_w`.
    pub fn output_len(&self) -> usize {
        let (oh, ow) = self.out_hw();
        self.n * self.c * oh * ow
    }
}

/// The valid taps of one max-pool window along one axis: the first in-bounds input position and the
/// number of taps (`dilation` apart) inside `[0, input)`. As in PyTorch, `first` is the window start
/// advanced by `dilation` until it is non-negative, even when no tap is in bounds.
#[derive(Clone, Copy)]
struct Taps {
    first: usize,
    count: usize,
}

fn max_taps(out: usize, input: usize, k: usize, s: usize, p: usize, d: usize) -> Vec<Taps> {
    (0..out)
        .map(|o| {
            let mut start = (o * s) as i64 - p as i64;
            let end = (start + ((k - 1) * d) as i64 + 1).min(input as i64);
            while start < 0 {
                start += d as i64;
            }
            let count = if start < end {
                ((end - start) as usize).div_ceil(d)
            } else {
                0
            };
            Taps {
                first: start as usize,
                count,
            }
        })
        .collect()
}

/// One tap over a run of outputs: PyTorch's update `if (val > max || isnan(val))` for output `k`
/// reading `src[k]`, whose flat index is `base + offs[k]`. For `f32` and `f64` the selects are
/// written as bit masks so that the loop vectorises (LLVM turns the plain form into branches).
#[inline(always)]
fn max_run<T: Float>(ov: &mut [T], iv: &mut [u32], src: &[T], base: u32, offs: &[u32]) {
    use std::any::TypeId;
    if TypeId::of::<T>() == TypeId::of::<f32>() {
        let (ov, src): (&mut [f32], &[f32]) =
            (bytemuck::cast_slice_mut(ov), bytemuck::cast_slice(src));
        let len = ov.len();
        let (iv, src, offs) = (&mut iv[..len], &src[..len], &offs[..len]);
        for k in 0..len {
            let (v, cur) = (src[k], ov[k]);
            #[allow(clippy::eq_op)]
            let m = 0u32.wrapping_sub(((v > cur) | (v != v)) as u32);
            ov[k] = f32::from_bits((v.to_bits() & m) | (cur.to_bits() & !m));
            let idx = base.wrapping_add(offs[k]);
            iv[k] = (idx & m) | (iv[k] & !m);
        }
    } else if TypeId::of::<T>() == TypeId::of::<f64>() {
        let (ov, src): (&mut [f64], &[f64]) =
            (bytemuck::cast_slice_mut(ov), bytemuck::cast_slice(src));
        let len = ov.len();
        let (iv, src, offs) = (&mut iv[..len], &src[..len], &offs[..len]);
        for k in 0..len {
            let (v, cur) = (src[k], ov[k]);
            #[allow(clippy::eq_op)]
            let m = 0u64.wrapping_sub(((v > cur) | (v != v)) as u64);
            ov[k] = f64::from_bits((v.to_bits() & m) | (cur.to_bits() & !m));
            let idx = base.wrapping_add(offs[k]);
            iv[k] = (idx & m as u32) | (iv[k] & !(m as u32));
        }
    } else {
        for (((o, i), &v), &off) in ov.iter_mut().zip(iv.iter_mut()).zip(src).zip(offs) {
            if v > *o || v.is_nan() {
                *o = v;
                *i = base + off;
            }
        }
    }
}

/// Max pooling forward, as PyTorch's `max_pool2d(..., return_indices=True)` on CPU.
///
/// Returns the pooled values (`n × c × out_h × out_w`) and, for each, the flat index `ih · w + iw` of
/// the chosen input inside its `h × w` plane. Padding is never chosen (it acts as −∞). Windows are
/// scanned row by row and a value replaces the running maximum when `val > max || isnan(val)`: the
/// first maximum wins ties, and a NaN in the window is the result (the last NaN in scan order gives
/// the index). A window of only −∞ reports its first in-bounds position.
pub fn max_pool2d_forward<T: Float>(g: &Pool2dGeometry, x: &[T]) -> Result<(Vec<T>, Vec<u32>)> {
    const OP: &str = "max_pool2d";
    g.validate_for(OP)?;
    check_len(OP, "input", x.len(), g.input_len())?;
    ensure!(
        g.h * g.w <= u32::MAX as usize,
        OP,
        "plane of {} × {} is too large for u32 indices",
        g.h,
        g.w
    );
    let (oh, ow) = g.out_hw();
    let (w, ohw) = (g.w, oh * ow);
    let rows = max_taps(oh, g.h, g.kh, g.stride.0, g.padding[0], g.dilation.0);
    let cols = max_taps(ow, g.w, g.kw, g.stride.1, g.padding[2], g.dilation.1);
    let (dh, dw) = g.dilation;
    let mut out = vec![T::ZERO; g.output_len()];
    let mut idx = vec![0u32; g.output_len()];
    if ohw == 0 {
        return Ok((out, idx));
    }
    // Output columns whose window lies fully inside the input form one contiguous run [lo, hi):
    // there every tap is valid, so the taps can be applied to the whole run at once (independent
    // outputs in the inner loop instead of one long dependency chain per output).
    let (sw, kw) = (g.stride.1, g.kw);
    let full = |j: usize| j * sw >= g.padding[2] && cols[j].count == kw;
    let lo = (0..ow).find(|&j| full(j)).unwrap_or(ow);
    let hi = (lo..ow).find(|&j| !full(j)).unwrap_or(ow);
    // With a stride s > 1 each plane is first split into s column phases (phase q holds columns
    // q, q + s, q + 2s, ...), so that one tap over a run of outputs reads a contiguous slice and
    // the compare-and-select loop vectorises.
    let (h, pl) = (g.h, w.div_ceil(sw));
    let offs: Vec<u32> = (0..hi - lo).map(|k| (k * sw) as u32).collect();
    out.par_chunks_mut(ohw)
        .zip(idx.par_chunks_mut(ohw))
        .zip(x.par_chunks(h * w))
        .for_each_init(Vec::new, |phases: &mut Vec<T>, ((o, id), plane)| {
            if sw > 1 && lo < hi {
                // Every element a run reads is rewritten for each plane, so stale data is harmless.
                phases.resize(sw * h * pl, T::ZERO);
                for ih in 0..h {
                    let line = &plane[ih * w..ih * w + w];
                    if sw == 2 {
                        let (even, odd) = phases.split_at_mut(h * pl);
                        let (e, o) = (
                            &mut even[ih * pl..(ih + 1) * pl],
                            &mut odd[ih * pl..(ih + 1) * pl],
                        );
                        for ((pair, a), b) in
                            line.chunks_exact(2).zip(e.iter_mut()).zip(o.iter_mut())
                        {
                            *a = pair[0];
                            *b = pair[1];
                        }
                        if w % 2 == 1 {
                            e[pl - 1] = line[w - 1];
                        }
                    } else {
                        for q in 0..sw.min(w) {
                            let dst = &mut phases[(q * h + ih) * pl..(q * h + ih + 1) * pl];
                            for (d, &v) in dst.iter_mut().zip(line[q..].iter().step_by(sw)) {
                                *d = v;
                            }
                        }
                    }
                }
            }
            for (r, (orow, irow)) in rows
                .iter()
                .zip(o.chunks_exact_mut(ow).zip(id.chunks_exact_mut(ow)))
            {
                for j in (0..lo).chain(hi..ow) {
                    let c = cols[j];
                    let mut best = T::NEG_INFINITY;
                    let mut bi = r.first * w + c.first;
                    for t in 0..r.count {
                        let base = (r.first + t * dh) * w + c.first;
                        for (u, &v) in plane[base..].iter().step_by(dw).take(c.count).enumerate() {
                            let take = v > best || v.is_nan();
                            best = if take { v } else { best };
                            bi = if take { base + u * dw } else { bi };
                        }
                    }
                    orow[j] = best;
                    irow[j] = bi as u32;
                }
                if lo >= hi {
                    continue;
                }
                let (ob, ib) = (&mut orow[lo..hi], &mut irow[lo..hi]);
                let len = ob.len();
                ob.fill(T::NEG_INFINITY);
                for (iv, c) in ib.iter_mut().zip(&cols[lo..hi]) {
                    *iv = (r.first * w + c.first) as u32;
                }
                for t in 0..r.count {
                    let ih = r.first + t * dh;
                    for kj in 0..kw {
                        // Input column of the run's first output for this tap; output lo + k reads
                        // column off + k·s, i.e. element off / s + k of phase off % s.
                        let off = cols[lo].first + kj * dw;
                        let base = (ih * w + off) as u32;
                        let src = if sw == 1 {
                            &plane[ih * w + off..ih * w + off + len]
                        } else {
                            let row = ((off % sw) * h + ih) * pl + off / sw;
                            &phases[row..row + len]
                        };
                        max_run(ob, ib, src, base, &offs);
                    }
                }
            }
        });
    Ok((out, idx))
}

/// Max pooling backward, as PyTorch's `max_pool2d_with_indices_backward`: each output gradient is
/// added to the input position its index names (`dx[plane][indices[i]] += dy[i]`), so positions
/// chosen by several overlapping windows accumulate.
///
/// A window with no in-bounds tap (possible with dilation, e.g. `w = 1, k = 2, p = 1, d = 2`) has
/// the constant output −∞ and its gradient is dropped; PyTorch reports an index past the plane for
/// such windows, which this kernel accepts and ignores. Any other index outside the `h × w` plane is
/// an error.
pub fn max_pool2d_backward<T: Float>(
    g: &Pool2dGeometry,
    dy: &[T],
    indices: &[u32],
) -> Result<Vec<T>> {
    const OP: &str = "max_pool2d_backward";
    g.validate_for(OP)?;
    check_len(OP, "grad_output", dy.len(), g.output_len())?;
    check_len(OP, "indices", indices.len(), g.output_len())?;
    let hw = g.h * g.w;
    let (oh, ow) = g.out_hw();
    let ohw = oh * ow;
    let rows = max_taps(oh, g.h, g.kh, g.stride.0, g.padding[0], g.dilation.0);
    let cols = max_taps(ow, g.w, g.kw, g.stride.1, g.padding[2], g.dilation.1);
    let mut dx = vec![T::ZERO; g.input_len()];
    if ohw == 0 || hw == 0 {
        return Ok(dx);
    }
    dx.par_chunks_mut(hw)
        .zip(dy.par_chunks(ohw).zip(indices.par_chunks(ohw)))
        .try_for_each(|(d, (gy, id))| {
            for (r, (grow, irow)) in rows
                .iter()
                .zip(gy.chunks_exact(ow).zip(id.chunks_exact(ow)))
            {
                for (c, (&v, &i)) in cols.iter().zip(grow.iter().zip(irow)) {
                    if r.count == 0 || c.count == 0 {
                        continue;
                    }
                    let i = i as usize;
                    ensure!(
                        i < hw,
                        OP,
                        "index {i} is outside the {} × {} input plane",
                        g.h,
                        g.w
                    );
                    d[i] += v;
                }
            }
            Ok(())
        })?;
    Ok(dx)
}

/// Min pooling forward, defined as `-max_pool2d(-x)`: the values are the window minima and the
/// indices the argmin positions under the same scan rule (first minimum wins ties, NaN propagates;
/// padding acts as +∞ and is never chosen).
pub fn min_pool2d_forward<T: Float>(g: &Pool2dGeometry, x: &[T]) -> Result<(Vec<T>, Vec<u32>)> {
    let neg: Vec<T> = x.iter().map(|&v| -v).collect();
    let (mut y, idx) = max_pool2d_forward(g, &neg)?;
    y.iter_mut().for_each(|v| *v = -*v);
    Ok((y, idx))
}

/// Min pooling backward: the derivative of `-max_pool2d(-x)` is the scatter-add of `dy` at the
/// argmin indices, i.e. [`max_pool2d_backward`] with the indices of [`min_pool2d_forward`].
pub fn min_pool2d_backward<T: Float>(
    g: &Pool2dGeometry,
    dy: &[T],
    indices: &[u32],
) -> Result<Vec<T>> {
    max_pool2d_backward(g, dy, indices)
}

/// One average-pool window along one axis: the clamped input range `[lo, hi)` and PyTorch's
/// unclamped extent (the window clipped to `[-p, in + p)`) used by `count_include_pad`.
#[derive(Clone, Copy)]
struct AvgSpan {
    lo: usize,
    hi: usize,
    padded: usize,
}

fn avg_spans(out: usize, input: usize, k: usize, s: usize, p: usize) -> Vec<AvgSpan> {
    (0..out)
        .map(|o| {
            let start = (o * s) as i64 - p as i64;
            let end = (start + k as i64).min((input + p) as i64);
            let padded = (end - start) as usize;
            let lo = start.max(0) as usize;
            let hi = (end.min(input as i64)).max(lo as i64) as usize;
            AvgSpan { lo, hi, padded }
        })
        .collect()
}

fn check_avg(op: &'static str, g: &Pool2dGeometry) -> Result<()> {
    g.validate_for(op)?;
    ensure!(
        g.dilation == (1, 1),
        op,
        "average pooling has no dilation, got dilation ({}, {})",
        g.dilation.0,
        g.dilation.1
    );
    Ok(())
}

/// Average pooling forward, as PyTorch's `avg_pool2d` (no `divisor_override`) on CPU.
///
/// For output `(oh, ow)`: `hstart = oh·s - p`, `hend = min(hstart + k, h + p)`, the pool size
/// `(hend - hstart)·(wend - wstart)` is taken *before* clamping the window to the input, then the
/// window is clamped to `[0, h) × [0, w)`. The sum over the clamped window (scanned row by row) is
/// divided by the pool size when `count_include_pad`, otherwise by the clamped window's area. An
/// empty clamped window gives 0. Dilation must be `(1, 1)`.
pub fn avg_pool2d_forward<T: Float>(
    g: &Pool2dGeometry,
    x: &[T],
    count_include_pad: bool,
) -> Result<Vec<T>> {
    const OP: &str = "avg_pool2d";
    check_avg(OP, g)?;
    check_len(OP, "input", x.len(), g.input_len())?;
    let (oh, ow) = g.out_hw();
    let (w, ohw) = (g.w, oh * ow);
    let rows = avg_spans(oh, g.h, g.kh, g.stride.0, g.padding[0]);
    let cols = avg_spans(ow, g.w, g.kw, g.stride.1, g.padding[2]);
    let mut out = vec![T::ZERO; g.output_len()];
    if ohw == 0 {
        return Ok(out);
    }
    out.par_chunks_mut(ohw)
        .zip(x.par_chunks(g.h * w))
        .for_each(|(o, plane)| {
            for (r, orow) in rows.iter().zip(o.chunks_exact_mut(ow)) {
                for (c, ov) in cols.iter().zip(orow.iter_mut()) {
                    if r.lo >= r.hi || c.lo >= c.hi {
                        *ov = T::ZERO;
                        continue;
                    }
                    let mut sum = T::ZERO;
                    for ih in r.lo..r.hi {
                        for &v in &plane[ih * w + c.lo..ih * w + c.hi] {
                            sum += v;
                        }
                    }
                    let div = if count_include_pad {
                        r.padded * c.padded
                    } else {
                        (r.hi - r.lo) * (c.hi - c.lo)
                    };
                    *ov = sum / T::from_usize(div);
                }
            }
        });
    Ok(out)
}

/// Average pooling backward, as PyTorch's `avg_pool2d_backward`: each output gradient divided by the
/// same divisor as in [`avg_pool2d_forward`] is added to every input of its clamped window.
pub fn avg_pool2d_backward<T: Float>(
    g: &Pool2dGeometry,
    dy: &[T],
    count_include_pad: bool,
) -> Result<Vec<T>> {
    const OP: &str = "avg_pool2d_backward";
    check_avg(OP, g)?;
    check_len(OP, "grad_output", dy.len(), g.output_len())?;
    let (oh, ow) = g.out_hw();
    let (w, ohw, hw) = (g.w, oh * ow, g.h * g.w);
    let rows = avg_spans(oh, g.h, g.kh, g.stride.0, g.padding[0]);
    let cols = avg_spans(ow, g.w, g.kw, g.stride.1, g.padding[2]);
    let mut dx = vec![T::ZERO; g.input_len()];
    if ohw == 0 || hw == 0 {
        return Ok(dx);
    }
    dx.par_chunks_mut(hw)
        .zip(dy.par_chunks(ohw))
        .for_each(|(d, gy)| {
            for (r, grow) in rows.iter().zip(gy.chunks_exact(ow)) {
                for (c, &gv) in cols.iter().zip(grow) {
                    if r.lo >= r.hi || c.lo >= c.hi {
                        continue;
                    }
                    let div = if count_include_pad {
                        r.padded * c.padded
                    } else {
                        (r.hi - r.lo) * (c.hi - c.lo)
                    };
                    let share = gv / T::from_usize(div);
                    for ih in r.lo..r.hi {
                        for v in &mut d[ih * w + c.lo..ih * w + c.hi] {
                            *v += share;
                        }
                    }
                }
            }
        });
    Ok(dx)
}

/// Adaptive average pooling of an NCHW input to `out_h × out_w` (global pooling: 1 × 1).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct AdaptivePool2dGeometry {
    /// Batch.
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
}

impl AdaptivePool2dGeometry {
    /// Pooling of an `n × c × h × w` input to `out_h × out_w`.
    pub fn new(n: usize, c: usize, h: usize, w: usize, out_h: usize, out_w: usize) -> Self {
        AdaptivePool2dGeometry {
            n,
            c,
            h,
            w,
            out_h,
            out_w,
        }
    }

    /// Global pooling of an `n × c × h × w` input (to 1 × 1).
    pub fn global(n: usize, c: usize, h: usize, w: usize) -> Self {
        Self::new(n, c, h, w, 1, 1)
    }
}

/// PyTorch's adaptive-pool `start_index`: `floor(o · in / out)`.
pub fn adaptive_start(o: usize, out: usize, input: usize) -> usize {
    (o * input) / out
}

/// PyTorch's adaptive-pool `end_index`: `ceil((o + 1) · in / out)`.
pub fn adaptive_end(o: usize, out: usize, input: usize) -> usize {
    ((o + 1) * input).div_ceil(out)
}

/// Checks an adaptive pooling geometry and the input length.
fn check_adaptive(op: &'static str, len: usize, g: &AdaptivePool2dGeometry) -> Result<()> {
    let AdaptivePool2dGeometry {
        n,
        c,
        h,
        w,
        out_h: oh,
        out_w: ow,
    } = *g;
    ensure!(
        h > 0 && w > 0,
        op,
        "input height and width must be positive, got {h} × {w}"
    );
    ensure!(
        oh > 0 && ow > 0,
        op,
        "output_size must be positive, got ({oh}, {ow})"
    );
    check_len(op, "input", len, n * c * h * w)
}

/// Adaptive average pooling forward, as PyTorch's `adaptive_avg_pool2d` on CPU: output `(i, j)`
/// averages rows `[floor(i·h/oh), ceil((i+1)·h/oh))` and columns `[floor(j·w/ow), ceil((j+1)·w/ow))`;
/// the sum is divided by the window height and then by its width (`sum / kh / kw`), as PyTorch does.
pub fn adaptive_avg_pool2d_forward<T: Float>(
    g: &AdaptivePool2dGeometry,
    x: &[T],
) -> Result<Vec<T>> {
    let AdaptivePool2dGeometry {
        n,
        c,
        h,
        w,
        out_h: oh,
        out_w: ow,
    } = *g;
    const OP: &str = "adaptive_avg_pool2d";
    check_adaptive(OP, x.len(), g)?;
    let rows: Vec<(usize, usize)> = (0..oh)
        .map(|i| (adaptive_start(i, oh, h), adaptive_end(i, oh, h)))
        .collect();
    let cols: Vec<(usize, usize)> = (0..ow)
        .map(|j| (adaptive_start(j, ow, w), adaptive_end(j, ow, w)))
        .collect();
    let mut out = vec![T::ZERO; n * c * oh * ow];
    if out.is_empty() {
        return Ok(out);
    }
    out.par_chunks_mut(oh * ow)
        .zip(x.par_chunks(h * w))
        .for_each(|(o, plane)| {
            for (&(h0, h1), orow) in rows.iter().zip(o.chunks_exact_mut(ow)) {
                for (&(w0, w1), ov) in cols.iter().zip(orow.iter_mut()) {
                    let mut sum = T::ZERO;
                    for ih in h0..h1 {
                        for &v in &plane[ih * w + w0..ih * w + w1] {
                            sum += v;
                        }
                    }
                    *ov = sum / T::from_usize(h1 - h0) / T::from_usize(w1 - w0);
                }
            }
        });
    Ok(out)
}

/// Adaptive average pooling backward, as PyTorch's `adaptive_avg_pool2d_backward` on CPU: each output
/// gradient, divided by the window height and then its width, is added to every input of its window
/// (windows overlap when `h` is not a multiple of `oh`, and the contributions accumulate).
pub fn adaptive_avg_pool2d_backward<T: Float>(
    g: &AdaptivePool2dGeometry,
    dy: &[T],
) -> Result<Vec<T>> {
    let AdaptivePool2dGeometry {
        n,
        c,
        h,
        w,
        out_h: oh,
        out_w: ow,
    } = *g;
    const OP: &str = "adaptive_avg_pool2d_backward";
    ensure!(
        h > 0 && w > 0,
        OP,
        "input height and width must be positive, got {h} × {w}"
    );
    ensure!(
        oh > 0 && ow > 0,
        OP,
        "output_size must be positive, got ({oh}, {ow})"
    );
    check_len(OP, "grad_output", dy.len(), n * c * oh * ow)?;
    let rows: Vec<(usize, usize)> = (0..oh)
        .map(|i| (adaptive_start(i, oh, h), adaptive_end(i, oh, h)))
        .collect();
    let cols: Vec<(usize, usize)> = (0..ow)
        .map(|j| (adaptive_start(j, ow, w), adaptive_end(j, ow, w)))
        .collect();
    let mut dx = vec![T::ZERO; n * c * h * w];
    if dx.is_empty() {
        return Ok(dx);
    }
    dx.par_chunks_mut(h * w)
        .zip(dy.par_chunks(oh * ow))
        .for_each(|(d, gy)| {
            for (&(h0, h1), grow) in rows.iter().zip(gy.chunks_exact(ow)) {
                for (&(w0, w1), &gv) in cols.iter().zip(grow) {
                    let share = gv / T::from_usize(h1 - h0) / T::from_usize(w1 - w0);
                    for ih in h0..h1 {
                        for v in &mut d[ih * w + w0..ih * w + w1] {
                            *v += share;
                        }
                    }
                }
            }
        });
    Ok(dx)
}

/// Global average pooling forward: `adaptive_avg_pool2d(x, (1, 1))`, one value per `(n, c)` plane,
/// computed directly as `sum / h / w` (the same rounding as the adaptive kernel).
pub fn global_avg_pool2d_forward<T: Float>(g: &AdaptivePool2dGeometry, x: &[T]) -> Result<Vec<T>> {
    let (h, w) = (g.h, g.w);
    const OP: &str = "global_avg_pool2d";
    ensure!(
        g.out_h == 1 && g.out_w == 1,
        OP,
        "global pooling outputs 1 × 1, got a geometry of {} × {}",
        g.out_h,
        g.out_w
    );
    check_adaptive(OP, x.len(), g)?;
    let (fh, fw) = (T::from_usize(h), T::from_usize(w));
    Ok(x.par_chunks(h * w)
        .map(|p| p.iter().copied().sum::<T>() / fh / fw)
        .collect())
}

/// Global average pooling backward: every input of plane `p` receives `dy[p] / h / w`.
pub fn global_avg_pool2d_backward<T: Float>(
    g: &AdaptivePool2dGeometry,
    dy: &[T],
) -> Result<Vec<T>> {
    let AdaptivePool2dGeometry { n, c, h, w, .. } = *g;
    const OP: &str = "global_avg_pool2d_backward";
    ensure!(
        h > 0 && w > 0,
        OP,
        "input height and width must be positive, got {h} × {w}"
    );
    check_len(OP, "grad_output", dy.len(), n * c)?;
    let (fh, fw) = (T::from_usize(h), T::from_usize(w));
    let mut dx = vec![T::ZERO; n * c * h * w];
    dx.par_chunks_mut(h * w)
        .zip(dy.par_iter())
        .for_each(|(d, &g)| d.fill(g / fh / fw));
    Ok(dx)
}
