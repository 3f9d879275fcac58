//! Any completion task with its predictions refined by the raw depth (`model.refine`): each
//! image's prediction and raw depth through the global system of `fathom_data::refine`, guided
//! by the image (SRNet-Trans's "Re" row, docs/models/srnet_trans.md). Training is the wrapped
//! task's; only what is scored changes ([`PostProcessed`]).

use fathom_data::refine::{refine_depth, RefineOptions};
use fathom_data::transcg_prep::TranscgPrep;
use fathom_data::Batch;
use fathom_tensor::{Error, Result, Tensor};
use rayon::prelude::*;

use super::post_processed::{PostProcess, PostProcessed};
use crate::train::Task;

/// The refinement of a completion model's prediction with the batch's raw depth.
pub struct Refine {
    /// The system's settings.
    pub opts: RefineOptions,
    /// The preparation whose range test the raw depth passes first (outside
    /// `[depth_min, depth_max]`, what the network reads as holes, anchors nothing).
    pub prep: TranscgPrep,
}

impl PostProcess for Refine {
    /// The prediction refined image by image ([`refine_batch`]).
    fn apply(&self, batch: &Batch, prediction: Tensor<f32>) -> Result<Tensor<f32>> {
        refine_batch(batch, &prediction, &self.opts, &self.prep)
    }
}

/// `inner` with its predictions refined with `opts`, raw depths outside `prep`'s range ignored.
pub fn refined(
    inner: Box<dyn Task>,
    opts: RefineOptions,
    prep: TranscgPrep,
) -> PostProcessed<Refine> {
    PostProcessed::new(inner, Refine { opts, prep })
}

/// Image `n` of an `N×C×H×W` tensor as `C×H×W`.
fn image(t: &Tensor<f32>, n: usize) -> Result<Tensor<f32>> {
    let s = t.shape();
    let len = s[1..].iter().product::<usize>();
    Tensor::from_vec(t.data()[n * len..(n + 1) * len].to_vec(), &s[1..])
}

/// Refines each image of `pred` (`N×1×H×W`) with the batch's raw depth inside `prep`'s range
/// (outside it a hole) and RGB, the images in parallel. An error names the batch's
/// missing raw depth or the image at fault.
pub fn refine_batch(
    batch: &Batch,
    pred: &Tensor<f32>,
    opts: &RefineOptions,
    prep: &TranscgPrep,
) -> Result<Tensor<f32>> {
    let raw = batch.raw_depth.as_ref().ok_or_else(|| {
        Error::invalid(
            "refine",
            "model.refine needs the raw depth (`depth` input, or a dataset with raw depth)",
        )
    })?;
    let s = pred.shape().to_vec();
    if s.len() != 4 || s[1] != 1 || raw.shape() != s.as_slice() {
        return Err(Error::invalid(
            "refine",
            format!(
                "the prediction {:?} and the raw depth {:?} must both be N×1×H×W",
                s,
                raw.shape()
            ),
        ));
    }
    let raw = prep.range_clip(raw);
    let refined: Vec<Tensor<f32>> = (0..s[0])
        .into_par_iter()
        .map(|n| {
            let what = batch
                .names
                .get(n)
                .map_or_else(|| format!("image {n}"), |s| s.clone());
            refine_depth(
                &image(&batch.rgb, n)?,
                &image(pred, n)?,
                &image(&raw, n)?,
                opts,
                &what,
            )
        })
        .collect::<Result<_>>()?;
    let data: Vec<f32> = refined
        .iter()
        .flat_map(|t| t.data().iter().copied())
        .collect();
    Tensor::from_vec(data, &s)
}
