//! KITTI evaluation crops (Garg, Eigen) applied as masks.

use fathom_tensor::{Result, Rng, Tensor};

use super::{check, Transform};
use crate::Sample;

/// Which evaluation crop.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum EvalCropKind {
    /// Garg et al. (ECCV 2016): rows `[⌊0.40810811·H⌋, ⌊0.99189189·H⌋)`, cols
    /// `[⌊0.03594771·W⌋, ⌊0.96405229·W⌋)` (monodepth2 `evaluate_depth.py`).
    Garg,
    /// Eigen et al. (NIPS 2014): rows `[⌊0.3324324·H⌋, ⌊0.91351351·H⌋)`, cols
    /// `[⌊0.0359477·W⌋, ⌊0.96405229·W⌋)` (monodepth / BTS evaluators).
    Eigen,
}

impl EvalCropKind {
    /// The crop box `(row_start, row_end, col_start, col_end)` (ends exclusive) for an `h×w`
    /// ground truth; fractions truncated toward zero as numpy's `astype(np.int32)` / `int()`.
    pub fn bounds(self, h: usize, w: usize) -> (usize, usize, usize, usize) {
        let f = |x: f64, n: usize| (x * n as f64) as usize;
        match self {
            EvalCropKind::Garg => (
                f(0.40810811, h),
                f(0.99189189, h),
                f(0.03594771, w),
                f(0.96405229, w),
            ),
            EvalCropKind::Eigen => (
                f(0.3324324, h),
                f(0.91351351, h),
                f(0.0359477, w),
                f(0.96405229, w),
            ),
        }
    }
}

/// Restricts evaluation to a crop: outside the box `mask` and `depth` become `0` (keeping the
/// sample's rule that depth is `0` where the mask is). Image, sparse and other maps are kept;
/// the size does not change. Apply at ground-truth resolution.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct EvalCrop {
    /// Which crop.
    pub kind: EvalCropKind,
}

impl EvalCrop {
    /// The Garg crop.
    pub fn garg() -> Self {
        EvalCrop {
            kind: EvalCropKind::Garg,
        }
    }
    /// The Eigen crop.
    pub fn eigen() -> Self {
        EvalCrop {
            kind: EvalCropKind::Eigen,
        }
    }
}

fn keep_box(t: &Tensor<f32>, b: (usize, usize, usize, usize)) -> Result<Tensor<f32>> {
    let (h, w) = (t.shape()[1], t.shape()[2]);
    let mut data = t.to_vec();
    for y in 0..h {
        for x in 0..w {
            if !(y >= b.0 && y < b.1 && x >= b.2 && x < b.3) {
                data[y * w + x] = 0.0;
            }
        }
    }
    Tensor::from_vec(data, t.shape())
}

impl Transform for EvalCrop {
    fn apply(&self, mut s: Sample, _rng: &mut Rng) -> Result<Sample> {
        let (h, w) = check(self.name_static(), &s)?;
        let b = self.kind.bounds(h, w);
        s.mask = keep_box(&s.mask, b)?;
        s.depth = keep_box(&s.depth, b)?;
        Ok(s)
    }
    fn name(&self) -> &str {
        self.name_static()
    }
}

impl EvalCrop {
    fn name_static(&self) -> &'static str {
        match self.kind {
            EvalCropKind::Garg => "EvalCrop(Garg)",
            EvalCropKind::Eigen => "EvalCrop(Eigen)",
        }
    }
}
