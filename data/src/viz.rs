//! Depth visualisation: the `turbo` and `magma` colour maps, colourised depth, side-by-side
//! prediction panels and image grids.
//!
//! Both colour maps are polynomial fits written from their published definitions: `turbo` is
//! Google's degree-5 approximation (Mikhailov, 2019); `magma` is a degree-6 least-squares fit to
//! matplotlib's magma table (van der Walt and Smith). Colours are in `[0, 1]`.

use std::path::Path;

use fathom_tensor::{Error, Result, Tensor};

/// A colour map from `[0, 1]` to RGB.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ColorMap {
    /// Google's turbo (rainbow-like, dark blue → red).
    Turbo,
    /// Matplotlib's magma (perceptually uniform, black → purple → cream).
    Magma,
}

impl ColorMap {
    /// The colour of `t` (clamped to `[0, 1]`; NaN maps to 0).
    pub fn color(self, t: f32) -> [f32; 3] {
        let t = if t.is_nan() { 0.0 } else { t.clamp(0.0, 1.0) };
        match self {
            ColorMap::Turbo => turbo(t),
            ColorMap::Magma => magma(t),
        }
    }
}

/// Google's polynomial approximation of turbo.
pub fn turbo(t: f32) -> [f32; 3] {
    let x = t.clamp(0.0, 1.0) as f64;
    let v4 = [1.0, x, x * x, x * x * x];
    let v2 = [v4[2] * v4[2], v4[3] * v4[2]];
    let r4 = [0.13572138, 4.61539260, -42.66032258, 132.13108234];
    let g4 = [0.09140261, 2.19418839, 4.84296658, -14.18503333];
    let b4 = [0.10667330, 12.64194608, -60.58204836, 110.36276771];
    let r2 = [-152.94239396, 59.28637943];
    let g2 = [4.27729857, 2.82956604];
    let b2 = [-89.90310912, 27.34824973];
    let dot = |a: &[f64; 4], b: &[f64; 2]| {
        a.iter().zip(v4).map(|(c, v)| c * v).sum::<f64>() + b[0] * v2[0] + b[1] * v2[1]
    };
    [
        dot(&r4, &r2).clamp(0.0, 1.0) as f32,
        dot(&g4, &g2).clamp(0.0, 1.0) as f32,
        dot(&b4, &b2).clamp(0.0, 1.0) as f32,
    ]
}

/// A degree-6 polynomial fit of matplotlib's magma.
pub fn magma(t: f32) -> [f32; 3] {
    let x = t.clamp(0.0, 1.0) as f64;
    const C: [[f64; 3]; 7] = [
        [
            -0.002136485053939582,
            -0.000749655052795221,
            -0.005386127855323933,
        ],
        [0.2516605407371642, 0.6775232436837668, 2.494026599312351],
        [8.353717279216625, -3.577719514958484, 0.3144679030132573],
        [-27.66873308576866, 14.26473078096533, -13.64921318813922],
        [52.17613981234068, -27.94360607168351, 12.94416944238394],
        [-50.76852536473588, 29.04658282127291, 4.23415299384598],
        [18.65570506591883, -11.48977351997711, -5.601961508734096],
    ];
    let mut out = [0.0f32; 3];
    for (ch, o) in out.iter_mut().enumerate() {
        // Horner's rule from the highest coefficient.
        let mut v = 0.0;
        for c in C.iter().rev() {
            v = v * x + c[ch];
        }
        *o = v.clamp(0.0, 1.0) as f32;
    }
    out
}

/// Height and width of a `1×H×W` (or `H×W`) map.
fn map_hw(op: &'static str, what: &str, t: &Tensor<f32>) -> Result<(usize, usize)> {
    match *t.shape() {
        [1, h, w] | [h, w] => Ok((h, w)),
        ref s => Err(Error::invalid(
            op,
            format!("{what} has shape {s:?}, expected [1, H, W]"),
        )),
    }
}

/// Colourises a depth map (`1×H×W`, metres) into a `3×H×W` image. Pixels are valid where
/// `depth > 0`, finite and (if given) `mask > 0.5`; invalid pixels are black. `range` is the
/// depth mapped to the ends of the colour map (default: the valid min and max). Near is drawn
/// with the bright end of the map (`t = 1 − (d − lo)/(hi − lo)`).
pub fn colorize_depth(
    depth: &Tensor<f32>,
    mask: Option<&Tensor<f32>>,
    range: Option<(f32, f32)>,
    map: ColorMap,
) -> Result<Tensor<f32>> {
    const OP: &str = "colorize_depth";
    let (h, w) = map_hw(OP, "depth", depth)?;
    let valid = valid_pixels(OP, depth, mask)?;
    let d = depth.data();
    let (lo, hi) = range.unwrap_or_else(|| valid_range(d, &valid));
    let n = h * w;
    let mut out = vec![0.0f32; 3 * n];
    for i in 0..n {
        if valid[i] {
            let t = 1.0 - (d[i] - lo) / (hi - lo).max(1e-12);
            let c = map.color(t);
            out[i] = c[0];
            out[n + i] = c[1];
            out[2 * n + i] = c[2];
        }
    }
    Tensor::from_vec(out, &[3, h, w])
}

/// Validity per pixel: finite, positive depth where the optional mask is set.
fn valid_pixels(
    op: &'static str,
    depth: &Tensor<f32>,
    mask: Option<&Tensor<f32>>,
) -> Result<Vec<bool>> {
    let d = depth.data();
    if let Some(m) = mask {
        if m.data().len() != d.len() {
            return Err(Error::invalid(
                op,
                format!(
                    "mask shape {:?} differs from depth shape {:?}",
                    m.shape(),
                    depth.shape()
                ),
            ));
        }
    }
    Ok(d.iter()
        .enumerate()
        .map(|(i, &v)| v.is_finite() && v > 0.0 && mask.is_none_or(|m| m.data()[i] > 0.5))
        .collect())
}

/// Min and max over the valid values (`(0, 1)` when none).
fn valid_range(d: &[f32], valid: &[bool]) -> (f32, f32) {
    let mut lo = f32::INFINITY;
    let mut hi = f32::NEG_INFINITY;
    for (v, ok) in d.iter().zip(valid) {
        if *ok {
            lo = lo.min(*v);
            hi = hi.max(*v);
        }
    }
    if lo.is_finite() {
        (lo, hi)
    } else {
        (0.0, 1.0)
    }
}

/// A side-by-side panel `3×H×4W`: RGB | predicted depth | ground-truth depth | absolute error.
/// Prediction and ground truth share the ground truth's valid range (turbo); the error
/// `|pred − gt|` on valid ground-truth pixels is drawn with magma from 0 to its maximum.
/// `mask` (optional) restricts the valid ground truth.
pub fn depth_panel(
    rgb: &Tensor<f32>,
    pred: &Tensor<f32>,
    gt: &Tensor<f32>,
    mask: Option<&Tensor<f32>>,
) -> Result<Tensor<f32>> {
    const OP: &str = "depth_panel";
    let (h, w) = map_hw(OP, "gt", gt)?;
    if rgb.shape() != [3, h, w] {
        return Err(Error::invalid(
            OP,
            format!("rgb has shape {:?}, expected [3, {h}, {w}]", rgb.shape()),
        ));
    }
    if map_hw(OP, "pred", pred)? != (h, w) {
        return Err(Error::invalid(
            OP,
            format!("pred has shape {:?}, gt is {:?}", pred.shape(), gt.shape()),
        ));
    }
    let valid = valid_pixels(OP, gt, mask)?;
    let range = valid_range(gt.data(), &valid);
    let pred_img = colorize_depth(pred, None, Some(range), ColorMap::Turbo)?;
    let gt_img = colorize_depth(gt, mask, Some(range), ColorMap::Turbo)?;
    let err: Vec<f32> = pred
        .data()
        .iter()
        .zip(gt.data())
        .zip(&valid)
        .map(|((p, g), ok)| if *ok { (p - g).abs() } else { 0.0 })
        .collect();
    let emax = err.iter().cloned().fold(0.0f32, f32::max).max(1e-6);
    let n = h * w;
    let mut err_img = vec![0.0f32; 3 * n];
    for i in 0..n {
        if valid[i] {
            let c = magma(err[i] / emax);
            err_img[i] = c[0];
            err_img[n + i] = c[1];
            err_img[2 * n + i] = c[2];
        }
    }
    let err_img = Tensor::from_vec(err_img, &[3, h, w])?;
    tile_grid(&[rgb.clone(), pred_img, gt_img, err_img], 4, 0, 0.0)
}

/// Writes [`depth_panel`] as an 8-bit RGB PNG.
pub fn save_panel(
    path: impl AsRef<Path>,
    rgb: &Tensor<f32>,
    pred: &Tensor<f32>,
    gt: &Tensor<f32>,
    mask: Option<&Tensor<f32>>,
) -> Result<()> {
    let panel = depth_panel(rgb, pred, gt, mask)?;
    crate::io::write_rgb_png(path, &panel)
}

/// Arranges equally sized `3×H×W` tiles in a grid of `cols` columns (row-major) with `pad`
/// pixels of grey level `background` between and around the tiles. Missing tiles of the last
/// row are left as background.
pub fn tile_grid(
    tiles: &[Tensor<f32>],
    cols: usize,
    pad: usize,
    background: f32,
) -> Result<Tensor<f32>> {
    const OP: &str = "tile_grid";
    let first = tiles
        .first()
        .ok_or_else(|| Error::invalid(OP, "no tiles"))?;
    let (h, w) = match *first.shape() {
        [3, h, w] => (h, w),
        ref s => {
            return Err(Error::invalid(
                OP,
                format!("tile 0 has shape {s:?}, expected [3, H, W]"),
            ))
        }
    };
    for (i, t) in tiles.iter().enumerate() {
        if t.shape() != [3, h, w] {
            return Err(Error::invalid(
                OP,
                format!(
                    "tile {i} has shape {:?}, tile 0 is [3, {h}, {w}]",
                    t.shape()
                ),
            ));
        }
    }
    let cols = cols.clamp(1, tiles.len());
    let rows = tiles.len().div_ceil(cols);
    let gh = rows * h + (rows + 1) * pad;
    let gw = cols * w + (cols + 1) * pad;
    let mut out = vec![background; 3 * gh * gw];
    for (i, t) in tiles.iter().enumerate() {
        let (ty, tx) = (i / cols, i % cols);
        let (y0, x0) = (pad + ty * (h + pad), pad + tx * (w + pad));
        let d = t.data();
        for c in 0..3 {
            for y in 0..h {
                let src = &d[(c * h + y) * w..(c * h + y + 1) * w];
                let dst = (c * gh + y0 + y) * gw + x0;
                out[dst..dst + w].copy_from_slice(src);
            }
        }
    }
    Tensor::from_vec(out, &[3, gh, gw])
}
