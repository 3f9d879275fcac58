//! TransCG's preparation of a depth-completion sample (`utils/data_preparation.py` of
//! `Galaxies99/TransCG`; facts in docs/models/dfnet.md), applied to a whole [`Batch`] after
//! loading and augmentation: the raw depth range-clipped, clipped at μ ± c·σ of its own valid
//! pixels, nearest-inpainted and min–max normalised into the network's input; the ground truth
//! clipped by the same rules; the masks the loss and the metrics use.
//!
//! Per image, in TransCG's order:
//! 1. raw depth `r` outside `[depth_min, depth_max]` (or not finite) → 0;
//! 2. μ, σ of the remaining `r > 0` (population σ; μ = 0, σ = 1 when none remain);
//! 3. `r` outside `[μ − c·σ, μ + c·σ]` → 0, then every 0 filled from the nearest non-zero pixel
//!    ([`nearest_fill`]);
//! 4. ground truth `g` (0 where the batch's mask is 0) through steps 1 and 3 with the raw depth's
//!    μ, σ, not inpainted; `valid = g ≥ 0.01` (TransCG's `zero_mask`) and `valid_eroded` its
//!    [`erode_cross`] (`zero_mask_dilated`); then `g` nearest-inpainted into `target`;
//! 5. `loss_mask = object ∧ valid` and `loss_mask_eroded = object ∧ valid_eroded` in cluttered
//!    scenes, `valid` and `valid_eroded` in isolated ones (the sample's [`SceneMeta`]; a sample
//!    without it counts as cluttered);
//! 6. the input `(r − m)/(M − m)` with `m = min r − σ_r/2 − 10⁻⁶`, `M = max r + σ_r/2 + 10⁻⁶`
//!    over the inpainted `r` (σ_r its population σ); the network's output `o` is read back as
//!    `o·(M − m) + m` metres ([`Prepared::denormalise`]).
//!
//! TransCG's c is `1 + ⌊perspective/20⌋/12` for its D435 views (1 to 1.92) and 1 for the L515's,
//! which the TransCG loader puts in each sample's [`SceneMeta`]; [`TranscgPrep::raw_sigma`] is c
//! for samples without it.
//! TransCG keeps its intrinsics unflipped when it flips an image; the batch's intrinsics here
//! follow the flip.

use fathom_tensor::{ensure, Error, Result, Tensor};

use crate::inpaint::{erode_cross, nearest_fill};
use crate::{Batch, SceneMeta};

/// Smallest valid ground-truth depth after the clipping, metres (TransCG's `zero_mask`).
pub const ZERO_MASK_DEPTH: f32 = 0.01;

/// Settings of [`TranscgPrep::prepare`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TranscgPrep {
    /// Depths below this are missing, metres (TransCG's `depth_min`, 0.3).
    pub depth_min: f32,
    /// Depths above this are missing, metres (TransCG's `depth_max`, 1.0).
    pub depth_max: f32,
    /// c of the μ ± c·σ clipping of the raw depth (and of the ground truth), for samples whose
    /// [`SceneMeta`] does not give it.
    pub raw_sigma: f64,
}

impl Default for TranscgPrep {
    /// TransCG's range 0.3–1.0 m; c = 1.5 where the sample does not give it **[ours: the middle
    /// of TransCG's D435 values 1–1.92]**.
    fn default() -> Self {
        TranscgPrep {
            depth_min: 0.3,
            depth_max: 1.0,
            raw_sigma: 1.5,
        }
    }
}

/// A batch prepared by [`TranscgPrep::prepare`]; every map `N×1×H×W`, masks 0/1.
#[derive(Clone, Debug)]
pub struct Prepared {
    /// The normalised raw depth the network reads.
    pub input_depth: Tensor<f32>,
    /// Each image's `(m, M)` of the normalisation.
    pub range: Vec<(f32, f32)>,
    /// The clipped ground truth, nearest-inpainted, metres (inpainted values are never scored;
    /// they smooth the normals near holes, as in TransCG).
    pub target: Tensor<f32>,
    /// Ground truth kept by the clipping (`zero_mask`): where the metrics are computed.
    pub valid: Tensor<f32>,
    /// `valid` shrunk by the 3×3 cross (`zero_mask_dilated`).
    pub valid_eroded: Tensor<f32>,
    /// `valid` on the transparent objects (all of `valid` in an isolated scene): the loss region
    /// of the depth term (`None` when the batch has no `object_mask`, as an input to complete
    /// has not).
    pub loss_mask: Option<Tensor<f32>>,
    /// `valid_eroded` likewise: the loss region of the normal term.
    pub loss_mask_eroded: Option<Tensor<f32>>,
    /// The images (batch positions) whose raw depth had no pixel left after steps 1–3: their
    /// input is the constant 0.5 and their range ±10⁻⁶ m, so the network's answer there is about
    /// 0 m (what TransCG's code gives too).
    pub empty_inputs: Vec<usize>,
}

impl Prepared {
    /// The network's normalised output `N×1×H×W` read back in metres, `o·(M − m) + m` per image.
    pub fn denormalise(&self, out: &Tensor<f32>) -> Result<Tensor<f32>> {
        let (scale, shift) = self.affine()?;
        out.mul(&scale)?.add(&shift)
    }

    /// Each image's `(M − m)` and `m` as `N×1×1×1` tensors, for de-normalising inside a graph.
    pub fn affine(&self) -> Result<(Tensor<f32>, Tensor<f32>)> {
        let n = self.range.len();
        let scale = self.range.iter().map(|&(lo, hi)| hi - lo).collect();
        let shift = self.range.iter().map(|&(lo, _)| lo).collect();
        Ok((
            Tensor::from_vec(scale, &[n, 1, 1, 1])?,
            Tensor::from_vec(shift, &[n, 1, 1, 1])?,
        ))
    }
}

impl TranscgPrep {
    /// True when `d` is a usable depth: finite and inside `[depth_min, depth_max]` (step 1).
    pub fn in_range(&self, d: f32) -> bool {
        d.is_finite() && d >= self.depth_min && d <= self.depth_max
    }

    /// `t` with every depth outside the range (or not finite) set to 0, a hole.
    pub fn range_clip(&self, t: &Tensor<f32>) -> Tensor<f32> {
        t.map(|d| if self.in_range(d) { d } else { 0.0 })
    }

    /// Prepares `batch`, which needs `raw_depth` (the TransCG layout and the synthetic
    /// transparent scenes have it, with the `object_mask` the loss masks need); the error names
    /// what is missing or mis-sized.
    pub fn prepare(&self, batch: &Batch) -> Result<Prepared> {
        const OP: &str = "TranscgPrep::prepare";
        ensure!(
            self.depth_min < self.depth_max && self.raw_sigma > 0.0,
            OP,
            "needs depth_min < depth_max and raw_sigma > 0, got {} {} {}",
            self.depth_min,
            self.depth_max,
            self.raw_sigma
        );
        let raw = batch.raw_depth.as_ref().ok_or_else(|| {
            Error::invalid(
                OP,
                "the batch has no raw_depth (the sensor's depth with holes)",
            )
        })?;
        let objects = batch.object_mask.as_ref();
        let shape = batch.depth.shape().to_vec();
        let maps = [
            ("raw_depth", Some(raw)),
            ("object_mask", objects),
            ("mask", Some(&batch.mask)),
        ];
        for (name, t) in maps {
            if let Some(t) = t.filter(|t| t.shape() != shape.as_slice()) {
                return Err(Error::mismatch(OP, t.shape(), &shape, name));
            }
        }
        ensure!(
            shape.len() == 4 && shape[1] == 1,
            OP,
            "depth must be N×1×H×W, got {shape:?}"
        );
        let (h, w) = (shape[2], shape[3]);
        let plane = h * w;
        let count = shape[0] * plane;
        let mut input = vec![0.0f32; count];
        let mut target = vec![0.0f32; count];
        let mut masks = [
            vec![0.0f32; count],
            vec![0.0f32; count],
            vec![0.0f32; count],
            vec![0.0f32; count],
        ];
        let mut range = Vec::with_capacity(shape[0]);
        let mut empty_inputs = vec![];
        for i in 0..shape[0] {
            let span = i * plane..(i + 1) * plane;
            let mut r: Vec<f32> = raw.data()[span.clone()]
                .iter()
                .map(|&d| if self.in_range(d) { d } else { 0.0 })
                .collect();
            let (mu, sigma) =
                mean_std(r.iter().copied().filter(|&d| d > 0.0)).unwrap_or((0.0, 1.0));
            let meta: Option<SceneMeta> = batch.scene.get(i).copied().flatten();
            let c = meta.map_or(self.raw_sigma, |m| m.raw_sigma);
            let isolated = meta.is_some_and(|m| m.isolated);
            let (lo, hi) = (mu - c * sigma, mu + c * sigma);
            let keep = |d: f32| d > 0.0 && (d as f64) >= lo && (d as f64) <= hi;
            for d in r.iter_mut() {
                if !keep(*d) {
                    *d = 0.0;
                }
            }
            let present: Vec<bool> = r.iter().map(|&d| d > 0.0).collect();
            if !present.iter().any(|&p| p) {
                empty_inputs.push(i);
            }
            nearest_fill(&mut r, &present, h, w);
            let mut g: Vec<f32> = batch.depth.data()[span.clone()]
                .iter()
                .zip(&batch.mask.data()[span.clone()])
                .map(|(&d, &m)| {
                    if m != 0.0 && self.in_range(d) && keep(d) {
                        d
                    } else {
                        0.0
                    }
                })
                .collect();
            let valid: Vec<bool> = g.iter().map(|&d| d >= ZERO_MASK_DEPTH).collect();
            let eroded = erode_cross(&valid, h, w);
            nearest_fill(&mut g, &valid, h, w);
            let (r_mean_std, (rmin, rmax)) = (
                mean_std(r.iter().copied()).unwrap_or((0.0, 0.0)),
                r.iter()
                    .fold((f32::INFINITY, f32::NEG_INFINITY), |(a, b), &d| {
                        (a.min(d), b.max(d))
                    }),
            );
            let lo_n = rmin as f64 - 0.5 * r_mean_std.1 - 1e-6;
            let hi_n = rmax as f64 + 0.5 * r_mean_std.1 + 1e-6;
            for (k, j) in span.clone().enumerate() {
                input[j] = ((r[k] as f64 - lo_n) / (hi_n - lo_n)) as f32;
                target[j] = g[k];
                let object = isolated || objects.is_some_and(|o| o.data()[j] != 0.0);
                masks[0][j] = valid[k] as u8 as f32;
                masks[1][j] = eroded[k] as u8 as f32;
                masks[2][j] = (valid[k] && object) as u8 as f32;
                masks[3][j] = (eroded[k] && object) as u8 as f32;
            }
            range.push((lo_n as f32, hi_n as f32));
        }
        let [valid, valid_eroded, loss_mask, loss_mask_eroded] =
            masks.map(|m| Tensor::from_vec(m, &shape).expect("same shape"));
        Ok(Prepared {
            input_depth: Tensor::from_vec(input, &shape)?,
            range,
            target: Tensor::from_vec(target, &shape)?,
            valid,
            valid_eroded,
            loss_mask: objects.map(|_| loss_mask),
            loss_mask_eroded: objects.map(|_| loss_mask_eroded),
            empty_inputs,
        })
    }
}

/// Mean and population standard deviation in f64 (`numpy`'s `mean`, `std`); `None` when empty.
fn mean_std(values: impl Iterator<Item = f32> + Clone) -> Option<(f64, f64)> {
    let (n, sum) = values
        .clone()
        .fold((0usize, 0.0f64), |(n, s), v| (n + 1, s + v as f64));
    if n == 0 {
        return None;
    }
    let mean = sum / n as f64;
    let var = values.map(|v| (v as f64 - mean).powi(2)).sum::<f64>() / n as f64;
    Some((mean, var.sqrt()))
}
