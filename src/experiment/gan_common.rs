//! What the GAN tasks (Pix2Pix, CycleGAN) share: the original repository's Adam, the image and
//! depth-image encodings, and their training state under named prefixes.

use fathom_data::Batch;
use fathom_nn::optim::{Adam, AdamConfig, Optimizer};
use fathom_nn::Param;
use fathom_tensor::{Error, Result, Tensor};

/// A named list of state tensors (an optimizer's slots, a pool's images).
pub type State = Vec<(String, Tensor<f32>)>;

/// The original's Adam for both networks: β = (0.5, 0.999), no weight decay.
pub fn gan_adam(params: Vec<Param<f32>>, lr: f64) -> Adam<f32> {
    Adam::new(
        params,
        AdamConfig {
            beta1: 0.5,
            beta2: 0.999,
            ..AdamConfig::adam(lr)
        },
    )
}

/// The RGB image in [−1, 1] (the original's `Normalize(0.5, 0.5)`).
pub fn image_in_unit_range(batch: &Batch) -> Tensor<f32> {
    batch.rgb.mul_scalar(2.0).add_scalar(-1.0)
}

/// The depth image of a batch: `2·d/max_depth − 1` in three equal channels **[ours: seed 002
/// trains on 8-bit depth images without giving their encoding; linear in depth up to the data's
/// maximum, an RGB image as the original reads one]**; invalid pixels (sky, beyond range) at the
/// far value 1 **[ours: an 8-bit depth image has no hole value]**.
pub fn depth_image(batch: &Batch, max_depth: f32) -> Result<Tensor<f32>> {
    let scale = 2.0 / max_depth;
    let v: Vec<f32> = batch
        .depth
        .data()
        .iter()
        .zip(batch.mask.data())
        .map(|(&d, &m)| {
            if m > 0.5 {
                (d * scale - 1.0).clamp(-1.0, 1.0)
            } else {
                1.0
            }
        })
        .collect();
    let one = Tensor::from_vec(v, batch.depth.shape())?;
    Tensor::concat(&[&one, &one, &one], 1)
}

/// Metres from a generated depth image (`N×3×H×W` in [−1, 1]): the channels' mean mapped back.
pub fn depth_from_image(image: &Tensor<f32>, max_depth: f32) -> Result<Tensor<f32>> {
    let m = image.mean(&[1], true)?;
    Ok(m.add_scalar(1.0).mul_scalar(max_depth / 2.0))
}

/// A GAN task's generator and discriminator optimizers' state, under `g.` and `d.`.
pub fn optimizers_state(opt_g: &dyn Optimizer<f32>, opt_d: &dyn Optimizer<f32>) -> State {
    let mut s = prefixed("g.", opt_g);
    s.extend(prefixed("d.", opt_d));
    s
}

/// Restores [`optimizers_state`]; `others` are the further prefixes the task keeps (pools), any
/// other entry is an error naming it.
pub fn load_optimizers_state(
    task: &str,
    opt_g: &mut dyn Optimizer<f32>,
    opt_d: &mut dyn Optimizer<f32>,
    state: &[(String, Tensor<f32>)],
    others: &[&str],
) -> Result<()> {
    let mut prefixes = vec!["g.", "d."];
    prefixes.extend_from_slice(others);
    check_prefixes(task, state, &prefixes)?;
    opt_g.load_state(&under("g.", state))?;
    opt_d.load_state(&under("d.", state))
}

/// The error of a GAN task's `Task::loss`: it trains through its own step.
pub fn no_single_loss(task: &'static str) -> Error {
    Error::invalid(
        task,
        "trains through its own step (generators and discriminators); there is no single loss",
    )
}

/// `opt`'s state with every name under `prefix`.
fn prefixed(prefix: &str, opt: &dyn Optimizer<f32>) -> State {
    opt.state()
        .into_iter()
        .map(|(k, t)| (format!("{prefix}{k}"), t))
        .collect()
}

/// The entries of `state` under `prefix`, the prefix removed.
fn under(prefix: &str, state: &[(String, Tensor<f32>)]) -> State {
    state
        .iter()
        .filter_map(|(k, t)| k.strip_prefix(prefix).map(|k| (k.to_string(), t.clone())))
        .collect()
}

/// An error naming the first entry of `state` under none of `prefixes`.
fn check_prefixes(task: &str, state: &[(String, Tensor<f32>)], prefixes: &[&str]) -> Result<()> {
    match state
        .iter()
        .find(|(k, _)| !prefixes.iter().any(|p| k.starts_with(p)))
    {
        None => Ok(()),
        Some((k, _)) => Err(Error::invalid(
            "resume",
            format!(
                "{task}: training state {k} belongs to none of {}",
                prefixes.join(", ")
            ),
        )),
    }
}
