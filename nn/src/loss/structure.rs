//! Structural losses on N×C×H×W maps: SSIM, image-gradient L1, edge-aware smoothness and the
//! surface-normal cosine loss.

use fathom_autograd::Var;
use fathom_tensor::ops::nn::{nchw, Conv2dOptions, Pool2dOptions};
use fathom_tensor::{ensure, Float, PadMode, Result, Tensor};

use super::{check_same, fill_invalid, fill_invalid_var, mean_over, prepare_mask};

/// The local window of [`ssim`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum SsimWindow {
    /// A normalised `size × size` Gaussian of standard deviation `sigma`, applied as a depthwise
    /// convolution with zero padding `size/2` (Wang et al. 2004; `pytorch_ssim`, used by
    /// GuideDepth/DenseDepth: 11×11, σ = 1.5).
    Gaussian {
        /// Window side (odd).
        size: usize,
        /// Standard deviation in pixels.
        sigma: f64,
    },
    /// A 3×3 box (average pooling, stride 1) after reflection padding by 1 — monodepth2's `SSIM`
    /// module; our choice for SRNet-Trans's "3×3 window".
    Box3,
}

/// How [`ssim_loss`] turns the SSIM index into a loss.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum SsimLossForm {
    /// `(1 − SSIM)/2`, in [0, 1] because SSIM ∈ [−1, 1]; GuideDepth (which also clamps to [0, 1],
    /// a no-op) and our SRNet-Trans choice. The default.
    Half,
    /// `1 − SSIM`, in [0, 2] (e.g. pytorch-msssim users).
    Full,
}

/// Parameters of [`ssim`] / [`ssim_loss`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SsimOptions {
    /// The window.
    pub window: SsimWindow,
    /// Dynamic range `L` of the values (C1 = (k1·L)², C2 = (k2·L)²).
    pub data_range: f64,
    /// k1 (0.01).
    pub k1: f64,
    /// k2 (0.03).
    pub k2: f64,
    /// Loss form of [`ssim_loss`].
    pub form: SsimLossForm,
}

impl SsimOptions {
    /// 11×11 Gaussian, σ = 1.5, C1 = (0.01·L)², C2 = (0.03·L)², loss (1 − SSIM)/2.
    pub fn gaussian(data_range: f64) -> Self {
        SsimOptions {
            window: SsimWindow::Gaussian {
                size: 11,
                sigma: 1.5,
            },
            data_range,
            k1: 0.01,
            k2: 0.03,
            form: SsimLossForm::Half,
        }
    }
    /// The 3×3 box variant (reflection padding), same constants.
    pub fn box3(data_range: f64) -> Self {
        SsimOptions {
            window: SsimWindow::Box3,
            ..Self::gaussian(data_range)
        }
    }
}

impl Default for SsimOptions {
    /// [`SsimOptions::gaussian`] with L = 1.
    fn default() -> Self {
        Self::gaussian(1.0)
    }
}

/// The normalised 1-D Gaussian of `pytorch_ssim`: `exp(−(i − size/2)²/(2σ²))`, summing to 1.
pub fn gaussian_1d(size: usize, sigma: f64) -> Vec<f64> {
    let c = (size / 2) as f64;
    let g: Vec<f64> = (0..size)
        .map(|i| (-(i as f64 - c).powi(2) / (2.0 * sigma * sigma)).exp())
        .collect();
    let s: f64 = g.iter().sum();
    g.into_iter().map(|v| v / s).collect()
}

fn window_filter<T: Float>(x: &Var<T>, w: &SsimWindow, kernel: Option<&Var<T>>) -> Result<Var<T>> {
    match w {
        SsimWindow::Gaussian { size, .. } => {
            let c = x.shape()[1];
            x.conv2d(
                kernel.expect("gaussian kernel"),
                None,
                &Conv2dOptions::new().padding(size / 2).groups(c),
            )
        }
        SsimWindow::Box3 => x
            .pad(&[(1, 1), (1, 1)], PadMode::Reflect)?
            .avg_pool2d(&Pool2dOptions::new(3).stride(1), true),
    }
}

/// Mean SSIM index of `x` and `y` (N×C×H×W, same shape):
/// `SSIM = ((2μxμy + C1)(2σxy + C2)) / ((μx² + μy² + C1)(σx² + σy² + C2))` per pixel and channel,
/// with local statistics from the window (`σx² = w∗x² − μx²`, `σxy = w∗(xy) − μxμy`), averaged
/// over the SSIM map's entries where `mask` (broadcast to N×C×H×W) is set; no valid entry gives 0.
/// The inputs must be finite everywhere (the window reaches into invalid neighbours).
pub fn ssim<T: Float>(
    x: &Var<T>,
    y: &Var<T>,
    mask: Option<&Tensor<T>>,
    opts: &SsimOptions,
) -> Result<Var<T>> {
    check_same("ssim", x.shape(), y.shape())?;
    let [_, c, h, w] = nchw("ssim", "x", x.value())?;
    let kernel = match opts.window {
        SsimWindow::Gaussian { size, sigma } => {
            ensure!(
                size % 2 == 1,
                "ssim",
                "Gaussian window size must be odd, got {size}"
            );
            let g = gaussian_1d(size, sigma);
            let mut k = Vec::with_capacity(c * size * size);
            for _ in 0..c {
                for a in &g {
                    for b in &g {
                        k.push(T::from_f64(a * b));
                    }
                }
            }
            Some(Var::constant(Tensor::from_vec(k, &[c, 1, size, size])?))
        }
        SsimWindow::Box3 => {
            ensure!(
                h >= 2 && w >= 2,
                "ssim",
                "the box window needs H, W ≥ 2, got {h}×{w}"
            );
            None
        }
    };
    let f = |t: &Var<T>| window_filter(t, &opts.window, kernel.as_ref());
    let (mx, my) = (f(x)?, f(y)?);
    let (mx2, my2, mxy) = (mx.square(), my.square(), mx.mul(&my)?);
    let sx = f(&x.square())?.sub(&mx2)?;
    let sy = f(&y.square())?.sub(&my2)?;
    let sxy = f(&x.mul(y)?)?.sub(&mxy)?;
    let c1 = T::from_f64((opts.k1 * opts.data_range).powi(2));
    let c2 = T::from_f64((opts.k2 * opts.data_range).powi(2));
    let two = T::from_f64(2.0);
    let num = mxy
        .mul_scalar(two)
        .add_scalar(c1)
        .mul(&sxy.mul_scalar(two).add_scalar(c2))?;
    let den = mx2
        .add(&my2)?
        .add_scalar(c1)
        .mul(&sx.add(&sy)?.add_scalar(c2))?;
    let map = num.div(&den)?;
    let (m, n) = prepare_mask("ssim", mask, map.shape())?;
    Ok(mean_over(&map.mul(&Var::constant(m))?, n))
}

/// SSIM loss: `(1 − SSIM)/2` or `1 − SSIM` per `opts.form` (see [`SsimLossForm`]).
pub fn ssim_loss<T: Float>(
    pred: &Var<T>,
    target: &Var<T>,
    mask: Option<&Tensor<T>>,
    opts: &SsimOptions,
) -> Result<Var<T>> {
    let s = ssim(pred, target, mask, opts)?;
    Ok(match opts.form {
        SsimLossForm::Half => s.neg().add_scalar(T::ONE).mul_scalar(T::from_f64(0.5)),
        SsimLossForm::Full => s.neg().add_scalar(T::ONE),
    })
}

/// Forward differences along `axis` (2 = y, 3 = x): `v[i+1] − v[i]`.
fn diff_var<T: Float>(v: &Var<T>, axis: usize) -> Result<Var<T>> {
    let n = v.shape()[axis];
    v.narrow(axis, 1, n - 1)?.sub(&v.narrow(axis, 0, n - 1)?)
}

fn diff_t<T: Float>(v: &Tensor<T>, axis: usize) -> Result<Tensor<T>> {
    let n = v.shape()[axis];
    v.narrow(axis, 1, n - 1)?.sub(&v.narrow(axis, 0, n - 1)?)
}

/// Pair mask along `axis`: both neighbours valid.
fn pair_mask<T: Float>(m: &Tensor<T>, axis: usize) -> Result<Tensor<T>> {
    let n = m.shape()[axis];
    m.narrow(axis, 1, n - 1)?.mul(&m.narrow(axis, 0, n - 1)?)
}

/// Image-gradient L1 loss (DenseDepth / GuideDepth `alhashim` edge term):
/// `[Σ|∂ᵧp − ∂ᵧg| + Σ|∂ₓp − ∂ₓg|] / n` with forward differences, each sum over the differences
/// whose two pixels are both valid, and `n` the number of valid **pixels**. With no mask this is
/// exactly GuideDepth's `mean(|dy_p − dy_g| + |dx_p − dx_g|)` over N·C·H·W, whose zero-padded last
/// row/column contribute 0 to the sums.
pub fn gradient_l1_loss<T: Float>(
    pred: &Var<T>,
    target: &Tensor<T>,
    mask: Option<&Tensor<T>>,
) -> Result<Var<T>> {
    check_same("gradient_l1_loss", pred.shape(), target.shape())?;
    nchw("gradient_l1_loss", "pred", pred.value())?;
    let (m, n) = prepare_mask("gradient_l1_loss", mask, target.shape())?;
    let p = fill_invalid_var(&m, pred, T::ZERO)?;
    let g = fill_invalid(&m, target, T::ZERO)?;
    let mut total: Option<Var<T>> = None;
    for axis in [2, 3] {
        let d = diff_var(&p, axis)?.sub(&Var::constant(diff_t(&g, axis)?))?;
        let s = d.abs().mul(&Var::constant(pair_mask(&m, axis)?))?.sum_all();
        total = Some(match total {
            None => s,
            Some(t) => t.add(&s)?,
        });
    }
    Ok(total
        .expect("two axes")
        .mul_scalar(T::ONE / T::from_usize(n.max(1))))
}

/// Edge-aware smoothness (Godard et al. 2017; monodepth2 `get_smooth_loss`):
/// `mean|∂ₓd|·e^{−|∂ₓI|} + mean|∂ᵧd|·e^{−|∂ᵧI|}`, where `|∂I|` is the mean over the image's
/// channels of the absolute forward difference and each mean is over the difference pairs whose
/// two depth pixels are valid (`mask` broadcasts to the depth's shape). `depth` is N×C×H×W
/// (normally C = 1; monodepth2 first divides disparity by its mean — the caller's choice),
/// `image` N×Ci×H×W.
pub fn edge_aware_smoothness<T: Float>(
    depth: &Var<T>,
    image: &Tensor<T>,
    mask: Option<&Tensor<T>>,
) -> Result<Var<T>> {
    let [n, _, h, w] = nchw("edge_aware_smoothness", "depth", depth.value())?;
    let [ni, _, hi, wi] = nchw("edge_aware_smoothness", "image", image)?;
    ensure!(
        (n, h, w) == (ni, hi, wi),
        "edge_aware_smoothness",
        "depth {:?} and image {:?} differ in N, H or W",
        depth.shape(),
        image.shape()
    );
    let (m, _) = prepare_mask("edge_aware_smoothness", mask, depth.shape())?;
    let d = fill_invalid_var(&m, depth, T::ZERO)?;
    let mut total: Option<Var<T>> = None;
    for axis in [3, 2] {
        let wgt = diff_t(image, axis)?.abs().mean(&[1], true)?.neg().exp();
        let pm = pair_mask(&m, axis)?;
        let cnt = pm.data().iter().filter(|&&v| v != T::ZERO).count();
        let s = diff_var(&d, axis)?
            .abs()
            .mul(&Var::constant(wgt.mul(&pm)?))?;
        let s = mean_over(&s, cnt);
        total = Some(match total {
            None => s,
            Some(t) => t.add(&s)?,
        });
    }
    Ok(total.expect("two axes"))
}

/// Surface-normal cosine loss from depth gradients: at each pixel (i, j) of the top-left
/// (H−1)×(W−1) region, `n = (−∂ₓz, −∂ᵧz, 1)/‖·‖` with forward differences
/// `∂ₓz = z[i, j+1] − z[i, j]`, `∂ᵧz = z[i+1, j] − z[i, j]`; the loss is `mean (1 − n_p·n_g)` over
/// the pixels whose three samples are valid. (TransCG instead crosses the gradients of the
/// back-projected XYZ map, which needs intrinsics; this is the image-plane form.)
pub fn normal_cosine_loss<T: Float>(
    pred: &Var<T>,
    target: &Tensor<T>,
    mask: Option<&Tensor<T>>,
) -> Result<Var<T>> {
    check_same("normal_cosine_loss", pred.shape(), target.shape())?;
    let [_, _, h, w] = nchw("normal_cosine_loss", "pred", pred.value())?;
    ensure!(
        h >= 2 && w >= 2,
        "normal_cosine_loss",
        "needs H, W ≥ 2, got {h}×{w}"
    );
    let (m, _) = prepare_mask("normal_cosine_loss", mask, target.shape())?;
    let p = fill_invalid_var(&m, pred, T::ZERO)?;
    let g = fill_invalid(&m, target, T::ZERO)?;
    let (hh, ww) = (h - 1, w - 1);
    let cv =
        |v: &Var<T>, r: usize, c: usize| -> Result<Var<T>> { v.narrow(2, r, hh)?.narrow(3, c, ww) };
    let ct = |v: &Tensor<T>, r: usize, c: usize| -> Result<Tensor<T>> {
        v.narrow(2, r, hh)?.narrow(3, c, ww)
    };
    let p0 = cv(&p, 0, 0)?;
    let dxp = cv(&p, 0, 1)?.sub(&p0)?;
    let dyp = cv(&p, 1, 0)?.sub(&p0)?;
    let g0 = ct(&g, 0, 0)?;
    let dxg = ct(&g, 0, 1)?.sub(&g0)?;
    let dyg = ct(&g, 1, 0)?.sub(&g0)?;
    let ng = dxg.square().add(&dyg.square())?.add_scalar(T::ONE).sqrt();
    let np = dxp.square().add(&dyp.square())?.add_scalar(T::ONE).sqrt();
    let dot = dxp
        .mul(&Var::constant(dxg))?
        .add(&dyp.mul(&Var::constant(dyg))?)?
        .add_scalar(T::ONE);
    let cos = dot.div(&np.mul(&Var::constant(ng))?)?;
    let valid = ct(&m, 0, 0)?.mul(&ct(&m, 0, 1)?)?.mul(&ct(&m, 1, 0)?)?;
    let n = valid.data().iter().filter(|&&v| v != T::ZERO).count();
    let l = cos.neg().add_scalar(T::ONE).mul(&Var::constant(valid))?;
    Ok(mean_over(&l, n))
}
