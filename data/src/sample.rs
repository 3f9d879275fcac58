//! One training or evaluation example, as every loader, the synthetic generator and every
//! augmentation see it.

use fathom_tensor::{Error, Result, Tensor};

/// Pinhole camera intrinsics in pixels (`fx`, `fy` focal lengths; `cx`, `cy` principal point),
/// for the image the sample holds. Augmentations that crop or resize update them.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Intrinsics {
    /// Focal length along x (columns), pixels.
    pub fx: f64,
    /// Focal length along y (rows), pixels.
    pub fy: f64,
    /// Principal point column, pixels.
    pub cx: f64,
    /// Principal point row, pixels.
    pub cy: f64,
}

impl Intrinsics {
    /// The 3×3 camera matrix `[[fx, 0, cx], [0, fy, cy], [0, 0, 1]]`.
    pub fn matrix(&self) -> [[f64; 3]; 3] {
        [
            [self.fx, 0.0, self.cx],
            [0.0, self.fy, self.cy],
            [0.0, 0.0, 1.0],
        ]
    }

    /// The intrinsics of the same camera when the image is resized by `sx` along columns and `sy`
    /// along rows (all four values scaled, as dataset code rescales a K from its native size).
    pub fn scaled(&self, sx: f64, sy: f64) -> Self {
        Intrinsics {
            fx: self.fx * sx,
            fy: self.fy * sy,
            cx: self.cx * sx,
            cy: self.cy * sy,
        }
    }

    /// Intrinsics from a 3×3 camera matrix (the TransCG `.npy` layout).
    pub fn from_matrix(k: &[[f64; 3]; 3]) -> Self {
        Intrinsics {
            fx: k[0][0],
            fy: k[1][1],
            cx: k[0][2],
            cy: k[1][2],
        }
    }
}

/// One example: an RGB image and its depth, plus what the task has besides.
///
/// Shapes (all `f32`, channel-first): `rgb` is `3×H×W` in `[0, 1]`; `depth`, `mask` and every
/// optional map are `1×H×W`. Depth is in metres and `0.0` where `mask` is `0.0`. Sparse depth holds
/// metres at the few pixels that have a measurement (LiDAR returns, UwDepth's feature priors) and
/// `0.0` elsewhere.
#[derive(Clone, Debug)]
pub struct Sample {
    /// Identifier for reports and file names: the dataset-relative path or a generated name.
    pub name: String,
    /// RGB image, `3×H×W` in `[0, 1]`.
    pub rgb: Tensor<f32>,
    /// Ground-truth depth in metres, `1×H×W`, `0.0` where invalid.
    pub depth: Tensor<f32>,
    /// Validity of `depth`: `1.0` valid, `0.0` invalid, `1×H×W`.
    pub mask: Tensor<f32>,
    /// Sparse depth measurements in metres (`0.0` = none), `1×H×W`.
    pub sparse: Option<Tensor<f32>>,
    /// The raw sensor depth in metres (TransCG: missing or wrong on transparent objects), `1×H×W`.
    pub raw_depth: Option<Tensor<f32>>,
    /// Transparent-object mask (`1.0` on an object), `1×H×W`.
    pub object_mask: Option<Tensor<f32>>,
    /// Camera intrinsics of `rgb`.
    pub intrinsics: Option<Intrinsics>,
    /// What a depth-completion layout says about the sample's scene (TransCG's scene type and
    /// its clipping rule), when it says it.
    pub scene: Option<SceneMeta>,
}

/// TransCG's per-sample facts beyond the maps (`datasets/transcg.py`, docs/models/dfnet.md).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SceneMeta {
    /// An isolated scene (TransCG trains on every valid pixel there, not only on the objects).
    pub isolated: bool,
    /// c of the μ ± c·σ clipping of the raw depth: `1 + ⌊p/20⌋/12` for perspective p of the
    /// D435, 1 for the L515.
    pub raw_sigma: f64,
}

impl Sample {
    /// A sample with RGB, depth and mask only.
    pub fn new(
        name: impl Into<String>,
        rgb: Tensor<f32>,
        depth: Tensor<f32>,
        mask: Tensor<f32>,
    ) -> Self {
        Sample {
            name: name.into(),
            rgb,
            depth,
            mask,
            sparse: None,
            raw_depth: None,
            object_mask: None,
            intrinsics: None,
            scene: None,
        }
    }

    /// Height and width of the sample.
    pub fn hw(&self) -> (usize, usize) {
        let s = self.rgb.shape();
        (s[1], s[2])
    }

    /// Checks every shape: `rgb` `3×H×W`, all maps `1×H×W`. The error names the sample and map.
    pub fn validate(&self) -> Result<()> {
        let s = self.rgb.shape();
        if s.len() != 3 || s[0] != 3 || s[1] == 0 || s[2] == 0 {
            return Err(Error::invalid(
                "Sample::validate",
                format!("{}: rgb has shape {s:?}, expected [3, H, W]", self.name),
            ));
        }
        let want = [1, s[1], s[2]];
        let maps = [
            ("depth", Some(&self.depth)),
            ("mask", Some(&self.mask)),
            ("sparse", self.sparse.as_ref()),
            ("raw_depth", self.raw_depth.as_ref()),
            ("object_mask", self.object_mask.as_ref()),
        ];
        for (what, map) in maps {
            if let Some(m) = map {
                if m.shape() != want {
                    return Err(Error::invalid(
                        "Sample::validate",
                        format!(
                            "{}: {what} has shape {:?} but rgb is {s:?}; expected {want:?}",
                            self.name,
                            m.shape()
                        ),
                    ));
                }
            }
        }
        Ok(())
    }

    /// Makes non-finite ground truth invalid: every NaN or ±∞ pixel of `depth` (a corrupt float
    /// TIFF, a division by zero in a converter) becomes 0 with mask 0, and non-finite `sparse` and
    /// `raw_depth` pixels become 0 (no measurement). Returns how many `depth` pixels were
    /// non-finite, for the loader to report per file.
    pub fn invalidate_non_finite(&mut self) -> usize {
        let bad = self.depth.data().iter().filter(|v| !v.is_finite()).count();
        if bad > 0 {
            let mask: Vec<f32> = self
                .depth
                .data()
                .iter()
                .zip(self.mask.data())
                .map(|(d, &m)| if d.is_finite() { m } else { 0.0 })
                .collect();
            self.mask = Tensor::from_vec(mask, self.mask.shape()).expect("same shape");
            self.depth = self.depth.map(|d| if d.is_finite() { d } else { 0.0 });
        }
        for map in [&mut self.sparse, &mut self.raw_depth]
            .into_iter()
            .flatten()
        {
            if map.data().iter().any(|v| !v.is_finite()) {
                *map = map.map(|d| if d.is_finite() { d } else { 0.0 });
            }
        }
        bad
    }
}
