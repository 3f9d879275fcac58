//! Seeded joint augmentations for depth samples.
//!
//! A [`Transform`] takes a [`Sample`] and a seeded [`Rng`] and returns the transformed sample.
//! Every geometric transform is applied *jointly* to `rgb`, `depth`, `mask` and the optional
//! `sparse`, `raw_depth` and `object_mask`, and updates `intrinsics`. All randomness comes from
//! the passed [`Rng`], so the same seed gives the same bytes on every machine.
//!
//! Conventions (shared by every transform here):
//! - Intrinsics use the OpenCV convention: the centre of pixel index `i` is at coordinate `i`.
//!   Resizing maps pixel areas onto pixel areas (PyTorch `align_corners=False`), so a resize by
//!   `sx` along x turns `fx, cx` into `fx·sx, (cx + 0.5)·sx − 0.5`; a crop at `(top, left)`
//!   subtracts `left` from `cx` and `top` from `cy`; a flip makes `cx` into `W − 1 − cx`.
//! - Images (`rgb`) are resampled with the transform's [`ImageInterp`]; depth and every mask are
//!   resampled with nearest neighbour (pixel-centre rule, PIL / `nearest-exact`), so no value is
//!   invented; sparse depth is scattered point by point ([`resize_sparse`]) so points survive.
//! - Shape errors name the transform and the sample.
//!
//! Ready-made pipelines for FastDepth, sparse-to-dense KITTI, GuideDepth and UwDepth are in
//! [`pipelines`].

use fathom_tensor::{Error, Result, Rng, Tensor};

use crate::Sample;

mod color;
mod crop;
mod depth;
mod eval_crop;
mod flip;
mod normalize;
pub mod pipelines;
mod resample;
mod resize;
mod rotate;

pub use color::{ChannelGain, ChannelPermute, ColorJitter};
pub use crop::{CenterCrop, Crop, KittiBottomCrop, RandomCrop};
pub use depth::{DepthCap, DepthClamp, DepthScale};
pub use eval_crop::{EvalCrop, EvalCropKind};
pub use flip::HFlip;
pub use normalize::{imagenet_denormalize, imagenet_normalize, IMAGENET_MEAN, IMAGENET_STD};
pub use resample::{resize_image, resize_nearest, resize_sparse, ImageInterp};
pub use resize::{RandomScale, Resize, ResizeBy};
pub use rotate::{rotate_sample, Rotate};

/// One augmentation step: a deterministic function of the sample and the generator's stream.
pub trait Transform: Send + Sync {
    /// Applies the transform jointly to every map of `s`, drawing randomness only from `rng`.
    fn apply(&self, s: Sample, rng: &mut Rng) -> Result<Sample>;
    /// A short name for reports and error messages, e.g. `"HFlip"`.
    fn name(&self) -> &str;
}

/// A pipeline: transforms applied in order, each drawing from the same generator.
#[derive(Default)]
pub struct Compose {
    steps: Vec<Box<dyn Transform>>,
}

impl Compose {
    /// An empty pipeline (the identity).
    pub fn new() -> Self {
        Compose { steps: Vec::new() }
    }

    /// The pipeline with `t` appended (builder style).
    pub fn then(mut self, t: impl Transform + 'static) -> Self {
        self.steps.push(Box::new(t));
        self
    }

    /// Appends `t`.
    pub fn push(&mut self, t: Box<dyn Transform>) {
        self.steps.push(t);
    }

    /// Number of steps.
    pub fn len(&self) -> usize {
        self.steps.len()
    }

    /// True when the pipeline has no steps.
    pub fn is_empty(&self) -> bool {
        self.steps.is_empty()
    }

    /// The step names in order.
    pub fn names(&self) -> Vec<&str> {
        self.steps.iter().map(|t| t.name()).collect()
    }
}

impl std::fmt::Debug for Compose {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Compose")
            .field("steps", &self.names())
            .finish()
    }
}

impl Transform for Compose {
    fn apply(&self, mut s: Sample, rng: &mut Rng) -> Result<Sample> {
        for t in &self.steps {
            s = t.apply(s, rng)?;
        }
        Ok(s)
    }
    fn name(&self) -> &str {
        "Compose"
    }
}

/// Which map of a sample a per-map function is called for.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) enum MapKind {
    Rgb,
    Depth,
    Mask,
    Sparse,
    RawDepth,
    ObjectMask,
}

/// An error of transform `op` on sample `name`.
pub(crate) fn bad(op: &'static str, name: &str, msg: impl std::fmt::Display) -> Error {
    Error::invalid(op, format!("sample `{name}`: {msg}"))
}

/// Validates `s` (errors name `op` and the sample) and returns its `(H, W)`.
pub(crate) fn check(op: &'static str, s: &Sample) -> Result<(usize, usize)> {
    s.validate().map_err(|e| bad(op, &s.name, e))?;
    Ok(s.hw())
}

/// Replaces every map of `s` with `f(kind, map)`.
pub(crate) fn map_sample(
    mut s: Sample,
    mut f: impl FnMut(MapKind, &Tensor<f32>) -> Result<Tensor<f32>>,
) -> Result<Sample> {
    s.rgb = f(MapKind::Rgb, &s.rgb)?;
    s.depth = f(MapKind::Depth, &s.depth)?;
    s.mask = f(MapKind::Mask, &s.mask)?;
    if let Some(m) = s.sparse.take() {
        s.sparse = Some(f(MapKind::Sparse, &m)?);
    }
    if let Some(m) = s.raw_depth.take() {
        s.raw_depth = Some(f(MapKind::RawDepth, &m)?);
    }
    if let Some(m) = s.object_mask.take() {
        s.object_mask = Some(f(MapKind::ObjectMask, &m)?);
    }
    Ok(s)
}

/// `(C, H, W)` of a 3-D tensor.
pub(crate) fn chw(t: &Tensor<f32>) -> (usize, usize, usize) {
    let s = t.shape();
    (s[0], s[1], s[2])
}
