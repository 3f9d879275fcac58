//! Resampling kernels on `C×H×W` tensors: nearest, bilinear, bicubic and sparse scatter.

use fathom_tensor::{Error, Result, Tensor};

use super::chw;

/// How images (`rgb`) are resampled. Depth and masks always use nearest neighbour.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ImageInterp {
    /// Nearest neighbour with the pixel-centre rule: source `floor((i + 0.5)·in/out)`
    /// (PIL `NEAREST`, `scipy.misc.imresize(..., 'nearest')`, PyTorch `nearest-exact`).
    Nearest,
    /// PyTorch `F.interpolate(mode='bilinear', align_corners=False)`, no antialiasing.
    Bilinear,
    /// PyTorch `F.interpolate(mode='bicubic', align_corners=False)`: Keys cubic with
    /// `a = −0.75`, border pixels replicated, no antialiasing (so not bit-equal to PIL's
    /// antialiased bicubic when downsampling). [`resize_image`] does not clamp; the
    /// transforms clamp `rgb` back to `[0, 1]`.
    Bicubic,
}

fn check3(op: &'static str, t: &Tensor<f32>, oh: usize, ow: usize) -> Result<()> {
    if t.ndim() != 3 || t.numel() == 0 || oh == 0 || ow == 0 {
        return Err(Error::invalid(
            op,
            format!(
                "expected a non-empty C×H×W tensor and a positive size, got shape {:?} to {oh}×{ow}",
                t.shape()
            ),
        ));
    }
    Ok(())
}

/// Nearest-neighbour source index for output `i` (pixel-centre rule).
fn nearest_src(i: usize, n_in: usize, n_out: usize) -> usize {
    let s = ((i as f64 + 0.5) * n_in as f64 / n_out as f64).floor() as usize;
    s.min(n_in - 1)
}

/// Nearest-neighbour resize of a `C×H×W` tensor to `C×oh×ow` (pixel-centre rule, see
/// [`ImageInterp::Nearest`]). Every output value is one of the input's.
pub fn resize_nearest(t: &Tensor<f32>, oh: usize, ow: usize) -> Result<Tensor<f32>> {
    check3("resize_nearest", t, oh, ow)?;
    let (c, h, w) = chw(t);
    let src = t.data();
    let xs: Vec<usize> = (0..ow).map(|x| nearest_src(x, w, ow)).collect();
    let mut out = Vec::with_capacity(c * oh * ow);
    for ch in 0..c {
        for y in 0..oh {
            let row = &src[(ch * h + nearest_src(y, h, oh)) * w..][..w];
            out.extend(xs.iter().map(|&x| row[x]));
        }
    }
    Tensor::from_vec(out, &[c, oh, ow])
}

/// PyTorch's linear source index and weight (align_corners=False, negative clamped to 0).
fn linear_taps(n_in: usize, n_out: usize) -> Vec<(usize, usize, f32)> {
    let scale = n_in as f32 / n_out as f32;
    (0..n_out)
        .map(|i| {
            let real = (scale * (i as f32 + 0.5) - 0.5).max(0.0);
            let i0 = (real.floor() as usize).min(n_in - 1);
            let i1 = (i0 + 1).min(n_in - 1);
            let l = real - i0 as f32;
            (i0, i1, l)
        })
        .collect()
}

fn resize_bilinear(t: &Tensor<f32>, oh: usize, ow: usize) -> Result<Tensor<f32>> {
    let (c, h, w) = chw(t);
    let src = t.data();
    let ys = linear_taps(h, oh);
    let xs = linear_taps(w, ow);
    let mut out = Vec::with_capacity(c * oh * ow);
    for ch in 0..c {
        let plane = &src[ch * h * w..][..h * w];
        for &(y0, y1, ly) in &ys {
            let r0 = &plane[y0 * w..][..w];
            let r1 = &plane[y1 * w..][..w];
            for &(x0, x1, lx) in &xs {
                let top = (1.0 - lx) * r0[x0] + lx * r0[x1];
                let bot = (1.0 - lx) * r1[x0] + lx * r1[x1];
                out.push((1.0 - ly) * top + ly * bot);
            }
        }
    }
    Tensor::from_vec(out, &[c, oh, ow])
}

/// Keys cubic convolution weights for fraction `t` with `a = −0.75` (PyTorch).
fn cubic_weights(t: f32) -> [f32; 4] {
    const A: f32 = -0.75;
    let near = |x: f32| ((A + 2.0) * x - (A + 3.0)) * x * x + 1.0;
    let far = |x: f32| ((A * x - 5.0 * A) * x + 8.0 * A) * x - 4.0 * A;
    [far(t + 1.0), near(t), near(1.0 - t), far(2.0 - t)]
}

fn cubic_taps(n_in: usize, n_out: usize) -> Vec<([usize; 4], [f32; 4])> {
    let scale = n_in as f32 / n_out as f32;
    (0..n_out)
        .map(|i| {
            let real = scale * (i as f32 + 0.5) - 0.5;
            let f = real.floor();
            let t = real - f;
            let base = f as i64;
            let idx = |k: i64| (base + k).clamp(0, n_in as i64 - 1) as usize;
            ([idx(-1), idx(0), idx(1), idx(2)], cubic_weights(t))
        })
        .collect()
}

fn resize_bicubic(t: &Tensor<f32>, oh: usize, ow: usize) -> Result<Tensor<f32>> {
    let (c, h, w) = chw(t);
    let src = t.data();
    let ys = cubic_taps(h, oh);
    let xs = cubic_taps(w, ow);
    let mut out = Vec::with_capacity(c * oh * ow);
    for ch in 0..c {
        let plane = &src[ch * h * w..][..h * w];
        for (yi, yw) in &ys {
            for (xi, xw) in &xs {
                let mut acc = 0.0f32;
                for k in 0..4 {
                    let row = &plane[yi[k] * w..][..w];
                    let r = xw[0] * row[xi[0]]
                        + xw[1] * row[xi[1]]
                        + xw[2] * row[xi[2]]
                        + xw[3] * row[xi[3]];
                    acc += yw[k] * r;
                }
                out.push(acc);
            }
        }
    }
    Tensor::from_vec(out, &[c, oh, ow])
}

/// Resizes a `C×H×W` image to `C×oh×ow` with `mode` (no clamping).
pub fn resize_image(
    t: &Tensor<f32>,
    oh: usize,
    ow: usize,
    mode: ImageInterp,
) -> Result<Tensor<f32>> {
    check3("resize_image", t, oh, ow)?;
    match mode {
        ImageInterp::Nearest => resize_nearest(t, oh, ow),
        ImageInterp::Bilinear => resize_bilinear(t, oh, ow),
        ImageInterp::Bicubic => resize_bicubic(t, oh, ow),
    }
}

/// Target index of source pixel `i` when `n_in` pixels become `n_out` (centre to centre,
/// rounded half up, clamped).
fn scatter_dst(i: usize, n_in: usize, n_out: usize) -> usize {
    let p = (i as f64 + 0.5) * n_out as f64 / n_in as f64 - 0.5;
    ((p + 0.5).floor().max(0.0) as usize).min(n_out - 1)
}

/// Resizes sparse depth (`C×H×W`, `0` = no point) to `C×oh×ow` by scattering: each nonzero
/// point moves to the output pixel nearest its centre (`(i + 0.5)·out/in − 0.5`, rounded);
/// where several points land on one pixel the nearest (smallest) depth wins. Upsampling
/// therefore keeps every point; downsampling loses only points that collide.
pub fn resize_sparse(t: &Tensor<f32>, oh: usize, ow: usize) -> Result<Tensor<f32>> {
    check3("resize_sparse", t, oh, ow)?;
    let (c, h, w) = chw(t);
    let src = t.data();
    let xs: Vec<usize> = (0..w).map(|x| scatter_dst(x, w, ow)).collect();
    let mut out = vec![0.0f32; c * oh * ow];
    for ch in 0..c {
        for y in 0..h {
            let ty = scatter_dst(y, h, oh);
            for x in 0..w {
                let v = src[(ch * h + y) * w + x];
                if v != 0.0 {
                    let o = &mut out[(ch * oh + ty) * ow + xs[x]];
                    if *o == 0.0 || v < *o {
                        *o = v;
                    }
                }
            }
        }
    }
    Tensor::from_vec(out, &[c, oh, ow])
}
