//! Feature-level losses: the MAE knowledge-distillation loss of the lightweight underwater KD
//! paper, and the perceptual (feature) loss of Johnson et al. 2016 / the UAV paper.

use fathom_autograd::Var;
use fathom_tensor::ops::nn::Pool2dOptions;
use fathom_tensor::{Error, Float, Result};

use super::check_same;

/// Pooling of the two sides of [`mae_kd_loss`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct KdOptions {
    /// Max pooling applied to the teacher features `F_T`.
    pub teacher_pool: Pool2dOptions,
    /// Max pooling applied to the student features `F_S`.
    pub student_pool: Pool2dOptions,
}

impl Default for KdOptions {
    /// The spec's resolution reconciliation (kd_guidedepth_uwdepth.md §3.1): teacher range maps at
    /// 240×320 pooled k4/s4, student GTM features at 120×160 pooled k2/s2, both to 60×80 cells
    /// covering the same 8×8 input pixels.
    fn default() -> Self {
        KdOptions {
            teacher_pool: Pool2dOptions::new(4),
            student_pool: Pool2dOptions::new(2),
        }
    }
}

/// MAE-KD feature loss (KD paper, seed 000 eq. 3): `L_kd = (1/N) Σ |P_T(F_T) − P_S(F_S)|`, where
/// `P` are max poolings and `N` is the number of elements of the pooled maps (N·C·H·W, all
/// averaged). Both inputs are N×C×H×W and must pool to one shape. The teacher is normally a
/// constant (a frozen network's output, or [`Var::detach`]ed); if it is a parameter it gets a
/// gradient too.
pub fn mae_kd_loss<T: Float>(
    teacher: &Var<T>,
    student: &Var<T>,
    opts: &KdOptions,
) -> Result<Var<T>> {
    let t = teacher.max_pool2d(&opts.teacher_pool)?;
    let s = student.max_pool2d(&opts.student_pool)?;
    check_same("mae_kd_loss", t.shape(), s.shape())?;
    Ok(t.sub(&s)?.abs().mean_all())
}

/// Distance of [`feature_loss`].
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum FeatureDistance {
    /// Mean absolute difference.
    L1,
    /// Mean squared difference: `‖φ(ŷ) − φ(y)‖²₂ / (N·C·H·W)` (Johnson et al.'s `1/(CHW)`, averaged
    /// over the batch).
    L2,
}

/// Perceptual / feature loss: `Σ_j w_j · mean dist(φ_j(ŷ), φ_j(y))` over pairs of feature maps
/// (any shapes, equal within a pair). `weights = None` weighs every layer 1. The network producing
/// the features is the caller's; target features are normally constants.
pub fn feature_loss<T: Float>(
    pred: &[Var<T>],
    target: &[Var<T>],
    weights: Option<&[f64]>,
    dist: FeatureDistance,
) -> Result<Var<T>> {
    if pred.len() != target.len() || pred.is_empty() {
        return Err(Error::invalid(
            "feature_loss",
            format!(
                "need the same non-zero number of prediction and target feature maps, got {} and {}",
                pred.len(),
                target.len()
            ),
        ));
    }
    if let Some(w) = weights {
        if w.len() != pred.len() {
            return Err(Error::invalid(
                "feature_loss",
                format!("{} weights for {} feature maps", w.len(), pred.len()),
            ));
        }
    }
    let mut total: Option<Var<T>> = None;
    for (j, (p, t)) in pred.iter().zip(target).enumerate() {
        check_same("feature_loss", p.shape(), t.shape())?;
        let d = p.sub(t)?;
        let e = match dist {
            FeatureDistance::L1 => d.abs(),
            FeatureDistance::L2 => d.square(),
        }
        .mean_all();
        let e = match weights {
            Some(w) => e.mul_scalar(T::from_f64(w[j])),
            None => e,
        };
        total = Some(match total {
            None => e,
            Some(acc) => acc.add(&e)?,
        });
    }
    Ok(total.expect("at least one feature map"))
}
