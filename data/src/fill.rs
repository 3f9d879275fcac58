//! Hole filling of a depth map guided by its RGB image: the colorization fill of the NYU Depth v2
//! toolbox (`fill_depth_colorization.m`, after Levin, Lischinski and Weiss, "Colorization using
//! Optimization", SIGGRAPH 2004), which produced NYU's filled depth maps. Facts and choices:
//! docs/fill.md.
//!
//! Every pixel's depth should equal the weighted mean of its 3×3 neighbours', the weights falling
//! with the grey-level difference (`w ∝ exp(−(Y_n − Y_p)² / σ_p²)`, normalised over the window),
//! and each measured pixel is pulled towards its measurement with weight α. Both in one sparse
//! linear system over all `H·W` pixels, `(A + α·K) x = α·K·d`, with `A = I − W` (rows of `W` sum
//! to 1, so `A` is not symmetric) and `K` the diagonal 0/1 mask of measured pixels, solved by
//! faer's sparse LU. Depth is divided by its largest measured value (and clamped to 1) before the
//! solve and multiplied back after, as the toolbox does.

use faer::linalg::solvers::Solve;
use faer::sparse::{SparseColMat, Triplet};
use faer::Mat;
use fathom_tensor::{Error, Result, Tensor};

/// Settings of [`fill_depth_colorization`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct FillOptions {
    /// Weight α of a measured pixel's pull towards its measurement (the toolbox's `alpha`, 1).
    pub alpha: f64,
    /// A depth value that marks a missing pixel besides 0 and non-finite values: the NYU
    /// toolbox also treats exactly 10 m (the Kinect's saturated reading) as missing.
    pub missing: Option<f32>,
    /// Keep the measured pixels' values instead of the solution's, which pulls each towards its
    /// neighbours' weighted mean (with α = 1 about halfway: `2x − Σ w·x_n = d`): what the common
    /// Python port of the toolbox returns. Off in the toolbox.
    pub keep_measured: bool,
}

impl FillOptions {
    /// The NYU toolbox exactly: α = 1, 0 and 10 m missing, every pixel from the solution.
    pub fn nyu_toolbox() -> Self {
        FillOptions {
            alpha: 1.0,
            missing: Some(10.0),
            keep_measured: false,
        }
    }
}

impl Default for FillOptions {
    /// α = 1, only 0 and non-finite depth missing, every pixel from the solution.
    fn default() -> Self {
        FillOptions {
            alpha: 1.0,
            missing: None,
            keep_measured: false,
        }
    }
}

/// MATLAB's `rgb2gray` luma weights (ITU-R BT.601), which the toolbox's grey image uses.
pub const GRAY_WEIGHTS: [f64; 3] = [0.2989, 0.5870, 0.1140];

/// The grey image of a `3×H×W` RGB image in [0, 1], row-major `H·W`.
pub fn gray(rgb: &Tensor<f32>) -> Result<Vec<f64>> {
    let s = rgb.shape();
    if s.len() != 3 || s[0] != 3 {
        return Err(Error::invalid(
            "fill_depth_colorization",
            format!("the RGB image must be 3×H×W, got {s:?}"),
        ));
    }
    let plane = s[1] * s[2];
    let d = rgb.data();
    Ok((0..plane)
        .map(|i| {
            GRAY_WEIGHTS[0] * d[i] as f64
                + GRAY_WEIGHTS[1] * d[plane + i] as f64
                + GRAY_WEIGHTS[2] * d[2 * plane + i] as f64
        })
        .collect())
}

/// The normalised affinity weights of pixel `(i, j)` to its neighbours in the 3×3 window
/// (clipped at the image border): `(neighbour index, weight)` in the first `n` entries of the
/// array, the weights summing to 1: `exp(−(Y_n − Y_p)² / σ²)` with
/// `σ² = max(0.6·var, min_n (Y_n − Y_p)² / ln 100, 2e-6)`, the variance over the window including
/// the centre (the toolbox's `csig`).
pub fn window_weights(
    gray: &[f64],
    h: usize,
    w: usize,
    i: usize,
    j: usize,
) -> ([(usize, f64); 8], usize) {
    let centre = gray[i * w + j];
    let mut out = [(0usize, 0.0f64); 8];
    let mut n = 0;
    for ii in i.saturating_sub(1)..(i + 2).min(h) {
        for jj in j.saturating_sub(1)..(j + 2).min(w) {
            if (ii, jj) != (i, j) {
                out[n] = (ii * w + jj, gray[ii * w + jj]);
                n += 1;
            }
        }
    }
    let window = &mut out[..n];
    let count = n as f64 + 1.0;
    let mean = (window.iter().map(|(_, g)| g).sum::<f64>() + centre) / count;
    let var = (window.iter().map(|(_, g)| (g - mean).powi(2)).sum::<f64>()
        + (centre - mean).powi(2))
        / count;
    let nearest = window
        .iter()
        .map(|(_, g)| (g - centre).powi(2))
        .fold(f64::INFINITY, f64::min);
    let sigma2 = (0.6 * var).max(nearest / 100f64.ln()).max(2e-6);
    for (_, g) in window.iter_mut() {
        *g = (-(*g - centre).powi(2) / sigma2).exp();
    }
    let sum: f64 = window.iter().map(|(_, g)| g).sum();
    for (_, g) in window.iter_mut() {
        *g /= sum;
    }
    (out, n)
}

/// The system `(A + α·K) x = b` of the fill as triplets of the `n × n` matrix (row, column,
/// value; a row's entries in the toolbox's order) and the right-hand side, for the grey image
/// `gray` (`h·w`, row-major), the measured mask `known` and the depth `depth` already divided by
/// its maximum.
pub fn fill_system(
    gray: &[f64],
    known: &[bool],
    depth: &[f64],
    (h, w): (usize, usize),
    alpha: f64,
) -> (Vec<(usize, usize, f64)>, Vec<f64>) {
    let pull: Vec<f64> = known.iter().map(|&k| if k { alpha } else { 0.0 }).collect();
    anchored_system(gray, &pull, depth, (h, w))
}

/// The fill's system with a pull of its own at every pixel: `(A + diag(g)) x = g ∘ t` for the
/// pulls `g ≥ 0` and targets `t` (both `h·w`, row-major). [`fill_system`] is the case
/// `g = α·K`, `t = d`; [`crate::refine`] pulls every pixel, the measured ones harder.
pub fn anchored_system(
    gray: &[f64],
    pull: &[f64],
    target: &[f64],
    (h, w): (usize, usize),
) -> (Vec<(usize, usize, f64)>, Vec<f64>) {
    let n = h * w;
    let mut triplets = Vec::with_capacity(n * 9);
    let mut rhs = vec![0.0; n];
    for i in 0..h {
        for j in 0..w {
            let p = i * w + j;
            let (weights, n) = window_weights(gray, h, w, i, j);
            triplets.extend(weights[..n].iter().map(|&(q, wq)| (p, q, -wq)));
            triplets.push((p, p, 1.0 + pull[p]));
            rhs[p] = pull[p] * target[p];
        }
    }
    (triplets, rhs)
}

/// Fills the holes of `depth` (`1×H×W` or `H×W` metres; values ≤ 0, non-finite and
/// [`FillOptions::missing`] values are holes) guided by `rgb` (`3×H×W` in [0, 1]), returning a
/// `1×H×W` map; `what` names the input in errors. An error when the sizes differ, when nothing
/// is measured, or when α is not positive.
pub fn fill_depth_colorization(
    rgb: &Tensor<f32>,
    depth: &Tensor<f32>,
    opts: &FillOptions,
    what: &str,
) -> Result<Tensor<f32>> {
    let (h, w) = match depth.shape() {
        [h, w] | [1, h, w] => (*h, *w),
        s => {
            return Err(Error::invalid(
                "fill_depth_colorization",
                format!("{what}: the depth map must be H×W or 1×H×W, got {s:?}"),
            ))
        }
    };
    if rgb.shape().len() != 3 || rgb.shape()[1..] != [h, w] {
        return Err(Error::invalid(
            "fill_depth_colorization",
            format!(
                "{what}: the RGB image {:?} and the depth map {h}×{w} differ in size",
                rgb.shape()
            ),
        ));
    }
    if !(opts.alpha.is_finite() && opts.alpha > 0.0) {
        return Err(Error::invalid(
            "fill_depth_colorization",
            format!("alpha must be positive, got {}", opts.alpha),
        ));
    }
    let g = gray(rgb)?;
    let d = depth.data();
    let known: Vec<bool> = d
        .iter()
        .map(|&v| v.is_finite() && v > 0.0 && Some(v) != opts.missing)
        .collect();
    if !known.contains(&true) {
        return Err(Error::invalid(
            "fill_depth_colorization",
            format!("{what}: no measured (positive, finite) depth to fill from"),
        ));
    }
    let max = d
        .iter()
        .zip(&known)
        .filter(|(_, &k)| k)
        .fold(0.0f64, |m, (&v, _)| m.max(v as f64));
    let scaled: Vec<f64> = d
        .iter()
        .zip(&known)
        .map(|(&v, &k)| if k { (v as f64 / max).min(1.0) } else { 0.0 })
        .collect();
    let (triplets, rhs) = fill_system(&g, &known, &scaled, (h, w), opts.alpha);
    let x = solve_sparse(h * w, &triplets, &rhs)
        .map_err(|e| Error::invalid("fill_depth_colorization", format!("{what}: {e}")))?;
    let out: Vec<f32> = x
        .iter()
        .zip(d)
        .zip(&known)
        .map(|((&v, &m), &k)| {
            if opts.keep_measured && k {
                m
            } else {
                (v * max) as f32
            }
        })
        .collect();
    Tensor::from_vec(out, &[1, h, w])
}

/// Solves the `n × n` sparse system given as triplets (duplicates summed) by faer's sparse LU.
pub fn solve_sparse(
    n: usize,
    triplets: &[(usize, usize, f64)],
    rhs: &[f64],
) -> std::result::Result<Vec<f64>, String> {
    let entries: Vec<Triplet<usize, usize, f64>> = triplets
        .iter()
        .map(|&(row, col, val)| Triplet { row, col, val })
        .collect();
    let a = SparseColMat::<usize, f64>::try_new_from_triplets(n, n, &entries)
        .map_err(|e| format!("cannot assemble the sparse system: {e:?}"))?;
    let lu = a
        .sp_lu()
        .map_err(|e| format!("the sparse LU factorisation failed: {e:?}"))?;
    let mut b = Mat::<f64>::from_fn(n, 1, |i, _| rhs[i]);
    lu.solve_in_place(b.as_mut());
    let x: Vec<f64> = (0..n).map(|i| b[(i, 0)]).collect();
    if x.iter().any(|v| !v.is_finite()) {
        return Err("the sparse system is singular (the solution is not finite)".into());
    }
    Ok(x)
}
