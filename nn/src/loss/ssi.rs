//! MiDaS's scale-and-shift-invariant loss (Ranftl et al., "Towards Robust Monocular Depth
//! Estimation: Mixing Datasets for Zero-shot Cross-dataset Transfer", TPAMI 2020, the MSE form of
//! its eqs. 1–4 with the multi-scale gradient-matching term of eq. 11), as MiDaS's published loss
//! code computes it (docs/models/midas_small.md, "Training loss").
//!
//! For each image the prediction is first aligned to the target by the least-squares scale `s`
//! and shift `t` over the valid pixels (the alignment is part of the graph: the gradient flows
//! through `s` and `t`). Then
//!
//! `L = Σ m·(s·p + t − g)² / (2·Σ m) + α · Σ_k Σ m_k-pair·|∇(R_k)| / Σ m_k`,
//!
//! the second sum over `scales` levels `k` of the residual `R = m·(s·p + t − g)` subsampled by
//! `2^k` (every `2^k`-th row and column, as `x[:, ::step, ::step]`), its forward differences
//! counted where both pixels are valid. Both sums run over the whole batch ("batch-based"
//! reduction). An image whose normal equations have a determinant of exactly 0 (no valid pixel,
//! one valid pixel) gets `s = t = 0`, as the original.

use fathom_autograd::{where_, Var};
use fathom_tensor::ops::nn::nchw;
use fathom_tensor::{Float, Result, Tensor};

use super::{check_same, fill_invalid, fill_invalid_var, prepare_mask};

/// Weights of [`ssi_loss`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SsiOptions {
    /// Weight α of the gradient-matching term (MiDaS: 0.5; 0 = the data term alone).
    pub alpha: f64,
    /// Levels of the gradient-matching term (MiDaS: 4, subsampling by 1, 2, 4, 8).
    pub scales: usize,
}

impl Default for SsiOptions {
    /// MiDaS's `ScaleAndShiftInvariantLoss()` defaults: α = 0.5 over 4 scales.
    fn default() -> Self {
        SsiOptions {
            alpha: 0.5,
            scales: 4,
        }
    }
}

/// Per-image least-squares scale and shift (`N×1×1×1` each) that bring `pred` closest to `target`
/// over the pixels where `mask` is 1: the solution of the 2×2 normal equations of
/// `min Σ m·(s·p + t − g)²`, and `s = t = 0` where their determinant is exactly 0 (as MiDaS's
/// code: a constant prediction whose sums do not round exactly gets an ill-determined fit). `pred`, `target` and
/// `mask` are `N×C×H×W` with invalid entries already finite (the mask 0/1).
pub fn scale_and_shift<T: Float>(
    pred: &Var<T>,
    target: &Tensor<T>,
    mask: &Tensor<T>,
) -> Result<(Var<T>, Var<T>)> {
    let axes = [1, 2, 3];
    let mp = pred.mul(&Var::constant(mask.clone()))?;
    let a00 = mp.mul(pred)?.sum(&axes, true)?;
    let a01 = mp.sum(&axes, true)?;
    let a11 = Var::constant(mask.sum(&axes, true)?);
    let b0 = mp.mul(&Var::constant(target.clone()))?.sum(&axes, true)?;
    let b1 = Var::constant(mask.mul(target)?.sum(&axes, true)?);
    let det = a00.mul(&a11)?.sub(&a01.mul(&a01)?)?;
    let solvable = det
        .value()
        .map(|d| if d != T::ZERO { T::ONE } else { T::ZERO });
    let safe_det = where_(&solvable, &det, &Var::constant(Tensor::scalar(T::ONE)))?;
    let zero = Var::constant(Tensor::scalar(T::ZERO));
    let scale = a11.mul(&b0)?.sub(&a01.mul(&b1)?)?.div(&safe_det)?;
    let shift = a00.mul(&b1)?.sub(&a01.mul(&b0)?)?.div(&safe_det)?;
    Ok((
        where_(&solvable, &scale, &zero)?,
        where_(&solvable, &shift, &zero)?,
    ))
}

/// MiDaS's scale-and-shift-invariant loss of `pred` against `target` (both `N×C×H×W`, MiDaS
/// uses C = 1 disparity maps), over the pixels where `mask` is non-zero; see the module
/// documentation. No valid pixel gives exactly 0 with a zero gradient.
pub fn ssi_loss<T: Float>(
    pred: &Var<T>,
    target: &Tensor<T>,
    mask: Option<&Tensor<T>>,
    opts: &SsiOptions,
) -> Result<Var<T>> {
    check_same("ssi_loss", pred.shape(), target.shape())?;
    nchw("ssi_loss", "pred", pred.value())?;
    let (m, n) = prepare_mask("ssi_loss", mask, target.shape())?;
    let p = fill_invalid_var(&m, pred, T::ZERO)?;
    let g = fill_invalid(&m, target, T::ZERO)?;
    let (s, t) = scale_and_shift(&p, &g, &m)?;
    let residual = p
        .mul(&s)?
        .add(&t)?
        .sub(&Var::constant(g))?
        .mul(&Var::constant(m.clone()))?;
    let data = residual
        .square()
        .sum_all()
        .mul_scalar(T::ONE / T::from_usize(2 * n.max(1)));
    if opts.alpha == 0.0 || opts.scales == 0 {
        return Ok(data);
    }
    let mut total: Option<Var<T>> = None;
    for k in 0..opts.scales {
        let term = gradient_matching(&residual, &m, 1 << k)?;
        total = Some(match total {
            None => term,
            Some(t) => t.add(&term)?,
        });
    }
    data.add(
        &total
            .expect("scales > 0")
            .mul_scalar(T::from_f64(opts.alpha)),
    )
}

/// One level of the gradient-matching term: `Σ m-pair·|∇R| / Σ m` on every `step`-th row and
/// column of the masked residual `residual` and of the 0/1 `mask`.
fn gradient_matching<T: Float>(residual: &Var<T>, mask: &Tensor<T>, step: usize) -> Result<Var<T>> {
    let (h, w) = (mask.shape()[2], mask.shape()[3]);
    let r = residual.slice(2, 0, h, step)?.slice(3, 0, w, step)?;
    let m = mask.slice(2, 0, h, step)?.slice(3, 0, w, step)?;
    let valid = m.sum_all().to_f64();
    let mut sum = Var::constant(Tensor::scalar(T::ZERO));
    for axis in [2, 3] {
        let len = m.shape()[axis];
        if len < 2 {
            continue;
        }
        let d = r
            .narrow(axis, 1, len - 1)?
            .sub(&r.narrow(axis, 0, len - 1)?)?;
        let pair = m
            .narrow(axis, 1, len - 1)?
            .mul(&m.narrow(axis, 0, len - 1)?)?;
        sum = sum.add(&d.abs().mul(&Var::constant(pair))?.sum_all())?;
    }
    Ok(sum.mul_scalar(T::from_f64(1.0 / valid.max(1.0))))
}
