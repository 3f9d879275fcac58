//! Global refinement of a completed depth map (beyond SRNet-Trans's paper, which names a "fine
//! depth recovery ensuring global consistency" without giving it; docs/models/srnet_trans.md):
//! the colorization fill's system ([`crate::fill`]) with a pull at every pixel instead of only at
//! the measured ones.
//!
//! A network's prediction `p` and the sensor's raw depth `r` go in. A measured pixel whose raw
//! depth agrees with the prediction (`|r − p| ≤ τ·p`) is an anchor, pulled towards `r` with
//! weight α; every other pixel (a hole, or a raw value the network disputes, such as the depth
//! seen through a glass) is pulled towards `p` with the weaker weight β. Both in one system,
//! `(A + diag(g)) x = g ∘ t` with `A = I − W` of the fill's grey-level affinities, so the
//! anchors' measurements spread along the image's edges into the disputed regions, which keep
//! the prediction as their prior. With β > 0 every row is strictly diagonally dominant, so the
//! system is never singular, even with no anchor at all.

use fathom_tensor::{Error, Result, Tensor};

use crate::fill::{anchored_system, gray, solve_sparse};

/// Settings of [`refine_depth`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RefineOptions {
    /// Pull α of an anchor towards its raw measurement (the fill's α, 1).
    pub anchor_pull: f64,
    /// Pull β of every other pixel towards the prediction (0.1: a tenth of an anchor's, so a
    /// disputed pixel is decided mostly by its neighbours when they are anchors).
    pub prior_pull: f64,
    /// Relative agreement τ a raw measurement needs with the prediction to anchor (0.05, the
    /// δ1.05 band of TransCG's metrics).
    pub tolerance: f64,
}

impl Default for RefineOptions {
    /// α = 1, β = 0.1, τ = 0.05.
    fn default() -> Self {
        RefineOptions {
            anchor_pull: 1.0,
            prior_pull: 0.1,
            tolerance: 0.05,
        }
    }
}

/// The `H·W` plane of a `1×H×W` or `H×W` map, with its size; `what` names it in errors.
fn plane<'a>(t: &'a Tensor<f32>, what: &str) -> Result<(&'a [f32], usize, usize)> {
    match t.shape() {
        [h, w] | [1, h, w] => Ok((t.data(), *h, *w)),
        s => Err(Error::invalid(
            "refine_depth",
            format!("{what} must be H×W or 1×H×W, got {s:?}"),
        )),
    }
}

/// Which pixels anchor: raw depth positive, finite and within `tolerance` of the prediction.
pub fn anchors(prediction: &[f32], raw: &[f32], tolerance: f64) -> Vec<bool> {
    prediction
        .iter()
        .zip(raw)
        .map(|(&p, &r)| {
            r.is_finite() && r > 0.0 && ((r - p).abs() as f64) <= tolerance * p.abs() as f64
        })
        .collect()
}

/// Refines `prediction` (metres, `1×H×W` or `H×W`) with the raw depth `raw` (same size, holes
/// ≤ 0 or non-finite) guided by `rgb` (`3×H×W` in [0, 1]), returning a `1×H×W` map; `what`
/// names the image in errors. An error when the sizes differ, when the prediction is not
/// finite, or when a pull is not positive or τ is negative.
pub fn refine_depth(
    rgb: &Tensor<f32>,
    prediction: &Tensor<f32>,
    raw: &Tensor<f32>,
    opts: &RefineOptions,
    what: &str,
) -> Result<Tensor<f32>> {
    let (p, h, w) = plane(prediction, &format!("{what}: the prediction"))?;
    let (r, rh, rw) = plane(raw, &format!("{what}: the raw depth"))?;
    if (rh, rw) != (h, w) || rgb.shape().len() != 3 || rgb.shape()[1..] != [h, w] {
        return Err(Error::invalid(
            "refine_depth",
            format!(
                "{what}: the prediction {h}×{w}, the raw depth {rh}×{rw} and the RGB image {:?} \
                 must have one size",
                rgb.shape()
            ),
        ));
    }
    let positive = |v: f64| v.is_finite() && v > 0.0;
    let tolerance_ok = opts.tolerance.is_finite() && opts.tolerance >= 0.0;
    if !(positive(opts.anchor_pull) && positive(opts.prior_pull) && tolerance_ok) {
        return Err(Error::invalid(
            "refine_depth",
            format!("the pulls must be positive and τ non-negative, got {opts:?}"),
        ));
    }
    if let Some(i) = p.iter().position(|v| !v.is_finite()) {
        return Err(Error::invalid(
            "refine_depth",
            format!(
                "{what}: the prediction is not finite at pixel ({}, {})",
                i / w,
                i % w
            ),
        ));
    }
    let anchor = anchors(p, r, opts.tolerance);
    let pull: Vec<f64> = anchor
        .iter()
        .map(|&a| if a { opts.anchor_pull } else { opts.prior_pull })
        .collect();
    let target: Vec<f64> = anchor
        .iter()
        .zip(p.iter().zip(r))
        .map(|(&a, (&p, &r))| if a { r as f64 } else { p as f64 })
        .collect();
    let (triplets, rhs) = anchored_system(&gray(rgb)?, &pull, &target, (h, w));
    let x = solve_sparse(h * w, &triplets, &rhs)
        .map_err(|e| Error::invalid("refine_depth", format!("{what}: {e}")))?;
    Tensor::from_vec(x.iter().map(|&v| v as f32).collect(), &[1, h, w])
}
