//! Ready-made pipelines of the papers fathom reproduces.
//!
//! Each takes an optional output size; `None` gives the paper's. Smaller sizes make CPU training
//! affordable; they change only the final resize (or add one), so every earlier step stays the
//! paper's.

use super::{
    CenterCrop, ChannelGain, ChannelPermute, ColorJitter, Compose, Crop, DepthScale, HFlip,
    ImageInterp, RandomCrop, RandomScale, Resize, ResizeBy, Rotate,
};

/// FastDepth's NYU output size (224×224).
pub const FASTDEPTH_NYU_SIZE: (usize, usize) = (224, 224);
/// sparse-to-dense / FastDepth KITTI output size (228×912).
pub const FASTDEPTH_KITTI_SIZE: (usize, usize) = (228, 912);
/// GuideDepth NYU full resolution (480×640).
pub const GUIDEDEPTH_NYU_SIZE: (usize, usize) = (480, 640);
/// GuideDepth KITTI full resolution (384×1280).
pub const GUIDEDEPTH_KITTI_SIZE: (usize, usize) = (384, 1280);
/// UwDepth's ground-truth / output grid (240×320).
pub const UWDEPTH_SIZE: (usize, usize) = (240, 320);
/// The Dynamic U-Net thesis's network input (seed 001: KITTI down-sampled to 224×224).
pub const UNET_KITTI_SIZE: (usize, usize) = (224, 224);

/// The Dynamic U-Net thesis's KITTI augmentation (seed 001, §4.1.2.4, after Eigen et al.):
/// `Resize` to the network size (bilinear image) → scale `s ~ U[1, 1.05)` with depth ÷ s →
/// `RandomCrop` back to the network size (the "translation") → each of R, G, B multiplied by
/// its own `U[0.9, 1.1)` (clamped to [0, 1]) → `HFlip(0.5)`. `size` replaces 224×224.
pub fn unet_kitti_train(size: Option<(usize, usize)>) -> Compose {
    let (h, w) = size.unwrap_or(UNET_KITTI_SIZE);
    Compose::new()
        .then(Resize::new(h, w, ImageInterp::Bilinear))
        .then(RandomScale::new(1.0, 1.05, ImageInterp::Bilinear))
        .then(RandomCrop::new(h, w))
        .then(ChannelGain { lo: 0.9, hi: 1.1 })
        .then(HFlip::new(0.5))
}

/// Its validation transform: the resize to the network size.
pub fn unet_kitti_val(size: Option<(usize, usize)>) -> Compose {
    let (h, w) = size.unwrap_or(UNET_KITTI_SIZE);
    Compose::new().then(Resize::new(h, w, ImageInterp::Bilinear))
}

/// FastDepth NYU training (FD `dataloaders/nyu.py`), for 480×640 input, in the original's order:
/// `ResizeBy(250/480)` → `Rotate(U[−5°, 5°))` → `RandomScale(U[1, 1.5)`, depth ÷ s) →
/// `CenterCrop(228, 304)` → `HFlip(0.5)` → `Resize(224, 224)` → `ColorJitter(0.4, 0.4, 0.4)`.
///
/// Every resize and the rotation use nearest neighbour for the image too, as FastDepth's
/// `scipy.misc.imresize` / `ndimage.rotate(order=0)`. `size` replaces the final 224×224.
pub fn fastdepth_nyu_train(size: Option<(usize, usize)>) -> Compose {
    let (h, w) = size.unwrap_or(FASTDEPTH_NYU_SIZE);
    let nn = ImageInterp::Nearest;
    Compose::new()
        .then(ResizeBy {
            factor: 250.0 / 480.0,
            mode: nn,
        })
        .then(Rotate::new(5.0).with_mode(nn))
        .then(RandomScale::new(1.0, 1.5, nn))
        .then(CenterCrop::new(228, 304))
        .then(HFlip::new(0.5))
        .then(Resize::new(h, w, nn))
        .then(ColorJitter::new(0.4, 0.4, 0.4, 0.0))
}

/// FastDepth NYU validation: `ResizeBy(250/480)` → `CenterCrop(228, 304)` → `Resize(224, 224)`
/// (nearest throughout; `size` replaces 224×224).
pub fn fastdepth_nyu_val(size: Option<(usize, usize)>) -> Compose {
    let (h, w) = size.unwrap_or(FASTDEPTH_NYU_SIZE);
    let nn = ImageInterp::Nearest;
    Compose::new()
        .then(ResizeBy {
            factor: 250.0 / 480.0,
            mode: nn,
        })
        .then(CenterCrop::new(228, 304))
        .then(Resize::new(h, w, nn))
}

fn kitti_crop() -> Crop {
    Crop {
        top: 130,
        left: 10,
        h: 240,
        w: 1200,
    }
}

/// sparse-to-dense KITTI training (S2D `kitti_dataloader.py`; FastDepth has no KITTI loader),
/// for ≥370×1210 input: `Crop(rows 130..370, cols 10..1210)` → `Rotate(U[−5°, 5°))` →
/// `RandomScale(U[1, 1.5)`, depth ÷ s) → `CenterCrop(228, 912)` → `HFlip(0.5)` →
/// `ColorJitter(0.4, 0.4, 0.4)`, nearest throughout. A `size` other than 228×912 appends a
/// nearest `Resize`.
pub fn fastdepth_kitti_train(size: Option<(usize, usize)>) -> Compose {
    let nn = ImageInterp::Nearest;
    let mut c = Compose::new()
        .then(kitti_crop())
        .then(Rotate::new(5.0).with_mode(nn))
        .then(RandomScale::new(1.0, 1.5, nn))
        .then(CenterCrop::new(
            FASTDEPTH_KITTI_SIZE.0,
            FASTDEPTH_KITTI_SIZE.1,
        ))
        .then(HFlip::new(0.5));
    if let Some((h, w)) = size.filter(|&s| s != FASTDEPTH_KITTI_SIZE) {
        c = c.then(Resize::new(h, w, nn));
    }
    c.then(ColorJitter::new(0.4, 0.4, 0.4, 0.0))
}

/// sparse-to-dense KITTI validation: `Crop(rows 130..370, cols 10..1210)` →
/// `CenterCrop(228, 912)` (plus a nearest `Resize` for another `size`).
pub fn fastdepth_kitti_val(size: Option<(usize, usize)>) -> Compose {
    let mut c = Compose::new().then(kitti_crop()).then(CenterCrop::new(
        FASTDEPTH_KITTI_SIZE.0,
        FASTDEPTH_KITTI_SIZE.1,
    ));
    if let Some((h, w)) = size.filter(|&s| s != FASTDEPTH_KITTI_SIZE) {
        c = c.then(Resize::new(h, w, ImageInterp::Nearest));
    }
    c
}

/// Which dataset a GuideDepth pipeline is for (it sets the channel-swap probability and the
/// default size).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum GuideDepthData {
    /// NYU Depth v2: channel swap p = 0.5, 480×640.
    Nyu,
    /// KITTI: channel swap p = 0.25, 384×1280.
    Kitti,
}

impl GuideDepthData {
    fn size(self) -> (usize, usize) {
        match self {
            GuideDepthData::Nyu => GUIDEDEPTH_NYU_SIZE,
            GuideDepthData::Kitti => GUIDEDEPTH_KITTI_SIZE,
        }
    }
}

/// GuideDepth training (GD `data/nyu_reduced.py`, `data/transforms.py`): `Resize(size)` →
/// `HFlip(0.5)` → `ChannelPermute(p)` with p = 0.5 (NYU) or 0.25 (KITTI).
///
/// Deviation: GD resizes image *and depth* with torchvision's PIL bilinear `Resize`, which
/// blends invalid zeros into valid depth at edges; fathom uses bilinear for the image and
/// nearest for depth and masks. The inverse-depth target `D / clamp(d, D/100, D)` of GD's
/// `ToTensor` belongs to the loss, not here (see [`super::DepthClamp`]).
pub fn guidedepth_train(data: GuideDepthData, size: Option<(usize, usize)>) -> Compose {
    let (h, w) = size.unwrap_or(data.size());
    let p = match data {
        GuideDepthData::Nyu => 0.5,
        GuideDepthData::Kitti => 0.25,
    };
    Compose::new()
        .then(Resize::new(h, w, ImageInterp::Bilinear))
        .then(HFlip::new(0.5))
        .then(ChannelPermute { p })
}

/// GuideDepth validation: `Resize(size)` (bilinear image, nearest depth).
pub fn guidedepth_val(data: GuideDepthData, size: Option<(usize, usize)>) -> Compose {
    let (h, w) = size.unwrap_or(data.size());
    Compose::new().then(Resize::new(h, w, ImageInterp::Bilinear))
}

/// UwDepth / FLSea training (UW `data/flsea/dataset.py`): `Resize(size)` (bicubic image,
/// nearest depth and masks, scattered priors) → `ColorJitter(brightness 0.1, hue 0.05)` →
/// `HFlip(0.5)` → `DepthScale(U[0.8, 1.2))` of depth and sparse priors (UW's
/// `MutualRandomFactor`). UW's `ReplaceInvalid("max")` of the target is a loss-side step and is
/// not done here.
///
/// UwDepth feeds RGB at 480×640 and ground truth at 240×320; a [`crate::Sample`] holds one
/// grid, so everything is resized to `size` (default the 240×320 ground-truth grid). Upsample
/// the image 2× at batch time to reproduce the 480×640 input.
pub fn uwdepth_train(size: Option<(usize, usize)>) -> Compose {
    kd_student_train(size).then(DepthScale { lo: 0.8, hi: 1.2 })
}

/// The distillation student's training pipeline (seed 000, docs/models/kd_student.md): [`uwdepth_train`] without
/// the random depth factor — a monocular student cannot observe the scale the factor changes
/// (UwDepth can, through its sparse priors, which the factor scales with the depth).
pub fn kd_student_train(size: Option<(usize, usize)>) -> Compose {
    let (h, w) = size.unwrap_or(UWDEPTH_SIZE);
    Compose::new()
        .then(Resize::new(h, w, ImageInterp::Bicubic))
        .then(ColorJitter::new(0.1, 0.0, 0.0, 0.05))
        .then(HFlip::new(0.5))
}

/// UwDepth validation: `Resize(size)` (bicubic image, nearest depth, scattered priors).
pub fn uwdepth_val(size: Option<(usize, usize)>) -> Compose {
    let (h, w) = size.unwrap_or(UWDEPTH_SIZE);
    Compose::new().then(Resize::new(h, w, ImageInterp::Bicubic))
}
