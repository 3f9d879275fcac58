//! Joint crops: fixed box, centre, random and KITTI bottom-centre.

use fathom_tensor::{Result, Rng, Tensor};

use super::{bad, check, chw, map_sample, Transform};
use crate::Sample;

/// Crops every map of `s` to rows `top..top + h`, cols `left..left + w` and shifts the
/// principal point (`cx −= left`, `cy −= top`). `op` names the calling transform in errors.
pub(crate) fn crop_sample(
    op: &'static str,
    s: Sample,
    top: usize,
    left: usize,
    h: usize,
    w: usize,
) -> Result<Sample> {
    let (ih, iw) = check(op, &s)?;
    if h == 0 || w == 0 || top + h > ih || left + w > iw {
        return Err(bad(
            op,
            &s.name,
            format!(
                "crop rows {top}..{} cols {left}..{} does not fit a {ih}×{iw} sample",
                top + h,
                left + w
            ),
        ));
    }
    let mut s = map_sample(s, |_, t| crop_tensor(t, top, left, h, w))?;
    if let Some(k) = s.intrinsics.as_mut() {
        k.cx -= left as f64;
        k.cy -= top as f64;
    }
    Ok(s)
}

fn crop_tensor(
    t: &Tensor<f32>,
    top: usize,
    left: usize,
    h: usize,
    w: usize,
) -> Result<Tensor<f32>> {
    let (c, ih, iw) = chw(t);
    let src = t.data();
    let mut out = Vec::with_capacity(c * h * w);
    for ch in 0..c {
        for y in top..top + h {
            out.extend_from_slice(&src[(ch * ih + y) * iw + left..][..w]);
        }
    }
    Tensor::from_vec(out, &[c, h, w])
}

/// Python's `round` (ties to even) of `x / 2`, as torchvision and FastDepth centre crops use.
fn half_round(x: usize) -> usize {
    (x as f64 / 2.0).round_ties_even() as usize
}

/// A fixed crop box: rows `top..top + h`, cols `left..left + w` (sparse-to-dense's
/// `Crop(i, j, h, w)`).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Crop {
    /// First row.
    pub top: usize,
    /// First column.
    pub left: usize,
    /// Output height.
    pub h: usize,
    /// Output width.
    pub w: usize,
}

impl Transform for Crop {
    fn apply(&self, s: Sample, _rng: &mut Rng) -> Result<Sample> {
        crop_sample("Crop", s, self.top, self.left, self.h, self.w)
    }
    fn name(&self) -> &str {
        "Crop"
    }
}

/// Centre crop to `h×w`: `top = round((H − h)/2)`, `left = round((W − w)/2)` with Python's
/// round-half-to-even, as torchvision's and FastDepth's `CenterCrop`.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct CenterCrop {
    /// Output height.
    pub h: usize,
    /// Output width.
    pub w: usize,
}

impl CenterCrop {
    /// A centre crop to `h×w`.
    pub fn new(h: usize, w: usize) -> Self {
        CenterCrop { h, w }
    }
}

impl Transform for CenterCrop {
    fn apply(&self, s: Sample, _rng: &mut Rng) -> Result<Sample> {
        let (ih, iw) = check("CenterCrop", &s)?;
        let top = half_round(ih.saturating_sub(self.h));
        let left = half_round(iw.saturating_sub(self.w));
        crop_sample("CenterCrop", s, top, left, self.h, self.w)
    }
    fn name(&self) -> &str {
        "CenterCrop"
    }
}

/// Random crop to `h×w`: `top` uniform in `0..=H − h`, then `left` uniform in `0..=W − w`.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct RandomCrop {
    /// Output height.
    pub h: usize,
    /// Output width.
    pub w: usize,
}

impl RandomCrop {
    /// A random crop to `h×w`.
    pub fn new(h: usize, w: usize) -> Self {
        RandomCrop { h, w }
    }
}

impl Transform for RandomCrop {
    fn apply(&self, s: Sample, rng: &mut Rng) -> Result<Sample> {
        let (ih, iw) = check("RandomCrop", &s)?;
        if self.h > ih || self.w > iw {
            return Err(bad(
                "RandomCrop",
                &s.name,
                format!(
                    "crop {}×{} is larger than the {ih}×{iw} sample",
                    self.h, self.w
                ),
            ));
        }
        let top = rng.below((ih - self.h + 1) as u64) as usize;
        let left = rng.below((iw - self.w + 1) as u64) as usize;
        crop_sample("RandomCrop", s, top, left, self.h, self.w)
    }
    fn name(&self) -> &str {
        "RandomCrop"
    }
}

/// The conventional KITTI depth crop: bottom-centre `h×w` (default 352×1216), i.e.
/// `top = H − h`, `left = (W − w) / 2` (integer division, as BTS/AdaBins loaders).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct KittiBottomCrop {
    /// Output height.
    pub h: usize,
    /// Output width.
    pub w: usize,
}

impl Default for KittiBottomCrop {
    fn default() -> Self {
        KittiBottomCrop { h: 352, w: 1216 }
    }
}

impl Transform for KittiBottomCrop {
    fn apply(&self, s: Sample, _rng: &mut Rng) -> Result<Sample> {
        let (ih, iw) = check("KittiBottomCrop", &s)?;
        let top = ih.saturating_sub(self.h);
        let left = iw.saturating_sub(self.w) / 2;
        crop_sample("KittiBottomCrop", s, top, left, self.h, self.w)
    }
    fn name(&self) -> &str {
        "KittiBottomCrop"
    }
}
