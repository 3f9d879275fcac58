//! Helpers shared by the CLI commands: a task from a model name, batches from bare tensors, and
//! value parsers that list the choices.

use fathom::data::Batch;
use fathom::experiment::{task_for_model, ModelConfig};
use fathom::tensor::{Result, Tensor};
use fathom::train::Task;

/// A clap value parser that accepts only `names`: `--help` lists them, and any other value exits
/// with status 2 and clap's message naming the valid ones.
pub fn one_of(
    names: impl IntoIterator<Item = &'static str>,
) -> clap::builder::PossibleValuesParser {
    clap::builder::PossibleValuesParser::new(names)
}

/// The model names of the zoo (`fathom info` describes them).
pub fn model_names() -> clap::builder::PossibleValuesParser {
    one_of(fathom::experiment::MODELS.iter().map(|(name, _)| *name))
}

/// A task for model `name` at `h × w` with optional weights, outside any run; `max_depth` is
/// `model.max_depth` (0 = the model's default).
pub fn task_for(
    name: &str,
    weights: Option<&str>,
    h: usize,
    w: usize,
    max_depth: f64,
) -> Result<Box<dyn Task>> {
    let model = ModelConfig {
        name: name.to_string(),
        weights: weights.unwrap_or_default().to_string(),
        max_depth,
        ..ModelConfig::default()
    };
    task_for_model(&model, h, w)
}

/// A batch holding only `rgb` (`N×3×H×W`; depth and mask are zero), optionally with sparse depth.
pub fn rgb_batch(rgb: Tensor<f32>, sparse: Option<Tensor<f32>>) -> Result<Batch> {
    let s = rgb.shape().to_vec();
    let map = Tensor::zeros(&[s[0], 1, s[2], s[3]]);
    let mut batch = Batch::from_maps(rgb, map.clone(), map)?;
    batch.sparse = sparse;
    Ok(batch)
}
