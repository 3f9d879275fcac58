//! Pointwise depth losses: SILog (Eigen and parametrised forms), RMSE, L1, MSE and BerHu.
//!
//! All follow the masking conventions of [`crate::loss`]: means over valid pixels, exactly 0 with
//! no valid pixel.

use fathom_autograd::Var;
use fathom_tensor::{Float, Result, Tensor};

use super::{
    check_same, fill_invalid, fill_invalid_var, masked_diff, mean_over, prepare_mask, safe_sqrt,
    SQRT_GRAD_EPS,
};

/// Parameters of [`silog`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SilogOptions {
    /// λ, the weight of the squared-mean term.
    pub lambda: f64,
    /// α (the KD paper's β, eq. 6): the output scale.
    pub alpha: f64,
    /// Take the square root (parametrised form) or not (Eigen's form).
    pub sqrt: bool,
    /// ε added to both depths inside the logarithms (UwDepth: 1e-10; Eigen: 0).
    pub log_eps: f64,
}

impl SilogOptions {
    /// Eigen et al. 2014: `mean d² − 0.5·(mean d)²`, no root, no scale.
    pub fn eigen() -> Self {
        SilogOptions {
            lambda: 0.5,
            alpha: 1.0,
            sqrt: false,
            log_eps: 0.0,
        }
    }
    /// UwDepth (`uw_depth/utils/loss.py`), used by the KD paper: `10·√(mean d² − 0.85·(mean d)²)`
    /// with `d = ln(p + 1e-10) − ln(g + 1e-10)`.
    pub fn uwdepth() -> Self {
        SilogOptions {
            lambda: 0.85,
            alpha: 10.0,
            sqrt: true,
            log_eps: 1e-10,
        }
    }
}

/// Scale-invariant log loss.
///
/// With `d = ln(p + ε) − ln(g + ε)` over the `n` valid pixels:
/// `v = (1/n)Σd² − λ·((1/n)Σd)²`, and the loss is `α·v` (Eigen et al. 2014, NIPS, λ = 0.5) or
/// `α·√v` (`opts.sqrt`; UwDepth / KD paper eq. 6, α = 10, λ = 0.85; the root uses
/// [`safe_sqrt`]). Predictions must be positive at valid pixels (or use `log_eps`); invalid pixels
/// are set to 1 before the logarithm. The mean is over every valid element of the batch pooled,
/// as in both sources.
pub fn silog<T: Float>(
    pred: &Var<T>,
    target: &Tensor<T>,
    mask: Option<&Tensor<T>>,
    opts: &SilogOptions,
) -> Result<Var<T>> {
    check_same("silog", pred.shape(), target.shape())?;
    let (m, n) = prepare_mask("silog", mask, target.shape())?;
    let eps = T::from_f64(opts.log_eps);
    let p = fill_invalid_var(&m, pred, T::ONE)?.add_scalar(eps).ln();
    let g = fill_invalid(&m, target, T::ONE)?.add_scalar(eps).ln();
    // Exactly 0 at invalid pixels (ln(1+ε) − ln(1+ε)); the product with the mask makes sure.
    let d = p.sub(&Var::constant(g))?.mul(&Var::constant(m))?;
    let md2 = mean_over(&d.square(), n);
    let md = mean_over(&d, n);
    let v = md2.sub(&md.square().mul_scalar(T::from_f64(opts.lambda)))?;
    let v = if opts.sqrt {
        safe_sqrt(&v, SQRT_GRAD_EPS)
    } else {
        v
    };
    Ok(v.mul_scalar(T::from_f64(opts.alpha)))
}

/// Eigen's form: `mean d² − λ(mean d)²` with `d = ln p − ln g` (λ = 0.5 in the paper).
pub fn silog_eigen<T: Float>(
    pred: &Var<T>,
    target: &Tensor<T>,
    mask: Option<&Tensor<T>>,
    lambda: f64,
) -> Result<Var<T>> {
    silog(
        pred,
        target,
        mask,
        &SilogOptions {
            lambda,
            ..SilogOptions::eigen()
        },
    )
}

/// Root mean squared error over the valid pixels: `√((1/n)Σ(p − g)²)` (KD paper eq. 5; UwDepth's
/// `RMSELoss`), with [`safe_sqrt`] so `p == g` gives 0 and a zero gradient.
pub fn rmse<T: Float>(
    pred: &Var<T>,
    target: &Tensor<T>,
    mask: Option<&Tensor<T>>,
) -> Result<Var<T>> {
    let (d, _, n) = masked_diff("rmse", pred, target, mask)?;
    Ok(safe_sqrt(&mean_over(&d.square(), n), SQRT_GRAD_EPS))
}

/// Mean squared error over the valid pixels: `(1/n)Σ(p − g)²`.
pub fn mse<T: Float>(
    pred: &Var<T>,
    target: &Tensor<T>,
    mask: Option<&Tensor<T>>,
) -> Result<Var<T>> {
    let (d, _, n) = masked_diff("mse", pred, target, mask)?;
    Ok(mean_over(&d.square(), n))
}

/// Mean absolute error (L1) over the valid pixels: `(1/n)Σ|p − g|` (gradient 0 where `p == g`).
pub fn l1<T: Float>(pred: &Var<T>, target: &Tensor<T>, mask: Option<&Tensor<T>>) -> Result<Var<T>> {
    let (d, _, n) = masked_diff("l1", pred, target, mask)?;
    Ok(mean_over(&d.abs(), n))
}

/// Reverse Huber (BerHu) loss of Laina et al. 2016 (FCRN), with the literature's threshold
/// `c = 0.2·max|p − g|` over the valid pixels of the whole batch, **detached** (no gradient flows
/// through `c`, as in FCRN and its PyTorch ports). See [`berhu_with_threshold`] for the formula.
pub fn berhu<T: Float>(
    pred: &Var<T>,
    target: &Tensor<T>,
    mask: Option<&Tensor<T>>,
) -> Result<Var<T>> {
    let (d, _, _) = masked_diff("berhu", pred, target, mask)?;
    let c = d
        .value()
        .data()
        .iter()
        .fold(T::ZERO, |a, &v| a.max(v.abs()))
        .to_f64()
        * 0.2;
    berhu_with_threshold(pred, target, mask, c)
}

/// BerHu with a given threshold `c`: per valid pixel with `x = p − g`,
/// `|x|` where `|x| ≤ c`, `(x² + c²)/(2c)` where `|x| > c`; mean over the valid pixels.
/// `c ≤ 0` gives plain L1 ([`berhu`] passes `c = 0` only when every valid `x` is 0).
pub fn berhu_with_threshold<T: Float>(
    pred: &Var<T>,
    target: &Tensor<T>,
    mask: Option<&Tensor<T>>,
    c: f64,
) -> Result<Var<T>> {
    let (d, _, n) = masked_diff("berhu", pred, target, mask)?;
    let a = d.abs();
    if c <= 0.0 {
        return Ok(mean_over(&a, n));
    }
    let ct = T::from_f64(c);
    let quad = d
        .square()
        .mul_scalar(T::from_f64(0.5 / c))
        .add_scalar(T::from_f64(0.5 * c));
    let sel = a.value().gt(&Tensor::scalar(ct))?;
    let l = fathom_autograd::where_(&sel, &quad, &a)?;
    Ok(mean_over(&l, n))
}
