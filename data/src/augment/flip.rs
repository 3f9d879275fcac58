//! Joint horizontal flip.

use fathom_tensor::{Result, Rng, Tensor};

use super::{check, chw, map_sample, Transform};
use crate::Sample;

/// Horizontal flip with probability `p` of every map. Intrinsics: `cx ← W − 1 − cx` (the
/// mirrored principal point; `fx`, `fy`, `cy` unchanged).
///
/// One uniform is drawn per call, whatever `p`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct HFlip {
    /// Probability of flipping.
    pub p: f64,
}

impl HFlip {
    /// A flip with probability `p`.
    pub fn new(p: f64) -> Self {
        HFlip { p }
    }
}

/// Mirrors a `C×H×W` tensor left–right.
pub(crate) fn flip_w(t: &Tensor<f32>) -> Result<Tensor<f32>> {
    let (c, h, w) = chw(t);
    let mut out = Vec::with_capacity(t.numel());
    for row in t.data().chunks_exact(w) {
        out.extend(row.iter().rev());
    }
    Tensor::from_vec(out, &[c, h, w])
}

impl Transform for HFlip {
    fn apply(&self, s: Sample, rng: &mut Rng) -> Result<Sample> {
        let (_, w) = check("HFlip", &s)?;
        if rng.next_f64() >= self.p {
            return Ok(s);
        }
        let mut s = map_sample(s, |_, t| flip_w(t))?;
        if let Some(k) = s.intrinsics.as_mut() {
            k.cx = w as f64 - 1.0 - k.cx;
        }
        Ok(s)
    }
    fn name(&self) -> &str {
        "HFlip"
    }
}
