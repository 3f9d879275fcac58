//! Obvious, serial reference loops for the pooling kernels of [`super::pool`]: every window tap is
//! visited and bounds-checked one by one, exactly as PyTorch's rules are written. Used by the tests.

use super::pool::{adaptive_end, adaptive_start, AdaptivePool2dGeometry, Pool2dGeometry};
use crate::Float;

/// Reference max pooling: visits every tap `(ki, kj)` of every window, skips padding, and replaces
/// the maximum when `val > max || isnan(val)` (PyTorch's rule). The default index is the first
/// in-bounds tap position. Panics on an invalid geometry or a wrong input length.
pub fn max_pool2d_forward_ref<T: Float>(g: &Pool2dGeometry, x: &[T]) -> (Vec<T>, Vec<u32>) {
    g.validate().expect("valid geometry");
    assert_eq!(x.len(), g.input_len());
    let (oh, ow) = g.out_hw();
    let (h, w) = (g.h as i64, g.w as i64);
    let mut out = Vec::with_capacity(g.output_len());
    let mut idx = Vec::with_capacity(g.output_len());
    for plane in 0..g.n * g.c {
        let base = plane * g.h * g.w;
        for i in 0..oh {
            for j in 0..ow {
                let hs = (i * g.stride.0) as i64 - g.padding[0] as i64;
                let ws = (j * g.stride.1) as i64 - g.padding[2] as i64;
                // First in-bounds start, as PyTorch's `while (ih0 < 0) ih0 += dilation`.
                let mut h0 = hs;
                while h0 < 0 {
                    h0 += g.dilation.0 as i64;
                }
                let mut w0 = ws;
                while w0 < 0 {
                    w0 += g.dilation.1 as i64;
                }
                let mut best = T::NEG_INFINITY;
                let mut bi = h0 * w + w0;
                for ki in 0..g.kh {
                    for kj in 0..g.kw {
                        let ih = hs + (ki * g.dilation.0) as i64;
                        let iw = ws + (kj * g.dilation.1) as i64;
                        if ih < 0 || ih >= h || iw < 0 || iw >= w {
                            continue;
                        }
                        let v = x[base + (ih * w + iw) as usize];
                        if v > best || v.is_nan() {
                            best = v;
                            bi = ih * w + iw;
                        }
                    }
                }
                out.push(best);
                idx.push(bi as u32);
            }
        }
    }
    (out, idx)
}

/// Reference average pooling: PyTorch's divisor rule written out per output element (pool size from
/// the window clipped to `[-p, in + p)`, then clamping to the input). Panics on invalid input.
pub fn avg_pool2d_forward_ref<T: Float>(
    g: &Pool2dGeometry,
    x: &[T],
    count_include_pad: bool,
) -> Vec<T> {
    g.validate().expect("valid geometry");
    assert_eq!(g.dilation, (1, 1));
    assert_eq!(x.len(), g.input_len());
    let (oh, ow) = g.out_hw();
    let (h, w) = (g.h as i64, g.w as i64);
    let (ph, pw) = (g.padding[0] as i64, g.padding[2] as i64);
    let mut out = Vec::with_capacity(g.output_len());
    for plane in 0..g.n * g.c {
        let base = plane * g.h * g.w;
        for i in 0..oh {
            for j in 0..ow {
                let mut hs = (i * g.stride.0) as i64 - ph;
                let mut ws = (j * g.stride.1) as i64 - pw;
                let mut he = (hs + g.kh as i64).min(h + ph);
                let mut we = (ws + g.kw as i64).min(w + pw);
                let pool_size = (he - hs) * (we - ws);
                hs = hs.max(0);
                ws = ws.max(0);
                he = he.min(h);
                we = we.min(w);
                if hs >= he || ws >= we {
                    out.push(T::ZERO);
                    continue;
                }
                let mut sum = T::ZERO;
                for ih in hs..he {
                    for iw in ws..we {
                        sum += x[base + (ih * w + iw) as usize];
                    }
                }
                let div = if count_include_pad {
                    pool_size
                } else {
                    (he - hs) * (we - ws)
                };
                out.push(sum / T::from_usize(div as usize));
            }
        }
    }
    out
}

/// Reference adaptive average pooling (PyTorch's `start_index` / `end_index` windows, `sum / kh / kw`).
pub fn adaptive_avg_pool2d_forward_ref<T: Float>(g: &AdaptivePool2dGeometry, x: &[T]) -> Vec<T> {
    let AdaptivePool2dGeometry {
        n,
        c,
        h,
        w,
        out_h: oh,
        out_w: ow,
    } = *g;
    assert_eq!(x.len(), n * c * h * w);
    let mut out = Vec::with_capacity(n * c * oh * ow);
    for plane in 0..n * c {
        for i in 0..oh {
            for j in 0..ow {
                let (h0, h1) = (adaptive_start(i, oh, h), adaptive_end(i, oh, h));
                let (w0, w1) = (adaptive_start(j, ow, w), adaptive_end(j, ow, w));
                let mut sum = T::ZERO;
                for ih in h0..h1 {
                    for iw in w0..w1 {
                        sum += x[plane * h * w + ih * w + iw];
                    }
                }
                out.push(sum / T::from_usize(h1 - h0) / T::from_usize(w1 - w0));
            }
        }
    }
    out
}
