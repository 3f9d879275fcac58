//! DFNet (TransCG's depth filler; docs/models/dfnet.md) as a task: RGB and the raw sensor depth
//! in, the completed depth out, trained and scored as TransCG's code does it — the sample
//! preparation of [`TranscgPrep`], the network predicting the min–max-normalised depth that is
//! read back in metres, the loss
//! `mean_{loss mask}(d − g)² + 0.001 · mean_{eroded loss mask}(1 − cos(n_d, n_g))`
//! (TransCG's `custom_masked_mse_loss` with `combined_smooth`, normals of the back-projected
//! depth, [`xyz_normal_loss`]) and the metrics on the clipped ground truth, over all pixels and
//! on the transparent objects (`masked_*`).

use fathom_autograd::Var;
use fathom_data::transcg_prep::{Prepared, TranscgPrep};
use fathom_data::Batch;
use fathom_models::dfnet::{check_input, DfNet};
use fathom_nn::loss::{camera_rays, mse, xyz_normal_loss};
use fathom_nn::metrics::EvalOptions;
use fathom_nn::{Forward, Module};
use fathom_tensor::{Error, Result, Rng, Tensor};

use super::data::DataInfo;
use crate::train::{LossOutput, Task};

/// Weight β of the surface-normal term (TransCG's `combined_beta`).
pub const NORMAL_WEIGHT: f64 = 0.001;

/// DFNet with TransCG's preparation, loss and protocol.
pub struct DfnetTask {
    net: DfNet,
    prep: TranscgPrep,
    eval: EvalOptions,
}

impl DfnetTask {
    /// A randomly initialised DFNet for `h × w` inputs (multiples of 16) with the preparation
    /// `prep`.
    pub fn new(
        (h, w): (usize, usize),
        prep: TranscgPrep,
        rng: &mut Rng,
        info: &DataInfo,
    ) -> Result<Self> {
        check_input(&[1, 4, h, w])?;
        Ok(DfnetTask {
            net: DfNet::new(rng)?,
            prep,
            eval: info.eval.clone(),
        })
    }

    /// The prepared batch and the network's output, still normalised.
    fn forward(&self, batch: &Batch) -> Result<(Prepared, Var<f32>)> {
        let prepared = self.prep.prepare(batch)?;
        let input = Tensor::concat(&[&batch.rgb, &prepared.input_depth], 1)?;
        let out = self.net.forward(&Var::constant(input))?;
        Ok((prepared, out))
    }
}

/// The camera rays of every image of `batch` (`N×2×H×W`), from its intrinsics; the error names
/// the first sample without them, or with intrinsics that cannot belong to an `H × W` image
/// (focal lengths not positive, the principal point outside the image).
pub fn batch_rays(batch: &Batch) -> Result<Tensor<f32>> {
    let (h, w) = (batch.depth.shape()[2], batch.depth.shape()[3]);
    batch_rays_extended(batch, h, w)
}

/// [`batch_rays`] over an `rows × cols` grid that extends the image at the bottom and right
/// (the same camera, for an input padded there); the intrinsics are checked against the image.
pub fn batch_rays_extended(batch: &Batch, rows: usize, cols: usize) -> Result<Tensor<f32>> {
    let (h, w) = (batch.depth.shape()[2], batch.depth.shape()[3]);
    let mut rays = Vec::with_capacity(batch.len());
    for (k, name) in batch.intrinsics.iter().zip(&batch.names) {
        let k = k.ok_or_else(|| {
            Error::invalid(
                "intrinsics",
                format!(
                    "sample {name} has no camera intrinsics (the model's camera geometry needs them)"
                ),
            )
        })?;
        let inside = |c: f64, n: usize| (-0.5..=n as f64 - 0.5).contains(&c);
        if !(k.fx > 0.0 && k.fy > 0.0 && inside(k.cx, w) && inside(k.cy, h)) {
            return Err(Error::invalid(
                "intrinsics",
                format!(
                    "sample {name}: intrinsics fx {} fy {} cx {} cy {} do not fit its {h}×{w} image (focal lengths must be positive, the principal point inside the image)",
                    k.fx, k.fy, k.cx, k.cy
                ),
            ));
        }
        rays.push(camera_rays::<f32>(k.fx, k.fy, k.cx, k.cy, rows, cols));
    }
    Tensor::stack(&rays.iter().collect::<Vec<_>>(), 0)
}

impl Task for DfnetTask {
    fn name(&self) -> String {
        "dfnet".into()
    }
    fn module(&self) -> &dyn Module<f32> {
        &self.net
    }
    /// TransCG's loss on the de-normalised output (module docs); parts `mse` and `normal`
    /// (unweighted).
    fn loss(&mut self, batch: &Batch) -> Result<LossOutput> {
        let (p, out) = self.forward(batch)?;
        let need = || {
            Error::invalid(
                "dfnet",
                "the batch has no object_mask (the loss is on the transparent objects)",
            )
        };
        let loss_mask = p.loss_mask.as_ref().ok_or_else(need)?;
        let loss_mask_eroded = p.loss_mask_eroded.as_ref().ok_or_else(need)?;
        let (scale, shift) = p.affine()?;
        let depth = out.mul(&Var::constant(scale))?.add(&Var::constant(shift))?;
        let data = mse(&depth, &p.target, Some(loss_mask))?;
        let normal = xyz_normal_loss(&depth, &p.target, &batch_rays(batch)?, loss_mask_eroded)?;
        let parts = vec![
            ("mse".to_string(), data.value().item()? as f64),
            ("normal".to_string(), normal.value().item()? as f64),
        ];
        Ok(LossOutput {
            loss: data.add(&normal.mul_scalar(NORMAL_WEIGHT as f32))?,
            parts,
        })
    }
    /// The completed depth in metres: the output de-normalised with the input's range. An image
    /// whose raw depth keeps no pixel gets what TransCG's code gives it, about 0 m everywhere
    /// (its normalisation range collapses to ±10⁻⁶ m); it is scored so, and `fathom predict`
    /// refuses such an input before it gets here.
    fn predict(&self, batch: &Batch) -> Result<Tensor<f32>> {
        let (p, out) = self.forward(batch)?;
        p.denormalise(out.value())
    }
    /// TransCG's `zero_mask`: the ground truth the preparation keeps.
    fn eval_mask(&self, batch: &Batch) -> Option<Result<Tensor<f32>>> {
        Some(self.prep.prepare(batch).map(|p| p.valid))
    }
    fn eval_options(&self) -> EvalOptions {
        self.eval.clone()
    }
}
