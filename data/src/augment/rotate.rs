//! Joint rotation about the image centre.

use fathom_tensor::{Result, Rng, Tensor};

use super::resample::ImageInterp;
use super::{bad, check, chw, map_sample, MapKind, Transform};
use crate::Sample;

/// Rotation by an angle drawn uniformly from `[lo, hi)` degrees, counter-clockwise as displayed
/// (torchvision and `scipy.ndimage.rotate` sign), about the image centre `((W−1)/2, (H−1)/2)`,
/// keeping the size (`reshape=False`).
///
/// `rgb` uses `mode` ([`ImageInterp::Bilinear`] by default; [`ImageInterp::Bicubic`] is treated
/// as bilinear); depth, mask, sparse, raw depth and object mask always use nearest neighbour, so
/// no depth is invented. Pixels whose source falls outside the image are `0` in every map
/// (invalid depth, black image).
///
/// Intrinsics are left unchanged. This is exact only when the principal point is the image
/// centre: then the rotation equals a roll of the camera about its optical axis, which keeps `K`
/// (the extrinsics change, which a sample does not hold). Otherwise it is an approximation.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Rotate {
    /// Smallest angle, degrees.
    pub lo: f64,
    /// Largest angle, degrees.
    pub hi: f64,
    /// Interpolation of `rgb`.
    pub mode: ImageInterp,
}

impl Rotate {
    /// A rotation by `U[−max_deg, max_deg)` degrees with bilinear `rgb`.
    pub fn new(max_deg: f64) -> Self {
        Rotate {
            lo: -max_deg,
            hi: max_deg,
            mode: ImageInterp::Bilinear,
        }
    }

    /// The same rotation with `mode` for `rgb`.
    pub fn with_mode(mut self, mode: ImageInterp) -> Self {
        self.mode = mode;
        self
    }
}

impl Transform for Rotate {
    fn apply(&self, s: Sample, rng: &mut Rng) -> Result<Sample> {
        check("Rotate", &s)?;
        if !(self.lo <= self.hi && self.lo.is_finite() && self.hi.is_finite()) {
            return Err(bad(
                "Rotate",
                &s.name,
                format!("bad angle range [{}, {})", self.lo, self.hi),
            ));
        }
        let deg = rng.uniform(self.lo, self.hi);
        rotate_sample(s, deg, self.mode)
    }
    fn name(&self) -> &str {
        "Rotate"
    }
}

/// Rotates every map of `s` by `deg` degrees as [`Rotate`] does.
pub fn rotate_sample(s: Sample, deg: f64, mode: ImageInterp) -> Result<Sample> {
    check("Rotate", &s)?;
    let (sin, cos) = deg.to_radians().sin_cos();
    map_sample(s, |kind, t| {
        let nearest = kind != MapKind::Rgb || mode == ImageInterp::Nearest;
        Ok(rotate_tensor(t, sin, cos, nearest))
    })
}

fn rotate_tensor(t: &Tensor<f32>, sin: f64, cos: f64, nearest: bool) -> Tensor<f32> {
    let (c, h, w) = chw(t);
    let src = t.data();
    let (cx, cy) = ((w as f64 - 1.0) / 2.0, (h as f64 - 1.0) / 2.0);
    let mut out = vec![0.0f32; c * h * w];
    for y in 0..h {
        let dy = y as f64 - cy;
        for x in 0..w {
            let dx = x as f64 - cx;
            // Inverse map: the source of output pixel (x, y).
            let sx = cx + dx * cos - dy * sin;
            let sy = cy + dx * sin + dy * cos;
            let o = y * w + x;
            if nearest {
                let (ix, iy) = ((sx + 0.5).floor(), (sy + 0.5).floor());
                if ix >= 0.0 && iy >= 0.0 && ix < w as f64 && iy < h as f64 {
                    let i = iy as usize * w + ix as usize;
                    for ch in 0..c {
                        out[ch * h * w + o] = src[ch * h * w + i];
                    }
                }
            } else {
                let (fx, fy) = (sx.floor(), sy.floor());
                if fx < -1.0 || fy < -1.0 || fx >= w as f64 || fy >= h as f64 {
                    continue;
                }
                let (lx, ly) = ((sx - fx) as f32, (sy - fy) as f32);
                let (x0, y0) = (fx as i64, fy as i64);
                let taps = [
                    (x0, y0, (1.0 - lx) * (1.0 - ly)),
                    (x0 + 1, y0, lx * (1.0 - ly)),
                    (x0, y0 + 1, (1.0 - lx) * ly),
                    (x0 + 1, y0 + 1, lx * ly),
                ];
                for ch in 0..c {
                    let plane = &src[ch * h * w..][..h * w];
                    let mut acc = 0.0f32;
                    for &(px, py, wt) in &taps {
                        if wt != 0.0 && px >= 0 && py >= 0 && (px as usize) < w && (py as usize) < h
                        {
                            acc += wt * plane[py as usize * w + px as usize];
                        }
                    }
                    out[ch * h * w + o] = acc;
                }
            }
        }
    }
    Tensor::from_vec(out, &[c, h, w]).expect("same shape")
}
