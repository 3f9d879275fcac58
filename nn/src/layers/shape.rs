//! Parameter-free layers that pool, resample or pad: `MaxPool2d`, `AvgPool2d`,
//! `AdaptiveAvgPool2d`, `Upsample`, `PixelShuffle`, and the padding layers.

use fathom_autograd::Var;
use fathom_tensor::ops::nn::{InterpMode, InterpTarget, Pool2dOptions};
use fathom_tensor::{Float, PadMode, Result};

use crate::module::{Forward, Module};

/// A parameter-free spatial layer.
#[derive(Clone, Debug, PartialEq)]
pub enum Spatial {
    /// `nn.MaxPool2d`.
    MaxPool2d(Pool2dOptions),
    /// `nn.AvgPool2d` with `count_include_pad`.
    AvgPool2d(Pool2dOptions, bool),
    /// `nn.AdaptiveAvgPool2d((h, w))`.
    AdaptiveAvgPool2d(usize, usize),
    /// `nn.Upsample(size or scale_factor, mode)`.
    Upsample(InterpTarget, InterpMode),
    /// `nn.PixelShuffle(r)`.
    PixelShuffle(usize),
    /// `nn.PixelUnshuffle(r)`.
    PixelUnshuffle(usize),
    /// `nn.ZeroPad2d`, `nn.ReflectionPad2d`, `nn.ReplicationPad2d`: `[left, right, top, bottom]`
    /// as PyTorch lists them.
    Pad2d([usize; 4], PadMode),
}

impl<T: Float> Module<T> for Spatial {}

impl<T: Float> Forward<T> for Spatial {
    fn forward(&self, x: &Var<T>) -> Result<Var<T>> {
        match self {
            Spatial::MaxPool2d(o) => x.max_pool2d(o),
            Spatial::AvgPool2d(o, cip) => x.avg_pool2d(o, *cip),
            Spatial::AdaptiveAvgPool2d(h, w) => x.adaptive_avg_pool2d(*h, *w),
            Spatial::Upsample(t, m) => x.interpolate(*t, *m),
            Spatial::PixelShuffle(r) => x.pixel_shuffle(*r),
            Spatial::PixelUnshuffle(r) => x.pixel_unshuffle(*r),
            Spatial::Pad2d([l, r, t, b], mode) => x.pad(&[(*t, *b), (*l, *r)], *mode),
        }
    }
}
