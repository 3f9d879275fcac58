//! Training losses: differentiable functions of [`Var`]s returning a 0-d [`Var`].
//!
//! # Conventions shared by every depth loss
//! - `pred` is a [`Var`]; the target is a constant [`Tensor`] of the same shape.
//! - `mask` is an optional constant [`Tensor`] broadcastable to the target's shape; any non-zero
//!   entry marks a valid pixel (`None` = every pixel valid). Means are over the valid pixels only.
//! - Invalid pixels are replaced by harmless values (1 inside logarithms, 0 elsewhere) *before* any
//!   non-linear op, so NaN or ±∞ in invalid targets or predictions never reach the value or the
//!   gradient (a plain `x·mask` would turn `0·∞` into NaN).
//! - **Zero valid pixels gives exactly 0** (the sum over nothing divided by `max(n, 1)`), with a
//!   finite (zero) gradient — never NaN. PyTorch's `x[mask].mean()` would give NaN there.
//! - Square roots (RMSE, parametrised SILog) use [`safe_sqrt`]: the value is `√max(v, 0)`, the
//!   derivative `0.5/√(v + ε)` with ε = 1e-12, so the loss is exactly 0 at `p == g` and its
//!   gradient finite (0) there, while PyTorch's `sqrt` would give `0·∞ = NaN`.
//!
//! ```
//! use fathom_autograd::Var;
//! use fathom_nn::loss::{mae_kd_loss, rmse, silog, KdOptions, SilogOptions};
//! use fathom_tensor::Tensor;
//! // The KD paper's objective: 0.3·RMSE + 0.7·SILog(λ = 0.85, α = 10) + 0.2·L_kd.
//! let pred = Var::param(Tensor::<f32>::full(&[1, 1, 4, 4], 2.0));
//! let gt = Tensor::full(&[1, 1, 4, 4], 2.5);
//! let valid = gt.gt(&Tensor::scalar(0.0)).unwrap();
//! let teacher = Var::constant(Tensor::zeros(&[1, 2, 8, 8]));
//! let student = Var::param(Tensor::ones(&[1, 2, 4, 4]));
//! let loss = rmse(&pred, &gt, Some(&valid)).unwrap().mul_scalar(0.3)
//!     + silog(&pred, &gt, Some(&valid), &SilogOptions::uwdepth()).unwrap().mul_scalar(0.7)
//!     + mae_kd_loss(&teacher, &student, &KdOptions::default()).unwrap().mul_scalar(0.2);
//! let grads = loss.backward().unwrap();
//! assert!(grads.get(&pred).unwrap().data().iter().all(|g| *g < 0.0)); // push pred up to 2.5
//! ```
//!
//! Families: [`depth`] (SILog, RMSE, L1, MSE, BerHu), [`structure`] (SSIM, image-gradient L1,
//! edge-aware smoothness, surface-normal cosine), [`kd`] (MAE-KD, perceptual feature loss),
//! [`gan`] (BCE-with-logits, least squares, cycle/identity L1), [`bins`] (adaptive-bins chamfer),
//! [`ssi`] (MiDaS's scale-and-shift-invariant loss) and [`normals`] (TransCG's surface-normal
//! loss of back-projected depth).

pub mod bins;
pub mod depth;
pub mod gan;
pub mod kd;
pub mod normals;
pub mod ssi;
pub mod structure;

pub use bins::{bins_chamfer_loss, ChamferOptions};
pub use depth::{berhu, berhu_with_threshold, l1, mse, rmse, silog, silog_eigen, SilogOptions};
pub use gan::{bce_with_logits, cycle_loss, gan_loss, identity_loss, GanMode};
pub use kd::{feature_loss, mae_kd_loss, FeatureDistance, KdOptions};
pub use normals::{camera_rays, xyz_normal_loss};
pub use ssi::{scale_and_shift, ssi_loss, SsiOptions};
pub use structure::{
    edge_aware_smoothness, gradient_l1_loss, normal_cosine_loss, ssim, ssim_loss, SsimLossForm,
    SsimOptions, SsimWindow,
};

use fathom_autograd::{where_, Var};
use fathom_tensor::{Error, Float, Result, Tensor};

/// ε inside the derivative of [`safe_sqrt`].
pub const SQRT_GRAD_EPS: f64 = 1e-12;

/// `√max(v, 0)` whose derivative is `0.5/√(v + ε)` for `v ≥ 0` (0 below), so it stays finite at 0.
pub fn safe_sqrt<T: Float>(v: &Var<T>, eps: f64) -> Var<T> {
    let eps = T::from_f64(eps);
    let y = v.value().map(|a| a.max(T::ZERO).sqrt());
    v.unary("safe_sqrt", y, move |x, _| {
        if x >= T::ZERO {
            T::from_f64(0.5) / (x + eps).sqrt()
        } else {
            T::ZERO
        }
    })
}

/// The complement of a validity mask: 1 where `mask` is 0, else 0. UwDepth adds `0.02×` its SILog
/// and RMSE over `~mask` (where its targets hold the image's max valid depth); with the
/// zero-valid convention that term is exactly 0 — not UwDepth's NaN — when every pixel is valid.
pub fn invert_mask<T: Float>(mask: &Tensor<T>) -> Tensor<T> {
    mask.map(|v| if v == T::ZERO { T::ONE } else { T::ZERO })
}

/// Checks `pred` and `target` have one shape.
pub(crate) fn check_same(op: &'static str, pred: &[usize], target: &[usize]) -> Result<()> {
    if pred != target {
        return Err(Error::mismatch(
            op,
            pred,
            target,
            "prediction and target must have the same shape",
        ));
    }
    Ok(())
}

/// The mask as 0/1 of exactly `shape` (`None` = all ones), and its number of ones.
pub(crate) fn prepare_mask<T: Float>(
    op: &'static str,
    mask: Option<&Tensor<T>>,
    shape: &[usize],
) -> Result<(Tensor<T>, usize)> {
    let m = match mask {
        None => Tensor::ones(shape),
        Some(m) => {
            let b = m.broadcast_to(shape).map_err(|_| {
                Error::mismatch(op, m.shape(), shape, "mask must broadcast to the target")
            })?;
            b.map(|v| if v != T::ZERO { T::ONE } else { T::ZERO })
        }
    };
    let n = m.data().iter().filter(|&&v| v != T::ZERO).count();
    Ok((m, n))
}

/// `where(mask, x, fill)` for a constant tensor.
pub(crate) fn fill_invalid<T: Float>(m: &Tensor<T>, x: &Tensor<T>, fill: T) -> Result<Tensor<T>> {
    fathom_tensor::where_(m, x, &Tensor::scalar(fill))
}

/// `where(mask, x, fill)` for a `Var` (no gradient reaches the invalid entries).
pub(crate) fn fill_invalid_var<T: Float>(m: &Tensor<T>, x: &Var<T>, fill: T) -> Result<Var<T>> {
    where_(m, x, &Var::constant(Tensor::scalar(fill)))
}

/// `Σ x / max(n, 1)` over a tensor that is already 0 at invalid entries.
pub(crate) fn mean_over<T: Float>(x: &Var<T>, n: usize) -> Var<T> {
    x.sum_all().mul_scalar(T::ONE / T::from_usize(n.max(1)))
}

/// `pred − target` with invalid entries set to 0 (before the subtraction).
pub(crate) fn masked_diff<T: Float>(
    op: &'static str,
    pred: &Var<T>,
    target: &Tensor<T>,
    mask: Option<&Tensor<T>>,
) -> Result<(Var<T>, Tensor<T>, usize)> {
    check_same(op, pred.shape(), target.shape())?;
    let (m, n) = prepare_mask(op, mask, target.shape())?;
    let p = fill_invalid_var(&m, pred, T::ZERO)?;
    let g = Var::constant(fill_invalid(&m, target, T::ZERO)?);
    Ok((p.sub(&g)?, m, n))
}
