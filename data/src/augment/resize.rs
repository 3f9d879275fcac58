//! Joint resizes: to a size, by a fixed factor, and random scale (depth divided by the scale).

use fathom_tensor::{Result, Rng};

use super::resample::{resize_image, resize_nearest, resize_sparse, ImageInterp};
use super::{bad, check, map_sample, MapKind, Transform};
use crate::Sample;

/// Resizes every map of `s` to `oh×ow`: `rgb` with `mode` (clamped to `[0, 1]`), depth, masks
/// and raw depth with nearest neighbour, sparse depth by [`resize_sparse`]. Intrinsics follow
/// the centre-to-centre rule: `fx ← fx·sx`, `cx ← (cx + 0.5)·sx − 0.5` (same for y), with
/// `sx = ow / W`, `sy = oh / H`. Depth values are *not* changed.
pub(crate) fn resize_sample(
    op: &'static str,
    s: Sample,
    oh: usize,
    ow: usize,
    mode: ImageInterp,
) -> Result<Sample> {
    let (h, w) = check(op, &s)?;
    if oh == 0 || ow == 0 {
        return Err(bad(
            op,
            &s.name,
            format!("cannot resize {h}×{w} to {oh}×{ow}"),
        ));
    }
    if (oh, ow) == (h, w) {
        return Ok(s);
    }
    let mut s = map_sample(s, |kind, t| match kind {
        MapKind::Rgb => {
            let r = resize_image(t, oh, ow, mode)?;
            Ok(if mode == ImageInterp::Bicubic {
                r.map(|v| v.clamp(0.0, 1.0))
            } else {
                r
            })
        }
        MapKind::Sparse => resize_sparse(t, oh, ow),
        _ => resize_nearest(t, oh, ow),
    })?;
    if let Some(k) = s.intrinsics.as_mut() {
        let sx = ow as f64 / w as f64;
        let sy = oh as f64 / h as f64;
        k.fx *= sx;
        k.fy *= sy;
        k.cx = (k.cx + 0.5) * sx - 0.5;
        k.cy = (k.cy + 0.5) * sy - 0.5;
    }
    Ok(s)
}

/// Resize to `h×w` (aspect ratio not kept). See [`ImageInterp`] for the image modes; depth and
/// masks use nearest neighbour and sparse depth is scattered so points are kept.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Resize {
    /// Output height.
    pub h: usize,
    /// Output width.
    pub w: usize,
    /// Interpolation of `rgb`.
    pub mode: ImageInterp,
}

impl Resize {
    /// A resize to `h×w` with `mode` for `rgb`.
    pub fn new(h: usize, w: usize, mode: ImageInterp) -> Self {
        Resize { h, w, mode }
    }
}

impl Transform for Resize {
    fn apply(&self, s: Sample, _rng: &mut Rng) -> Result<Sample> {
        resize_sample("Resize", s, self.h, self.w, self.mode)
    }
    fn name(&self) -> &str {
        "Resize"
    }
}

/// Output size of a resize of `n` by `f`: `round(n·f)`, at least 1.
fn scaled(n: usize, f: f64) -> usize {
    ((n as f64 * f).round() as usize).max(1)
}

/// Resize by a fixed factor to `round(H·f)×round(W·f)`; depth values unchanged (a change of
/// resolution, e.g. FastDepth's `Resize(250/480)`).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ResizeBy {
    /// Scale factor.
    pub factor: f64,
    /// Interpolation of `rgb`.
    pub mode: ImageInterp,
}

impl Transform for ResizeBy {
    fn apply(&self, s: Sample, _rng: &mut Rng) -> Result<Sample> {
        let (h, w) = check("ResizeBy", &s)?;
        if !(self.factor.is_finite() && self.factor > 0.0) {
            return Err(bad(
                "ResizeBy",
                &s.name,
                format!("bad factor {}", self.factor),
            ));
        }
        resize_sample(
            "ResizeBy",
            s,
            scaled(h, self.factor),
            scaled(w, self.factor),
            self.mode,
        )
    }
    fn name(&self) -> &str {
        "ResizeBy"
    }
}

/// Random zoom: draws `s ~ U[lo, hi)`, resizes to `round(H·s)×round(W·s)` and divides depth,
/// sparse depth and raw depth by `s` (the sparse-to-dense / FastDepth convention: enlarging the
/// image by `s` is like moving the camera `s` times closer).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RandomScale {
    /// Smallest scale.
    pub lo: f64,
    /// Largest scale.
    pub hi: f64,
    /// Interpolation of `rgb`.
    pub mode: ImageInterp,
}

impl RandomScale {
    /// A random scale in `[lo, hi)` with `mode` for `rgb`.
    pub fn new(lo: f64, hi: f64, mode: ImageInterp) -> Self {
        RandomScale { lo, hi, mode }
    }
}

impl Transform for RandomScale {
    fn apply(&self, s: Sample, rng: &mut Rng) -> Result<Sample> {
        let (h, w) = check("RandomScale", &s)?;
        if !(self.lo > 0.0 && self.lo <= self.hi && self.hi.is_finite()) {
            return Err(bad(
                "RandomScale",
                &s.name,
                format!("bad scale range [{}, {})", self.lo, self.hi),
            ));
        }
        let f = rng.uniform(self.lo, self.hi);
        let mut s = resize_sample("RandomScale", s, scaled(h, f), scaled(w, f), self.mode)?;
        let inv = |v: f32| (v as f64 / f) as f32;
        s.depth = s.depth.map(inv);
        s.sparse = s.sparse.map(|t| t.map(inv));
        s.raw_depth = s.raw_depth.map(|t| t.map(inv));
        Ok(s)
    }
    fn name(&self) -> &str {
        "RandomScale"
    }
}
