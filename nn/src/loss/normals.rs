//! The surface-normal loss of back-projected depth: TransCG's smoothness term
//! (`utils/functions.py`, `get_surface_normal_from_depth`; `utils/criterion.py`, `smooth_loss`).
//!
//! Each pixel `(v, u)` of depth `z` is back-projected to `P = (z·r_x, z·r_y, z)` with the camera
//! rays `r_x = (u − c_x)/f_x`, `r_y = (v − c_y)/f_y` ([`camera_rays`]). The tangents are forward
//! differences `∂ᵤP = P[v, u+1] − P[v, u]`, `∂ᵥP = P[v+1, u] − P[v, u]`, the normal
//! `n = (∂ᵤP × ∂ᵥP)/(‖∂ᵤP × ∂ᵥP‖ + 10⁻⁸)`, and the loss the mean over the mask of
//! `1 − cos(n_pred, n_gt)` with PyTorch's `cosine_similarity` (each vector divided by
//! `max(‖·‖, 10⁻⁸)`). TransCG sets the tangents of the last column and row to 0, so the normal there
//! is 0 and its cosine 0: those pixels add exactly 1 each to the sum and nothing to the gradient,
//! which is how they are counted here.

use fathom_autograd::Var;
use fathom_tensor::ops::nn::nchw;
use fathom_tensor::{ensure, Float, Result, Tensor};

use super::{check_same, prepare_mask};

/// ε of the normal's normalisation and of the cosine's norms (TransCG's and PyTorch's 1e-8).
pub const NORMAL_EPS: f64 = 1e-8;

/// The camera rays `((u − c_x)/f_x, (v − c_y)/f_y)` of an `h × w` image as a `2×H×W` tensor
/// (`u` the column, `v` the row index); stack one per image for [`xyz_normal_loss`].
pub fn camera_rays<T: Float>(fx: f64, fy: f64, cx: f64, cy: f64, h: usize, w: usize) -> Tensor<T> {
    let mut data = Vec::with_capacity(2 * h * w);
    for _v in 0..h {
        for u in 0..w {
            data.push(T::from_f64((u as f64 - cx) / fx));
        }
    }
    for v in 0..h {
        for _u in 0..w {
            data.push(T::from_f64((v as f64 - cy) / fy));
        }
    }
    Tensor::from_vec(data, &[2, h, w]).expect("2·h·w values")
}

/// The unnormalised normal `∂ᵤP × ∂ᵥP` on the top-left `(H−1)×(W−1)` pixels as three
/// `N×1×(H−1)×(W−1)` components, from depth `z` (`N×1×H×W`) and rays (`N×2×H×W`).
fn tangent_cross<T: Float>(z: &Var<T>, rays: &Tensor<T>) -> Result<[Var<T>; 3]> {
    let [_, _, h, w] = nchw("xyz_normal_loss", "depth", z.value())?;
    let (hh, ww) = (h - 1, w - 1);
    let x = z.mul(&Var::constant(rays.narrow(1, 0, 1)?))?;
    let y = z.mul(&Var::constant(rays.narrow(1, 1, 1)?))?;
    let at =
        |v: &Var<T>, r: usize, c: usize| -> Result<Var<T>> { v.narrow(2, r, hh)?.narrow(3, c, ww) };
    let du = |v: &Var<T>| -> Result<Var<T>> { at(v, 0, 1)?.sub(&at(v, 0, 0)?) };
    let dv = |v: &Var<T>| -> Result<Var<T>> { at(v, 1, 0)?.sub(&at(v, 0, 0)?) };
    let (ux, uy, uz) = (du(&x)?, du(&y)?, du(z)?);
    let (vx, vy, vz) = (dv(&x)?, dv(&y)?, dv(z)?);
    Ok([
        uy.mul(&vz)?.sub(&uz.mul(&vy)?)?,
        uz.mul(&vx)?.sub(&ux.mul(&vz)?)?,
        ux.mul(&vy)?.sub(&uy.mul(&vx)?)?,
    ])
}

/// `‖(a, b, c)‖` with a derivative that stays finite at the zero vector (0 there, as PyTorch's
/// `norm`): the squared norm is clamped at 10⁻³⁰ before the root.
fn norm3<T: Float>(v: &[Var<T>; 3]) -> Result<Var<T>> {
    let s = v[0].square().add(&v[1].square())?.add(&v[2].square())?;
    Ok(s.clamp(Some(T::from_f64(1e-30)), None).sqrt())
}

/// `v/(‖v‖ + ε)` per pixel (TransCG's `get_surface_normal_from_xyz`).
fn normalise<T: Float>(v: [Var<T>; 3]) -> Result<[Var<T>; 3]> {
    let d = norm3(&v)?.add_scalar(T::from_f64(NORMAL_EPS));
    let [a, b, c] = v;
    Ok([a.div(&d)?, b.div(&d)?, c.div(&d)?])
}

/// `v/max(‖v‖, ε)` per pixel (inside PyTorch's `cosine_similarity`).
fn unit<T: Float>(v: [Var<T>; 3]) -> Result<[Var<T>; 3]> {
    let d = norm3(&v)?.clamp(Some(T::from_f64(NORMAL_EPS)), None);
    let [a, b, c] = v;
    Ok([a.div(&d)?, b.div(&d)?, c.div(&d)?])
}

/// TransCG's surface-normal loss (module docs) of predicted depth `pred` against depth `target`
/// (both `N×1×H×W` metres, `H, W ≥ 2`) with camera `rays` `N×2×H×W` ([`camera_rays`] per image),
/// averaged over the non-zero pixels of `mask` (0 when there are none). The target's normals are
/// constants.
pub fn xyz_normal_loss<T: Float>(
    pred: &Var<T>,
    target: &Tensor<T>,
    rays: &Tensor<T>,
    mask: &Tensor<T>,
) -> Result<Var<T>> {
    const OP: &str = "xyz_normal_loss";
    check_same(OP, pred.shape(), target.shape())?;
    let [n, c, h, w] = nchw(OP, "pred", pred.value())?;
    ensure!(
        c == 1 && h >= 2 && w >= 2,
        OP,
        "needs N×1×H×W with H, W ≥ 2, got {:?}",
        pred.shape()
    );
    ensure!(
        rays.shape() == [n, 2, h, w],
        OP,
        "rays must be {:?}, got {:?}",
        [n, 2, h, w],
        rays.shape()
    );
    let (m, count) = prepare_mask(OP, Some(mask), target.shape())?;
    let pred_n = unit(normalise(tangent_cross(pred, rays)?)?)?;
    let gt_n = unit(normalise(tangent_cross(
        &Var::constant(target.clone()),
        rays,
    )?)?)?;
    let cos = pred_n[0]
        .mul(&gt_n[0].detach())?
        .add(&pred_n[1].mul(&gt_n[1].detach())?)?
        .add(&pred_n[2].mul(&gt_n[2].detach())?)?;
    let interior = m.narrow(2, 0, h - 1)?.narrow(3, 0, w - 1)?;
    let interior_count = interior.data().iter().filter(|&&v| v != T::ZERO).count();
    let border_count = count - interior_count;
    let sum = cos.mul(&Var::constant(interior))?.sum_all().neg();
    let total = sum.add_scalar(T::from_usize(interior_count + border_count));
    Ok(total.mul_scalar(T::ONE / T::from_usize(count.max(1))))
}
