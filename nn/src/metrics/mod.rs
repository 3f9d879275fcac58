//! Depth evaluation metrics on plain [`Tensor`]s (no graph), computed in f64.
//!
//! # Protocol
//! For one image, the evaluated pixels are those where the optional `mask` is non-zero **and**
//! `min_depth < g < max_depth` with `g` finite (MD2's `gt > MIN_DEPTH & gt < MAX_DEPTH`); with
//! [`EvalOptions::clip_pred`] predictions are first clamped into `[min_depth, max_depth]`
//! (monodepth2 / BTS / AdaBins). Crops are masks: [`garg_crop`], [`kitti_eigen_crop`],
//! [`nyu_eigen_crop`]; combine them with `mul`.
//!
//! # Metrics (over the n evaluated pixels, `p` prediction, `g` ground truth, metres)
//! | name | formula |
//! |---|---|
//! | `delta1`, `delta2`, `delta3` | fraction with `max(p/g, g/p) < 1.25^k` |
//! | `delta_1.05`, … | the same for any threshold of [`EvalOptions::thresholds`] (TransCG: 1.05, 1.10, 1.25; ×100 in its tables) |
//! | `abs_rel` | `mean |g − p|/g` |
//! | `sq_rel` | Eigen split / monodepth2: `mean (g − p)²/g` |
//! | `sq_rel_kitti` | KITTI devkit `sqErrorRel`: `mean (g − p)²/g²` |
//! | `rmse` | `√mean (g − p)²` |
//! | `rmse_log` | `√mean (ln g − ln p)²` |
//! | `log10` | `mean |log₁₀ g − log₁₀ p|` |
//! | `silog` | KITTI ×100: `100·√(mean d² − (mean d)²)`, `d = ln g − ln p` |
//! | `irmse` | KITTI, in 1/km: `√mean (1000/g − 1000/p)²` |
//! | `mae` | `mean |g − p|` (also the UAV paper's AE, eq. 14) |
//! | `mse` | `mean (g − p)²` (UAV paper eq. 15) |
//! | `rmsle_uav` | UAV paper eq. 16: `√mean (ln(R − g) − ln(R − p))²`, R = [`EvalOptions::uav_range`] = 256 for its 8-bit depth images (meaningless for metric depth in metres above R) |
//!
//! # Dataset averages
//! [`MetricAccumulator`] keeps both: **`image_mean`** — each metric computed per image, then
//! averaged over images (KITTI devkit, monodepth2, BTS/AdaBins, TransCG) — and
//! **`pixel_pooled`** — every pixel of the set pooled, then the metric formula applied once (the
//! UAV paper: "n is the total number of pixels in the test set"). Images with no evaluated pixel
//! are skipped and counted in [`MetricSummary::skipped`].

pub mod align;

pub use align::{align_disparity_to_depth, fit_scale_shift};

use fathom_tensor::{ensure, Error, Float, Result, Tensor};

/// Evaluation settings.
#[derive(Clone, Debug, PartialEq)]
pub struct EvalOptions {
    /// Ground truth must be strictly above this (metres).
    pub min_depth: f64,
    /// Ground truth must be strictly below this (metres).
    pub max_depth: f64,
    /// Clamp predictions into `[min_depth, max_depth]` first.
    pub clip_pred: bool,
    /// Thresholds δ of the accuracy metrics `max(p/g, g/p) < δ`.
    pub thresholds: Vec<f64>,
    /// R of the UAV paper's RMSLE `ln(R − d)`.
    pub uav_range: f64,
    /// The evaluated region of each `H × W` map (the last two dimensions; maps of fewer
    /// dimensions are not cropped).
    pub crop: Crop,
    /// Score only ground truth strictly below this (metres; `None` = no limit), predictions still
    /// clipped to `[min_depth, max_depth]`: UwDepth's depth ranges (`< 5 m`, `< 1 m`).
    pub below: Option<f64>,
}

/// An evaluation crop: the rectangle of each depth map the metrics read, as the benchmarks
/// define it (pixels outside are left out, like invalid ones).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Crop {
    /// The whole map.
    None,
    /// KITTI, Garg et al. (monodepth2's default): [`garg_crop_bounds`].
    Garg,
    /// KITTI, Eigen et al.: [`kitti_eigen_crop_bounds`].
    KittiEigen,
    /// NYU Depth v2, Eigen et al. (BTS/AdaBins `eval_mask`): rows 45..471, columns 41..601 of
    /// 480×640, scaled to other sizes.
    NyuEigen,
    /// NYU Depth v2 as GuidedDecoding's evaluation crops it: rows 20..460, columns 24..616 of
    /// 480×640, scaled to other sizes.
    GuideDepthNyu,
}

impl Crop {
    /// The configuration name: `none`, `garg`, `eigen` (KITTI's or NYU's), `guidedepth`.
    pub fn name(self) -> &'static str {
        match self {
            Crop::None => "none",
            Crop::Garg => "garg",
            Crop::KittiEigen | Crop::NyuEigen => "eigen",
            Crop::GuideDepthNyu => "guidedepth",
        }
    }

    /// Bounds `[r0, r1, c0, c1]` (half-open) of the crop of an `h × w` map; `None` for no crop.
    pub fn bounds(self, h: usize, w: usize) -> Option<[usize; 4]> {
        let scaled = |r: [f64; 4]| {
            let s = |v: f64, full: f64, n: usize| (v * n as f64 / full).round() as usize;
            [
                s(r[0], 480.0, h),
                s(r[1], 480.0, h),
                s(r[2], 640.0, w),
                s(r[3], 640.0, w),
            ]
        };
        match self {
            Crop::None => None,
            Crop::Garg => Some(garg_crop_bounds(h, w)),
            Crop::KittiEigen => Some(kitti_eigen_crop_bounds(h, w)),
            Crop::NyuEigen => Some(scaled([45.0, 471.0, 41.0, 601.0])),
            Crop::GuideDepthNyu => Some(scaled([20.0, 460.0, 24.0, 616.0])),
        }
    }
}

impl EvalOptions {
    /// KITTI Eigen split (monodepth2): 1e-3 < g < 80 m, predictions clipped; δ < 1.25^{1,2,3};
    /// Garg's crop.
    pub fn kitti() -> Self {
        EvalOptions {
            min_depth: 1e-3,
            max_depth: 80.0,
            clip_pred: true,
            thresholds: vec![1.25, 1.25 * 1.25, 1.25 * 1.25 * 1.25],
            uav_range: 256.0,
            crop: Crop::Garg,
            below: None,
        }
    }
    /// NYU (BTS/AdaBins): 1e-3 < g < 10 m, predictions clipped; Eigen's crop.
    pub fn nyu() -> Self {
        EvalOptions {
            max_depth: 10.0,
            crop: Crop::NyuEigen,
            ..Self::kitti()
        }
    }
    /// These options scoring only ground truth below `depth` metres (see [`EvalOptions::below`]).
    pub fn below(mut self, depth: f64) -> Self {
        self.below = Some(depth);
        self
    }
    /// These options with `crop`.
    pub fn with_crop(mut self, crop: Crop) -> Self {
        self.crop = crop;
        self
    }
    /// TransCG: δ ∈ {1.05, 1.10, 1.25} plus the usual three, depths in (0, 10) m, no clipping.
    /// (TransCG divides by `g + ε`; on valid pixels this equals `abs_rel` to ~1e-8.)
    pub fn transcg() -> Self {
        EvalOptions {
            min_depth: 0.0,
            max_depth: 10.0,
            clip_pred: false,
            thresholds: vec![1.05, 1.10, 1.25, 1.25 * 1.25, 1.25 * 1.25 * 1.25],
            uav_range: 256.0,
            crop: Crop::None,
            below: None,
        }
    }
    /// With extra thresholds `extra` appended (e.g. `&[1.05, 1.10]`).
    pub fn with_thresholds(mut self, extra: &[f64]) -> Self {
        self.thresholds.extend_from_slice(extra);
        self
    }
}

impl Default for EvalOptions {
    fn default() -> Self {
        Self::kitti()
    }
}

/// Name of the accuracy metric of threshold `t`: `delta1..3` for 1.25^k, else `delta_{t:.2}`.
pub fn delta_name(t: f64) -> String {
    for k in 1..=3 {
        if (t - 1.25f64.powi(k)).abs() < 1e-9 {
            return format!("delta{k}");
        }
    }
    format!("delta_{t:.2}")
}

/// Sums of per-pixel terms; every metric is a function of them, so images can be pooled.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Sums {
    /// Evaluated pixels.
    pub n: usize,
    /// Pixels under each threshold.
    pub under: Vec<usize>,
    abs_rel: f64,
    sq_rel: f64,
    sq_rel_kitti: f64,
    se: f64,
    sle: f64,
    log10: f64,
    d: f64,
    ise: f64,
    ae: f64,
    uav: f64,
}

impl Sums {
    fn new(k: usize) -> Self {
        Sums {
            under: vec![0; k],
            ..Default::default()
        }
    }
    fn push(&mut self, p: f64, g: f64, o: &EvalOptions) {
        let r = (p / g).max(g / p);
        for (u, &t) in self.under.iter_mut().zip(&o.thresholds) {
            if r < t {
                *u += 1;
            }
        }
        let e = g - p;
        let d = g.ln() - p.ln();
        self.n += 1;
        self.abs_rel += e.abs() / g;
        self.sq_rel += e * e / g;
        self.sq_rel_kitti += e * e / (g * g);
        self.se += e * e;
        self.sle += d * d;
        self.log10 += (g.log10() - p.log10()).abs();
        self.d += d;
        let ie = 1000.0 / g - 1000.0 / p;
        self.ise += ie * ie;
        self.ae += e.abs();
        let u = (o.uav_range - g).ln() - (o.uav_range - p).ln();
        self.uav += u * u;
    }
    fn merge(&mut self, o: &Sums) {
        self.n += o.n;
        for (a, b) in self.under.iter_mut().zip(&o.under) {
            *a += b;
        }
        self.abs_rel += o.abs_rel;
        self.sq_rel += o.sq_rel;
        self.sq_rel_kitti += o.sq_rel_kitti;
        self.se += o.se;
        self.sle += o.sle;
        self.log10 += o.log10;
        self.d += o.d;
        self.ise += o.ise;
        self.ae += o.ae;
        self.uav += o.uav;
    }
    /// The metrics of these sums (NaN-free only when `n > 0`).
    pub fn metrics(&self, o: &EvalOptions) -> DepthMetrics {
        let n = self.n as f64;
        let md = self.d / n;
        DepthMetrics {
            deltas: o
                .thresholds
                .iter()
                .zip(&self.under)
                .map(|(&t, &u)| (t, u as f64 / n))
                .collect(),
            abs_rel: self.abs_rel / n,
            sq_rel: self.sq_rel / n,
            sq_rel_kitti: self.sq_rel_kitti / n,
            rmse: (self.se / n).sqrt(),
            rmse_log: (self.sle / n).sqrt(),
            log10: self.log10 / n,
            silog: 100.0 * (self.sle / n - md * md).max(0.0).sqrt(),
            irmse: (self.ise / n).sqrt(),
            mae: self.ae / n,
            mse: self.se / n,
            rmsle_uav: (self.uav / n).sqrt(),
            pixels: self.n,
        }
    }
}

/// The metrics of one image or of a data set (see the module table for the formulas).
#[derive(Clone, Debug, PartialEq)]
pub struct DepthMetrics {
    /// `(threshold, fraction of pixels with max(p/g, g/p) < threshold)`.
    pub deltas: Vec<(f64, f64)>,
    /// `mean |g − p|/g`.
    pub abs_rel: f64,
    /// Eigen-split `mean (g − p)²/g`.
    pub sq_rel: f64,
    /// KITTI `mean (g − p)²/g²`.
    pub sq_rel_kitti: f64,
    /// `√mean (g − p)²`.
    pub rmse: f64,
    /// `√mean (ln g − ln p)²`.
    pub rmse_log: f64,
    /// `mean |log₁₀ g − log₁₀ p|`.
    pub log10: f64,
    /// `100·√(mean d² − (mean d)²)`.
    pub silog: f64,
    /// `√mean (1000/g − 1000/p)²` (1/km).
    pub irmse: f64,
    /// `mean |g − p|` (UAV AE).
    pub mae: f64,
    /// `mean (g − p)²` (UAV MSE).
    pub mse: f64,
    /// `√mean (ln(R − g) − ln(R − p))²` (UAV RMSLE).
    pub rmsle_uav: f64,
    /// Pixels evaluated (for a data-set mean: the total).
    pub pixels: usize,
}

impl DepthMetrics {
    /// The accuracy at threshold `t`, if evaluated.
    pub fn delta(&self, t: f64) -> Option<f64> {
        self.deltas
            .iter()
            .find(|(u, _)| (u - t).abs() < 1e-12)
            .map(|x| x.1)
    }

    /// Every metric by name, in a fixed order: the deltas, then `abs_rel`, `sq_rel`,
    /// `sq_rel_kitti`, `rmse`, `rmse_log`, `log10`, `silog`, `irmse`, `mae`, `mse`, `rmsle_uav`.
    pub fn named(&self) -> Vec<(String, f64)> {
        let mut v: Vec<(String, f64)> = self
            .deltas
            .iter()
            .map(|&(t, f)| (delta_name(t), f))
            .collect();
        for (k, x) in [
            ("abs_rel", self.abs_rel),
            ("sq_rel", self.sq_rel),
            ("sq_rel_kitti", self.sq_rel_kitti),
            ("rmse", self.rmse),
            ("rmse_log", self.rmse_log),
            ("log10", self.log10),
            ("silog", self.silog),
            ("irmse", self.irmse),
            ("mae", self.mae),
            ("mse", self.mse),
            ("rmsle_uav", self.rmsle_uav),
        ] {
            v.push((k.to_string(), x));
        }
        v
    }

    /// One metric by its [`DepthMetrics::named`] name.
    pub fn get(&self, name: &str) -> Option<f64> {
        self.named()
            .into_iter()
            .find(|(k, _)| k == name)
            .map(|x| x.1)
    }
}

fn sums_of<T: Float>(
    pred: &Tensor<T>,
    gt: &Tensor<T>,
    mask: Option<&Tensor<T>>,
    o: &EvalOptions,
) -> Result<Sums> {
    if pred.shape() != gt.shape() {
        return Err(Error::mismatch(
            "depth metrics",
            pred.shape(),
            gt.shape(),
            "prediction and ground truth must have the same shape",
        ));
    }
    let m = match mask {
        Some(m) => Some(m.broadcast_to(gt.shape()).map_err(|_| {
            Error::mismatch(
                "depth metrics",
                m.shape(),
                gt.shape(),
                "mask must broadcast to the ground truth",
            )
        })?),
        None => None,
    };
    // The crop applies to the last two dimensions; a map of fewer is not cropped.
    let nd = gt.ndim();
    let (h, w) = if nd >= 2 {
        (gt.shape()[nd - 2], gt.shape()[nd - 1])
    } else {
        (1, gt.numel().max(1))
    };
    let bounds = if nd >= 2 { o.crop.bounds(h, w) } else { None };
    let inside = |i: usize| match bounds {
        None => true,
        Some([r0, r1, c0, c1]) => {
            let (r, c) = ((i / w) % h, i % w);
            r >= r0 && r < r1 && c >= c0 && c < c1
        }
    };
    let mut s = Sums::new(o.thresholds.len());
    for (i, (&p, &g)) in pred.data().iter().zip(gt.data()).enumerate() {
        let (p, g) = (p.to_f64(), g.to_f64());
        if !inside(i)
            || m.as_ref().is_some_and(|m| m.data()[i] == T::ZERO)
            || !(g.is_finite() && g > o.min_depth && g < o.max_depth)
            || o.below.is_some_and(|b| g >= b)
        {
            continue;
        }
        let p = if o.clip_pred {
            p.clamp(o.min_depth, o.max_depth)
        } else {
            p
        };
        s.push(p, g, o);
    }
    Ok(s)
}

/// The metrics of one image (any shape; `mask` broadcasts to it), `None` when no pixel is
/// evaluated.
pub fn compute<T: Float>(
    pred: &Tensor<T>,
    gt: &Tensor<T>,
    mask: Option<&Tensor<T>>,
    o: &EvalOptions,
) -> Result<Option<DepthMetrics>> {
    let s = sums_of(pred, gt, mask, o)?;
    Ok((s.n > 0).then(|| s.metrics(o)))
}

/// Data-set averages of [`MetricAccumulator`].
#[derive(Clone, Debug, PartialEq)]
pub struct MetricSummary {
    /// Images with at least one evaluated pixel.
    pub images: usize,
    /// Images without any evaluated pixel (left out of both averages).
    pub skipped: usize,
    /// Per-image metrics averaged over images (KITTI, monodepth2, BTS, TransCG). `None` without
    /// images.
    pub image_mean: Option<DepthMetrics>,
    /// The median over images of each per-image metric (UwDepth reports it beside the mean; an
    /// even count takes the mean of the middle two, as `numpy.median`). `None` without images.
    pub image_median: Option<DepthMetrics>,
    /// Metrics of all evaluated pixels pooled (the UAV paper's AE/MSE/RMSLE protocol).
    pub pixel_pooled: Option<DepthMetrics>,
}

/// Accumulates per-image metrics over a data set: [`add`](Self::add) each image, then
/// [`summary`](Self::summary).
#[derive(Clone, Debug)]
pub struct MetricAccumulator {
    opts: EvalOptions,
    per_image: Vec<DepthMetrics>,
    pooled: Sums,
    skipped: usize,
}

impl MetricAccumulator {
    /// An empty accumulator.
    pub fn new(opts: EvalOptions) -> Self {
        let k = opts.thresholds.len();
        MetricAccumulator {
            opts,
            per_image: vec![],
            pooled: Sums::new(k),
            skipped: 0,
        }
    }

    /// Adds one image; returns its metrics (`None`, and counted as skipped, without any
    /// evaluated pixel).
    pub fn add<T: Float>(
        &mut self,
        pred: &Tensor<T>,
        gt: &Tensor<T>,
        mask: Option<&Tensor<T>>,
    ) -> Result<Option<DepthMetrics>> {
        let s = sums_of(pred, gt, mask, &self.opts)?;
        if s.n == 0 {
            self.skipped += 1;
            return Ok(None);
        }
        let m = s.metrics(&self.opts);
        self.pooled.merge(&s);
        self.per_image.push(m.clone());
        Ok(Some(m))
    }

    /// Adds each entry along dimension 0 as its own image (`mask` per image, broadcast to one
    /// image's shape, or per batch with the same leading size).
    pub fn add_batch<T: Float>(
        &mut self,
        pred: &Tensor<T>,
        gt: &Tensor<T>,
        mask: Option<&Tensor<T>>,
    ) -> Result<Vec<Option<DepthMetrics>>> {
        ensure!(
            pred.ndim() >= 1,
            "MetricAccumulator::add_batch",
            "needs a leading batch dimension, got {:?}",
            pred.shape()
        );
        let n = pred.shape()[0];
        let mut out = vec![];
        for i in 0..n {
            let p = pred.narrow(0, i, 1)?;
            let g = gt.narrow(0, i, 1)?;
            let m = match mask {
                Some(m) if m.ndim() == pred.ndim() && m.shape()[0] == n && n > 1 => {
                    Some(m.narrow(0, i, 1)?)
                }
                Some(m) => Some(m.clone()),
                None => None,
            };
            out.push(self.add(&p, &g, m.as_ref())?);
        }
        Ok(out)
    }

    /// The per-image metrics added so far (skipped images excluded).
    pub fn per_image(&self) -> &[DepthMetrics] {
        &self.per_image
    }

    /// Both data-set averages.
    pub fn summary(&self) -> MetricSummary {
        let k = self.per_image.len();
        let mean = |v: &mut Vec<f64>| v.iter().sum::<f64>() / v.len() as f64;
        let median = |v: &mut Vec<f64>| {
            v.sort_by(f64::total_cmp);
            let n = v.len();
            if n % 2 == 1 {
                v[n / 2]
            } else {
                0.5 * (v[n / 2 - 1] + v[n / 2])
            }
        };
        let image_mean = (k > 0).then(|| self.over_images(&mean));
        let image_median = (k > 0).then(|| self.over_images(&median));
        MetricSummary {
            images: k,
            skipped: self.skipped,
            image_mean,
            image_median,
            pixel_pooled: (self.pooled.n > 0).then(|| self.pooled.metrics(&self.opts)),
        }
    }

    /// Each metric reduced over the per-image values by `reduce` (mean or median); `pixels` is
    /// the total of evaluated pixels. Needs at least one image.
    fn over_images(&self, reduce: &dyn Fn(&mut Vec<f64>) -> f64) -> DepthMetrics {
        let r = |f: &dyn Fn(&DepthMetrics) -> f64| -> f64 {
            reduce(&mut self.per_image.iter().map(f).collect())
        };
        DepthMetrics {
            deltas: (0..self.opts.thresholds.len())
                .map(|j| (self.opts.thresholds[j], r(&|m| m.deltas[j].1)))
                .collect(),
            abs_rel: r(&|m| m.abs_rel),
            sq_rel: r(&|m| m.sq_rel),
            sq_rel_kitti: r(&|m| m.sq_rel_kitti),
            rmse: r(&|m| m.rmse),
            rmse_log: r(&|m| m.rmse_log),
            log10: r(&|m| m.log10),
            silog: r(&|m| m.silog),
            irmse: r(&|m| m.irmse),
            mae: r(&|m| m.mae),
            mse: r(&|m| m.mse),
            rmsle_uav: r(&|m| m.rmsle_uav),
            pixels: self.pooled.n,
        }
    }
}

/// `1` where `min < g < max` and finite, else `0` (same shape as `gt`).
pub fn depth_range_mask<T: Float>(gt: &Tensor<T>, min: f64, max: f64) -> Tensor<T> {
    gt.map(|g| {
        let g = g.to_f64();
        if g.is_finite() && g > min && g < max {
            T::ONE
        } else {
            T::ZERO
        }
    })
}

/// An H×W mask that is 1 on rows `r0..r1`, columns `c0..c1`.
pub fn rect_mask<T: Float>(
    h: usize,
    w: usize,
    rows: (usize, usize),
    cols: (usize, usize),
) -> Tensor<T> {
    let mut v = vec![T::ZERO; h * w];
    for r in rows.0..rows.1.min(h) {
        for c in cols.0..cols.1.min(w) {
            v[r * w + c] = T::ONE;
        }
    }
    Tensor::from_vec(v, &[h, w]).expect("h·w elements")
}

/// `[r0, r1, c0, c1]` of fractional crop bounds, truncated as numpy's `astype(np.int32)`.
fn frac_crop(h: usize, w: usize, f: [f64; 4]) -> [usize; 4] {
    [
        (f[0] * h as f64) as usize,
        (f[1] * h as f64) as usize,
        (f[2] * w as f64) as usize,
        (f[3] * w as f64) as usize,
    ]
}

/// Bounds `[r0, r1, c0, c1]` of the KITTI Garg crop (monodepth2): rows
/// `[⌊0.40810811·H⌋, ⌊0.99189189·H⌋)`, cols `[⌊0.03594771·W⌋, ⌊0.96405229·W⌋)`.
pub fn garg_crop_bounds(h: usize, w: usize) -> [usize; 4] {
    frac_crop(h, w, [0.40810811, 0.99189189, 0.03594771, 0.96405229])
}

/// The KITTI Garg crop as an H×W mask.
pub fn garg_crop<T: Float>(h: usize, w: usize) -> Tensor<T> {
    let b = garg_crop_bounds(h, w);
    rect_mask(h, w, (b[0], b[1]), (b[2], b[3]))
}

/// Bounds of the KITTI Eigen crop: rows `[⌊0.3324324·H⌋, ⌊0.91351351·H⌋)`, cols
/// `[⌊0.0359477·W⌋, ⌊0.96405229·W⌋)`.
pub fn kitti_eigen_crop_bounds(h: usize, w: usize) -> [usize; 4] {
    frac_crop(h, w, [0.3324324, 0.91351351, 0.0359477, 0.96405229])
}

/// The KITTI Eigen crop as an H×W mask.
pub fn kitti_eigen_crop<T: Float>(h: usize, w: usize) -> Tensor<T> {
    let b = kitti_eigen_crop_bounds(h, w);
    rect_mask(h, w, (b[0], b[1]), (b[2], b[3]))
}

/// The NYU Eigen crop: rows 45..471, cols 41..601 of 480×640 (BTS/AdaBins `eval_mask`); other
/// sizes scale the bounds proportionally (rounded), as [`Crop::NyuEigen`].
pub fn nyu_eigen_crop<T: Float>(h: usize, w: usize) -> Tensor<T> {
    let [r0, r1, c0, c1] = Crop::NyuEigen.bounds(h, w).expect("a crop");
    rect_mask(h, w, (r0, r1), (c0, c1))
}
