//! Depth-value transforms: capping (invalidate out-of-range), clamping, random depth scale.

use fathom_tensor::{Result, Rng, Tensor};

use super::{bad, check, Transform};
use crate::Sample;

/// Invalidates depth outside `[min, max]`: such pixels get `depth = 0` and `mask = 0`; sparse and
/// raw depth outside the range become `0` too. (E.g. KITTI evaluation caps at 80 m, NYU at 10 m;
/// use `min` = `1e-3` for the usual `1e-3 < gt`.)
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct DepthCap {
    /// Smallest valid depth, metres.
    pub min: f32,
    /// Largest valid depth, metres.
    pub max: f32,
}

impl DepthCap {
    /// Invalidates depth beyond `max` metres (and non-positive depth).
    pub fn max(max: f32) -> Self {
        DepthCap { min: 0.0, max }
    }
}

fn cap(t: &Tensor<f32>, min: f32, max: f32) -> Tensor<f32> {
    t.map(|v| if v >= min && v <= max { v } else { 0.0 })
}

impl Transform for DepthCap {
    fn apply(&self, mut s: Sample, _rng: &mut Rng) -> Result<Sample> {
        check("DepthCap", &s)?;
        if self.min.is_nan() || self.max.is_nan() || self.min > self.max {
            return Err(bad("DepthCap", &s.name, format!("bad range {self:?}")));
        }
        let (lo, hi) = (self.min, self.max);
        let ok: Vec<bool> = s
            .depth
            .data()
            .iter()
            .map(|&v| v > 0.0 && v >= lo && v <= hi)
            .collect();
        let shape = s.depth.shape().to_vec();
        let depth: Vec<f32> = s
            .depth
            .data()
            .iter()
            .zip(&ok)
            .map(|(&v, &k)| if k { v } else { 0.0 })
            .collect();
        let mask: Vec<f32> = s
            .mask
            .data()
            .iter()
            .zip(&ok)
            .map(|(&m, &k)| if k { m } else { 0.0 })
            .collect();
        s.depth = Tensor::from_vec(depth, &shape)?;
        s.mask = Tensor::from_vec(mask, &shape)?;
        s.sparse = s.sparse.map(|t| cap(&t, lo, hi));
        s.raw_depth = s.raw_depth.map(|t| cap(&t, lo, hi));
        Ok(s)
    }
    fn name(&self) -> &str {
        "DepthCap"
    }
}

/// Clamps nonzero depth into `[min, max]` (zeros, i.e. invalid pixels, stay `0`), as
/// GuideDepth's `clamp(d, D/100, D)` before its inverse-depth target. Applies to depth, sparse
/// and raw depth; the mask is unchanged.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct DepthClamp {
    /// Lower bound, metres.
    pub min: f32,
    /// Upper bound, metres.
    pub max: f32,
}

impl Transform for DepthClamp {
    fn apply(&self, mut s: Sample, _rng: &mut Rng) -> Result<Sample> {
        check("DepthClamp", &s)?;
        if self.min.is_nan() || self.max.is_nan() || self.min > self.max {
            return Err(bad("DepthClamp", &s.name, format!("bad range {self:?}")));
        }
        let (lo, hi) = (self.min, self.max);
        let f = move |v: f32| if v == 0.0 { 0.0 } else { v.clamp(lo, hi) };
        s.depth = s.depth.map(f);
        s.sparse = s.sparse.map(|t| t.map(f));
        s.raw_depth = s.raw_depth.map(|t| t.map(f));
        Ok(s)
    }
    fn name(&self) -> &str {
        "DepthClamp"
    }
}

/// Multiplies depth, sparse depth and raw depth by one factor `U[lo, hi)` (UwDepth's
/// augmentation: GT and the prior mosaic scaled by `U(0.8, 1.2)`); the image is unchanged.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct DepthScale {
    /// Smallest factor.
    pub lo: f64,
    /// Largest factor.
    pub hi: f64,
}

impl Transform for DepthScale {
    fn apply(&self, mut s: Sample, rng: &mut Rng) -> Result<Sample> {
        check("DepthScale", &s)?;
        if !(self.lo > 0.0 && self.lo <= self.hi) {
            return Err(bad("DepthScale", &s.name, format!("bad range {self:?}")));
        }
        let k = rng.uniform(self.lo, self.hi);
        let f = move |v: f32| (v as f64 * k) as f32;
        s.depth = s.depth.map(f);
        s.sparse = s.sparse.map(|t| t.map(f));
        s.raw_depth = s.raw_depth.map(|t| t.map(f));
        Ok(s)
    }
    fn name(&self) -> &str {
        "DepthScale"
    }
}
