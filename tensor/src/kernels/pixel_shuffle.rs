//! Pixel shuffle (depth to space) and pixel unshuffle (space to depth) over NCHW, as PyTorch's
//! `pixel_shuffle` / `pixel_unshuffle`. Each is a permutation, so the backward of one is the other.

use rayon::prelude::*;

use super::pool::check_len;
use crate::{ensure, Float, Result};

/// The input of a pixel shuffle or unshuffle: an NCHW tensor and the factor `r`
/// (`upscale_factor` or `downscale_factor`). The backward rules take the forward's geometry.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct PixelShuffleGeometry {
    /// Batch.
    pub n: usize,
    /// Channels.
    pub c: usize,
    /// Height.
    pub h: usize,
    /// Width.
    pub w: usize,
    /// The factor `r`.
    pub factor: usize,
}

impl PixelShuffleGeometry {
    /// The geometry of an `n × c × h × w` input with factor `r`.
    pub fn new(n: usize, c: usize, h: usize, w: usize, factor: usize) -> Self {
        PixelShuffleGeometry { n, c, h, w, factor }
    }
}

/// `pixel_shuffle(x, r)`: `(n, c, h, w) → (n, c / r², h·r, w·r)` with
/// `out[n, k, i·r + a, j·r + b] = in[n, k·r² + a·r + b, i, j]` (PyTorch's rule). Fails unless
/// `r > 0` and `c` is divisible by `r²`.
pub fn pixel_shuffle<T: Float>(g: &PixelShuffleGeometry, x: &[T]) -> Result<Vec<T>> {
    let PixelShuffleGeometry {
        n,
        c,
        h,
        w,
        factor: r,
    } = *g;
    const OP: &str = "pixel_shuffle";
    ensure!(r > 0, OP, "upscale_factor must be positive, got {r}");
    ensure!(
        c % (r * r) == 0,
        OP,
        "channels {c} must be divisible by upscale_factor² = {}",
        r * r
    );
    check_len(OP, "input", x.len(), n * c * h * w)?;
    let (oh, ow) = (h * r, w * r);
    let mut out = vec![T::ZERO; x.len()];
    let plane = oh * ow;
    if plane == 0 || out.is_empty() {
        return Ok(out);
    }
    // One output plane per (n, k); its source is the r² consecutive input planes k·r² ...
    out.par_chunks_mut(plane)
        .zip(x.par_chunks(r * r * h * w))
        .for_each(|(o, src)| {
            for a in 0..r {
                for b in 0..r {
                    let s = &src[(a * r + b) * h * w..(a * r + b + 1) * h * w];
                    for i in 0..h {
                        let orow = &mut o[(i * r + a) * ow..(i * r + a + 1) * ow];
                        for (j, &v) in s[i * w..(i + 1) * w].iter().enumerate() {
                            orow[j * r + b] = v;
                        }
                    }
                }
            }
        });
    Ok(out)
}

/// `pixel_unshuffle(x, r)`: `(n, c, h, w) → (n, c·r², h / r, w / r)`, the inverse of
/// [`pixel_shuffle`]: `out[n, k·r² + a·r + b, i, j] = in[n, k, i·r + a, j·r + b]`. Fails unless
/// `r > 0` and `h` and `w` are divisible by `r`.
pub fn pixel_unshuffle<T: Float>(g: &PixelShuffleGeometry, x: &[T]) -> Result<Vec<T>> {
    let PixelShuffleGeometry {
        n,
        c,
        h,
        w,
        factor: r,
    } = *g;
    const OP: &str = "pixel_unshuffle";
    ensure!(r > 0, OP, "downscale_factor must be positive, got {r}");
    ensure!(
        h % r == 0 && w % r == 0,
        OP,
        "height {h} and width {w} must be divisible by downscale_factor {r}"
    );
    check_len(OP, "input", x.len(), n * c * h * w)?;
    let (oh, ow) = (h / r, w / r);
    let mut out = vec![T::ZERO; x.len()];
    if h * w == 0 || out.is_empty() {
        return Ok(out);
    }
    out.par_chunks_mut(r * r * oh * ow)
        .zip(x.par_chunks(h * w))
        .for_each(|(o, src)| {
            for a in 0..r {
                for b in 0..r {
                    let d = &mut o[(a * r + b) * oh * ow..(a * r + b + 1) * oh * ow];
                    for i in 0..oh {
                        let srow = &src[(i * r + a) * w..(i * r + a + 1) * w];
                        for (j, v) in d[i * ow..(i + 1) * ow].iter_mut().enumerate() {
                            *v = srow[j * r + b];
                        }
                    }
                }
            }
        });
    Ok(out)
}

/// Backward of [`pixel_shuffle`] for a forward input of shape `(n, c, h, w)`: `dy` has shape
/// `(n, c / r², h·r, w·r)` and the gradient is `pixel_unshuffle(dy, r)`.
pub fn pixel_shuffle_backward<T: Float>(g: &PixelShuffleGeometry, dy: &[T]) -> Result<Vec<T>> {
    let PixelShuffleGeometry {
        n,
        c,
        h,
        w,
        factor: r,
    } = *g;
    const OP: &str = "pixel_shuffle_backward";
    ensure!(r > 0, OP, "upscale_factor must be positive, got {r}");
    ensure!(
        c % (r * r) == 0,
        OP,
        "channels {c} must be divisible by upscale_factor² = {}",
        r * r
    );
    pixel_unshuffle(
        &PixelShuffleGeometry::new(n, c / (r * r), h * r, w * r, r),
        dy,
    )
}

/// Backward of [`pixel_unshuffle`] for a forward input of shape `(n, c, h, w)`: `dy` has shape
/// `(n, c·r², h / r, w / r)` and the gradient is `pixel_shuffle(dy, r)`.
pub fn pixel_unshuffle_backward<T: Float>(g: &PixelShuffleGeometry, dy: &[T]) -> Result<Vec<T>> {
    let PixelShuffleGeometry {
        n,
        c,
        h,
        w,
        factor: r,
    } = *g;
    const OP: &str = "pixel_unshuffle_backward";
    ensure!(r > 0, OP, "downscale_factor must be positive, got {r}");
    ensure!(
        h % r == 0 && w % r == 0,
        OP,
        "height {h} and width {w} must be divisible by downscale_factor {r}"
    );
    pixel_shuffle(
        &PixelShuffleGeometry::new(n, c * r * r, h / r, w / r, r),
        dy,
    )
}
