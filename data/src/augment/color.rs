//! Photometric transforms of `rgb` only: colour jitter, per-channel gain, channel permutation.

use fathom_tensor::{Result, Rng, Tensor};

use super::{bad, check, Transform};
use crate::Sample;

/// torchvision `ColorJitter` on `rgb` (other maps untouched).
///
/// Factors are drawn as torchvision's `get_params`: first a random order of the four
/// adjustments (a uniform permutation), then brightness, contrast and saturation factors in
/// `[max(0, 1 − x), 1 + x)` and a hue shift in `[−hue, hue)`, each only when its strength is
/// nonzero (a zero strength draws nothing and is skipped, so all-zero jitter is the identity).
/// The adjustments, each followed by a clamp to `[0, 1]`, are:
/// - brightness `f`: `img·f`;
/// - contrast `f`: blend with the mean of the image's grayscale (`0.299 R + 0.587 G + 0.114 B`);
/// - saturation `f`: blend with the per-pixel grayscale;
/// - hue `h`: in HSV, `H ← (H + h) mod 1`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ColorJitter {
    /// Brightness strength `b ≥ 0`.
    pub brightness: f64,
    /// Contrast strength `c ≥ 0`.
    pub contrast: f64,
    /// Saturation strength `s ≥ 0`.
    pub saturation: f64,
    /// Hue strength in `[0, 0.5]`.
    pub hue: f64,
}

impl ColorJitter {
    /// A jitter with the given strengths.
    pub fn new(brightness: f64, contrast: f64, saturation: f64, hue: f64) -> Self {
        ColorJitter {
            brightness,
            contrast,
            saturation,
            hue,
        }
    }
}

fn gray(r: f32, g: f32, b: f32) -> f32 {
    0.299 * r + 0.587 * g + 0.114 * b
}

/// `clamp(f·a + (1 − f)·b, 0, 1)`, torchvision's `_blend`.
fn blend(a: f32, b: f32, f: f32) -> f32 {
    (f * a + (1.0 - f) * b).clamp(0.0, 1.0)
}

fn rgb_to_hsv(r: f32, g: f32, b: f32) -> (f32, f32, f32) {
    let maxc = r.max(g).max(b);
    let minc = r.min(g).min(b);
    let cr = maxc - minc;
    let s = if maxc > 0.0 { cr / maxc } else { 0.0 };
    if cr == 0.0 {
        return (0.0, s, maxc);
    }
    let h = if maxc == r {
        (g - b) / cr
    } else if maxc == g {
        2.0 + (b - r) / cr
    } else {
        4.0 + (r - g) / cr
    };
    ((h / 6.0).rem_euclid(1.0), s, maxc)
}

fn hsv_to_rgb(h: f32, s: f32, v: f32) -> (f32, f32, f32) {
    let h6 = h * 6.0;
    let i = h6.floor();
    let f = h6 - i;
    let i = (i as i64).rem_euclid(6);
    let p = (v * (1.0 - s)).clamp(0.0, 1.0);
    let q = (v * (1.0 - s * f)).clamp(0.0, 1.0);
    let t = (v * (1.0 - s * (1.0 - f))).clamp(0.0, 1.0);
    match i {
        0 => (v, t, p),
        1 => (q, v, p),
        2 => (p, v, t),
        3 => (p, q, v),
        4 => (t, p, v),
        _ => (v, p, q),
    }
}

fn adjust(rgb: &mut [f32], op: usize, f: f32) {
    let n = rgb.len() / 3;
    let (r, rest) = rgb.split_at_mut(n);
    let (g, b) = rest.split_at_mut(n);
    match op {
        0 => {
            for v in r.iter_mut().chain(g.iter_mut()).chain(b.iter_mut()) {
                *v = blend(*v, 0.0, f);
            }
        }
        1 => {
            let mean = (0..n).map(|i| gray(r[i], g[i], b[i]) as f64).sum::<f64>() / n as f64;
            let m = mean as f32;
            for v in r.iter_mut().chain(g.iter_mut()).chain(b.iter_mut()) {
                *v = blend(*v, m, f);
            }
        }
        2 => {
            for i in 0..n {
                let y = gray(r[i], g[i], b[i]);
                r[i] = blend(r[i], y, f);
                g[i] = blend(g[i], y, f);
                b[i] = blend(b[i], y, f);
            }
        }
        _ => {
            for i in 0..n {
                let (h, s, v) = rgb_to_hsv(r[i], g[i], b[i]);
                let (nr, ng, nb) = hsv_to_rgb((h + f).rem_euclid(1.0), s, v);
                r[i] = nr;
                g[i] = ng;
                b[i] = nb;
            }
        }
    }
}

/// Draws a uniform permutation of `0..n` (Fisher–Yates).
fn permutation(n: usize, rng: &mut Rng) -> Vec<usize> {
    let mut p: Vec<usize> = (0..n).collect();
    rng.shuffle(&mut p);
    p
}

impl ColorJitter {
    /// Applies the jitter to a `3×H×W` image in `[0, 1]`.
    pub fn jitter(&self, rgb: &Tensor<f32>, rng: &mut Rng) -> Result<Tensor<f32>> {
        let strengths = [self.brightness, self.contrast, self.saturation, self.hue];
        if strengths.iter().all(|&x| x == 0.0) {
            return Ok(rgb.clone());
        }
        let order = permutation(4, rng);
        let mut factors = [None; 4];
        for (k, &x) in strengths.iter().enumerate() {
            if x != 0.0 {
                factors[k] = Some(if k == 3 {
                    rng.uniform(-x, x)
                } else {
                    rng.uniform((1.0 - x).max(0.0), 1.0 + x)
                });
            }
        }
        let mut data = rgb.to_vec();
        for op in order {
            if let Some(f) = factors[op] {
                adjust(&mut data, op, f as f32);
            }
        }
        Tensor::from_vec(data, rgb.shape())
    }
}

impl Transform for ColorJitter {
    fn apply(&self, mut s: Sample, rng: &mut Rng) -> Result<Sample> {
        check("ColorJitter", &s)?;
        if !(self.brightness >= 0.0
            && self.contrast >= 0.0
            && self.saturation >= 0.0
            && (0.0..=0.5).contains(&self.hue))
        {
            return Err(bad(
                "ColorJitter",
                &s.name,
                format!("bad strengths {self:?}"),
            ));
        }
        s.rgb = self.jitter(&s.rgb, rng)?;
        Ok(s)
    }
    fn name(&self) -> &str {
        "ColorJitter"
    }
}

/// Per-channel gain: each of R, G, B is multiplied by its own factor `U[lo, hi)` (drawn R, G,
/// B in that order) and clamped to `[0, 1]`, a cheap model of water's wavelength-dependent
/// attenuation.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ChannelGain {
    /// Smallest gain.
    pub lo: f64,
    /// Largest gain.
    pub hi: f64,
}

impl Transform for ChannelGain {
    fn apply(&self, mut s: Sample, rng: &mut Rng) -> Result<Sample> {
        let (h, w) = check("ChannelGain", &s)?;
        if !(self.lo >= 0.0 && self.lo <= self.hi) {
            return Err(bad(
                "ChannelGain",
                &s.name,
                format!("bad gain range {self:?}"),
            ));
        }
        let gains: Vec<f32> = (0..3)
            .map(|_| rng.uniform(self.lo, self.hi) as f32)
            .collect();
        let mut data = s.rgb.to_vec();
        for (ch, plane) in data.chunks_exact_mut(h * w).enumerate() {
            for v in plane {
                *v = (*v * gains[ch]).clamp(0.0, 1.0);
            }
        }
        s.rgb = Tensor::from_vec(data, &[3, h, w])?;
        Ok(s)
    }
    fn name(&self) -> &str {
        "ChannelGain"
    }
}

/// RGB channel permutation (GuideDepth's `RandomChannelSwap`): with probability `p`, the
/// channels are reordered by one of the 6 permutations drawn uniformly (the identity included,
/// as in GuideDepth/DenseDepth).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ChannelPermute {
    /// Probability of permuting.
    pub p: f64,
}

impl Transform for ChannelPermute {
    fn apply(&self, mut s: Sample, rng: &mut Rng) -> Result<Sample> {
        let (h, w) = check("ChannelPermute", &s)?;
        if rng.next_f64() >= self.p {
            return Ok(s);
        }
        const PERMS: [[usize; 3]; 6] = [
            [0, 1, 2],
            [0, 2, 1],
            [1, 0, 2],
            [1, 2, 0],
            [2, 0, 1],
            [2, 1, 0],
        ];
        let perm = PERMS[rng.below(6) as usize];
        let src = s.rgb.data();
        let mut data = Vec::with_capacity(3 * h * w);
        for &c in &perm {
            data.extend_from_slice(&src[c * h * w..][..h * w]);
        }
        s.rgb = Tensor::from_vec(data, &[3, h, w])?;
        Ok(s)
    }
    fn name(&self) -> &str {
        "ChannelPermute"
    }
}
