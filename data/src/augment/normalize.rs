//! ImageNet normalisation of an `rgb` tensor and its inverse.

use fathom_tensor::{Error, Result, Tensor};

/// ImageNet channel means (R, G, B).
pub const IMAGENET_MEAN: [f32; 3] = [0.485, 0.456, 0.406];
/// ImageNet channel standard deviations (R, G, B).
pub const IMAGENET_STD: [f32; 3] = [0.229, 0.224, 0.225];

fn per_channel(
    op: &'static str,
    t: &Tensor<f32>,
    f: impl Fn(f32, usize) -> f32,
) -> Result<Tensor<f32>> {
    let s = t.shape();
    let c_axis = match s.len() {
        3 => 0,
        4 => 1,
        _ => usize::MAX,
    };
    if c_axis == usize::MAX || s[c_axis] != 3 {
        return Err(Error::invalid(
            op,
            format!("expected 3×H×W or N×3×H×W rgb, got shape {s:?}"),
        ));
    }
    let plane = s[c_axis + 1..].iter().product::<usize>();
    let mut data = t.to_vec();
    for (i, chunk) in data.chunks_exact_mut(plane).enumerate() {
        let c = i % 3;
        for v in chunk {
            *v = f(*v, c);
        }
    }
    Tensor::from_vec(data, s)
}

/// `(x − mean) / std` per channel with the ImageNet statistics, for a `3×H×W` or `N×3×H×W` image
/// in `[0, 1]`.
pub fn imagenet_normalize(rgb: &Tensor<f32>) -> Result<Tensor<f32>> {
    per_channel("imagenet_normalize", rgb, |v, c| {
        (v - IMAGENET_MEAN[c]) / IMAGENET_STD[c]
    })
}

/// The inverse of [`imagenet_normalize`]: `x·std + mean` per channel.
pub fn imagenet_denormalize(x: &Tensor<f32>) -> Result<Tensor<f32>> {
    per_channel("imagenet_denormalize", x, |v, c| {
        v * IMAGENET_STD[c] + IMAGENET_MEAN[c]
    })
}
