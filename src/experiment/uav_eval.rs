//! Seed 002's evaluation (eqs. 14–16): AE, MSE and RMSLE between the real and the generated
//! 8-bit depth images, each a mean over **every pixel of the test set** (the paper's n is "the
//! total number of pixels in the test set"), RMSLE over `ln(256 − d)`.
//!
//! The paper does not give its images' encoding beyond "pixel values of zero in far away
//! places" and an RMSLE meant to weigh near objects most, which `ln(256 − d)` does only when
//! near is bright. **Ours**, following both: `d = round(255 · (1 − min(z, D) / D))` for depth z in
//! metres and the data's maximum depth D, so 255 is at the camera and 0 at D and beyond; a pixel
//! without valid ground truth (sky, beyond the sensor's range) is far, 0, in the real image, as
//! an 8-bit depth image has no hole value. Predictions are clamped into `[0, D]` before encoding
//! and rounded like the real images, as a generated image saved to disk is.

use fathom_tensor::{Error, Result, Tensor};

/// The three scores of eqs. 14–16 over a set of images, in 8-bit depth units.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct UavScores {
    /// Eq. 14: `mean |d_real − d_network|`.
    pub ae: f64,
    /// Eq. 15: `mean (d_real − d_network)²`.
    pub mse: f64,
    /// Eq. 16: `√mean (ln(256 − d_real) − ln(256 − d_network))²`.
    pub rmsle: f64,
    /// Pixels pooled (n).
    pub pixels: u64,
}

/// The 8-bit depth value of `z` metres at maximum depth `max_depth` (see the module docs): 255 at
/// the camera, 0 at `max_depth` and beyond; 0 for a pixel without valid depth.
pub fn depth_to_8bit(z: f32, valid: bool, max_depth: f32) -> u8 {
    if !valid || !z.is_finite() || z <= 0.0 {
        return 0;
    }
    prediction_to_8bit(z, max_depth)
}

/// The 8-bit value of a predicted depth `z` (metres): `round(255 · (1 − clamp(z, 0, D) / D))`;
/// a prediction always has a value (at or below 0 m it is at the camera, 255).
pub fn prediction_to_8bit(z: f32, max_depth: f32) -> u8 {
    (255.0 * (1.0 - z.clamp(0.0, max_depth) / max_depth)).round() as u8
}

/// A predicted depth map (metres) as the paper's 8-bit depth image, values 0–255 as floats
/// ([`prediction_to_8bit`] per pixel), same shape.
pub fn prediction_image_8bit(depth: &Tensor<f32>, max_depth: f64) -> Result<Tensor<f32>> {
    let v = depth
        .data()
        .iter()
        .map(|&z| prediction_to_8bit(z, max_depth as f32) as f32)
        .collect();
    Tensor::from_vec(v, depth.shape())
}

/// Sums of eqs. 14–16 over the pixels seen so far.
#[derive(Clone, Debug)]
pub struct UavAccumulator {
    max_depth: f32,
    abs: f64,
    sq: f64,
    sq_log: f64,
    pixels: u64,
    /// `ln(256 − d)` for every 8-bit value d.
    ln_table: [f64; 256],
}

impl UavAccumulator {
    /// An empty accumulator for depth maps spanning `0..max_depth` metres.
    pub fn new(max_depth: f64) -> Result<Self> {
        if !(max_depth.is_finite() && max_depth > 0.0) {
            return Err(Error::invalid(
                "uav metrics",
                format!("the maximum depth must be a positive number of metres, got {max_depth}"),
            ));
        }
        Ok(UavAccumulator {
            max_depth: max_depth as f32,
            abs: 0.0,
            sq: 0.0,
            sq_log: 0.0,
            pixels: 0,
            ln_table: std::array::from_fn(|d| (256.0 - d as f64).ln()),
        })
    }

    /// Adds a batch: predicted and real depth in metres and the validity mask, all of one shape.
    /// A non-finite prediction is an error naming its index.
    pub fn add(
        &mut self,
        pred: &Tensor<f32>,
        depth: &Tensor<f32>,
        mask: &Tensor<f32>,
    ) -> Result<()> {
        if pred.shape() != depth.shape() || mask.shape() != depth.shape() {
            return Err(Error::invalid(
                "uav metrics",
                format!(
                    "prediction {:?}, depth {:?} and mask {:?} must have one shape",
                    pred.shape(),
                    depth.shape(),
                    mask.shape()
                ),
            ));
        }
        for (i, ((&p, &g), &m)) in pred
            .data()
            .iter()
            .zip(depth.data())
            .zip(mask.data())
            .enumerate()
        {
            if !p.is_finite() {
                return Err(Error::invalid(
                    "uav metrics",
                    format!(
                        "prediction element {i} is {p}: the network produced a non-finite depth"
                    ),
                ));
            }
            let real = depth_to_8bit(g, m > 0.0, self.max_depth);
            let network = prediction_to_8bit(p, self.max_depth);
            let d = real as f64 - network as f64;
            self.abs += d.abs();
            self.sq += d * d;
            let dl = self.ln_table[real as usize] - self.ln_table[network as usize];
            self.sq_log += dl * dl;
            self.pixels += 1;
        }
        Ok(())
    }

    /// The scores; an error when no pixel was added.
    pub fn finish(&self) -> Result<UavScores> {
        if self.pixels == 0 {
            return Err(Error::invalid(
                "uav metrics",
                "no pixel to score: the test set is empty",
            ));
        }
        let n = self.pixels as f64;
        Ok(UavScores {
            ae: self.abs / n,
            mse: self.sq / n,
            rmsle: (self.sq_log / n).sqrt(),
            pixels: self.pixels,
        })
    }
}
