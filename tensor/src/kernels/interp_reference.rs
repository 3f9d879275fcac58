//! Per-element reference loops for [`super::interp`]: the PyTorch coordinate formulas are written
//! out again inline for every output element (no tables, no row cache). Used by the tests.

use super::interp::InterpGeometry;
use crate::Float;

fn nearest_ref(dst: usize, input: usize, output: usize, scale: Option<f64>) -> usize {
    if output == input {
        return dst;
    }
    if output == 2 * input {
        return dst / 2;
    }
    let s: f32 = match scale {
        Some(s) if s > 0.0 => (1.0 / s) as f32,
        _ => (input as f32) / (output as f32),
    };
    let src = (dst as f32 * s).floor() as usize;
    if src > input - 1 {
        input - 1
    } else {
        src
    }
}

/// Reference nearest interpolation, one output element at a time. Panics on a wrong input length.
pub fn upsample_nearest2d_forward_ref<T: Float>(g: &InterpGeometry, x: &[T]) -> Vec<T> {
    assert_eq!(x.len(), g.input_len());
    let mut out = Vec::with_capacity(g.output_len());
    for p in 0..g.n * g.c {
        for i in 0..g.out_h {
            for j in 0..g.out_w {
                let ih = nearest_ref(i, g.h, g.out_h, g.scale_h);
                let iw = nearest_ref(j, g.w, g.out_w, g.scale_w);
                out.push(x[p * g.h * g.w + ih * g.w + iw]);
            }
        }
    }
    out
}

fn linear_ref<T: Float>(
    dst: usize,
    input: usize,
    output: usize,
    align: bool,
    scale: Option<f64>,
) -> (usize, usize, T, T) {
    if input == output {
        return (dst, dst, T::ONE, T::ZERO);
    }
    let src = if align {
        if output == 1 {
            T::ZERO
        } else {
            T::from_usize(dst) * (T::from_usize(input - 1) / T::from_usize(output - 1))
        }
    } else {
        let ratio = match scale {
            Some(s) if s > 0.0 => T::from_f64(1.0 / s),
            _ => T::from_usize(input) / T::from_usize(output),
        };
        let s = (T::from_usize(dst) + T::from_f64(0.5)) * ratio - T::from_f64(0.5);
        if s < T::ZERO {
            T::ZERO
        } else {
            s
        }
    };
    let mut i0 = src.floor().to_f64() as usize;
    if i0 > input - 1 {
        i0 = input - 1;
    }
    let i1 = (i0 + 1).min(input - 1);
    let mut l1 = src - T::from_usize(i0);
    if l1 < T::ZERO {
        l1 = T::ZERO;
    }
    if l1 > T::ONE {
        l1 = T::ONE;
    }
    (i0, i1, T::ONE - l1, l1)
}

/// Reference bilinear interpolation, one output element at a time with the four taps gathered
/// directly. Panics on a wrong input length.
pub fn upsample_bilinear2d_forward_ref<T: Float>(
    g: &InterpGeometry,
    x: &[T],
    align_corners: bool,
) -> Vec<T> {
    assert_eq!(x.len(), g.input_len());
    let mut out = Vec::with_capacity(g.output_len());
    for p in 0..g.n * g.c {
        let at = |i: usize, j: usize| x[p * g.h * g.w + i * g.w + j];
        for i in 0..g.out_h {
            let (h0, h1, a0, a1) = linear_ref::<T>(i, g.h, g.out_h, align_corners, g.scale_h);
            for j in 0..g.out_w {
                let (w0, w1, b0, b1) = linear_ref::<T>(j, g.w, g.out_w, align_corners, g.scale_w);
                let top = b0 * at(h0, w0) + b1 * at(h0, w1);
                let bottom = b0 * at(h1, w0) + b1 * at(h1, w1);
                out.push(a0 * top + a1 * bottom);
            }
        }
    }
    out
}
