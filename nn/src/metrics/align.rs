//! Scale-and-shift alignment of a relative prediction, as MiDaS is evaluated on metric
//! benchmarks (docs/models/midas_small.md, "Evaluation"): MiDaS predicts inverse depth up to an
//! unknown scale and shift, so before the metrics each image's prediction is mapped onto the
//! ground truth's disparity `1/g` by the least-squares scale `s` and shift `t` over its valid
//! pixels, floored at the disparity of a depth cap, and inverted back to metres:
//! `d = 1 / max(s·p + t, 1/cap)`.

use fathom_tensor::{Error, Float, Result, Tensor};

/// The least-squares `(s, t)` minimising `Σ (s·p + t − y)²` over the pairs given, in f64, and
/// `(0, 0)` when the determinant of the normal equations is exactly 0 (no pair, one pair, or a
/// constant prediction whose sums round exactly) — what MiDaS's `compute_scale_and_shift`
/// returns there. A constant prediction whose sums do not round exactly gets an ill-determined
/// fit, as in MiDaS's code.
pub fn fit_scale_shift(pairs: impl Iterator<Item = (f64, f64)>) -> (f64, f64) {
    let (mut a00, mut a01, mut a11, mut b0, mut b1) = (0.0, 0.0, 0.0, 0.0, 0.0);
    for (p, y) in pairs {
        a00 += p * p;
        a01 += p;
        a11 += 1.0;
        b0 += p * y;
        b1 += y;
    }
    let det = a00 * a11 - a01 * a01;
    if det == 0.0 {
        return (0.0, 0.0);
    }
    ((a11 * b0 - a01 * b1) / det, (a00 * b1 - a01 * b0) / det)
}

/// Metres from a relative inverse-depth prediction `disparity` (`N×1×H×W`), each image aligned
/// to the ground truth `gt_depth` (metres, same shape) over the pixels where `gt_depth` is finite
/// and positive and `mask` (if any, broadcastable) is non-zero; the aligned disparity is floored
/// at `1/depth_cap`, so no depth exceeds the cap (MiDaS's evaluation: 80 m for KITTI, 10 m for
/// NYU). An image without a valid pixel gets `s = t = 0`, so the cap everywhere; a non-finite
/// prediction takes no part in the fit and its pixel is NaN.
pub fn align_disparity_to_depth<T: Float>(
    disparity: &Tensor<T>,
    gt_depth: &Tensor<T>,
    mask: Option<&Tensor<T>>,
    depth_cap: f64,
) -> Result<Tensor<T>> {
    let shape = disparity.shape();
    if shape.len() != 4 || shape[1] != 1 || gt_depth.shape() != shape {
        return Err(Error::mismatch(
            "align_disparity_to_depth",
            shape,
            gt_depth.shape(),
            "the prediction must be N×1×H×W and the ground truth of the same shape",
        ));
    }
    if !(depth_cap.is_finite() && depth_cap > 0.0) {
        return Err(Error::invalid(
            "align_disparity_to_depth",
            format!("the depth cap must be a positive number of metres, got {depth_cap}"),
        ));
    }
    let m = match mask {
        Some(m) => m.broadcast_to(shape).map_err(|_| {
            Error::mismatch(
                "align_disparity_to_depth",
                m.shape(),
                shape,
                "mask must broadcast to the prediction",
            )
        })?,
        None => Tensor::ones(shape),
    };
    let plane = shape[2] * shape[3];
    let (p, g, m) = (disparity.data(), gt_depth.data(), m.data());
    let floor = 1.0 / depth_cap;
    let mut out = Vec::with_capacity(p.len());
    for i in 0..shape[0] {
        let r = i * plane..(i + 1) * plane;
        // A non-finite prediction takes no part in the fit (it would make the whole image's
        // scale and shift NaN); its own pixel stays NaN below.
        let valid = |j: &usize| {
            let d = g[*j].to_f64();
            m[*j] != T::ZERO && d.is_finite() && d > 0.0 && p[*j].to_f64().is_finite()
        };
        let (s, t) = fit_scale_shift(
            r.clone()
                .filter(valid)
                .map(|j| (p[j].to_f64(), 1.0 / g[j].to_f64())),
        );
        // `f64::max` would turn a NaN into the floor: a non-finite prediction gives NaN.
        out.extend(r.map(|j| {
            let a = s * p[j].to_f64() + t;
            T::from_f64(if a.is_finite() {
                1.0 / a.max(floor)
            } else {
                f64::NAN
            })
        }));
    }
    Tensor::from_vec(out, shape)
}
