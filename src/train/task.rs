//! What the trainer needs from a model: its parameters, a training loss, and a prediction in
//! metres. Each model family (FastDepth, GuideDepth, the KD student, a GAN, …) implements [`Task`]
//! once; the one training loop in [`super::Trainer`] does the rest.

use fathom_autograd::Var;
use fathom_data::Batch;
use fathom_nn::metrics::EvalOptions;
use fathom_nn::Module;
use fathom_tensor::{Result, Tensor};

use super::evaluate::DepthStats;

/// A training loss and the named parts it is made of (logged to `metrics.csv`).
pub struct LossOutput {
    /// The scalar to minimise, with its graph.
    pub loss: Var<f32>,
    /// Named components (e.g. `silog`, `rmse`, `kd`), already weighted or not as the task says.
    pub parts: Vec<(String, f64)>,
}

/// The outcome of a custom training step (see [`Task::custom_step`]).
pub struct StepOutcome {
    /// The value reported as the batch's loss.
    pub loss: f64,
    /// Named components.
    pub parts: Vec<(String, f64)>,
}

/// A trainable depth model together with its loss.
pub trait Task {
    /// A short name for logs (e.g. `fastdepth`).
    fn name(&self) -> String;

    /// The module the optimizer trains and checkpoints save (PyTorch `state_dict` names).
    fn module(&self) -> &dyn Module<f32>;

    /// The training loss of a batch. Called with the module in training mode.
    fn loss(&mut self, batch: &Batch) -> Result<LossOutput>;

    /// Depth in metres, `N×1×H×W`, at the batch's resolution. Called in evaluation mode inside
    /// `no_grad`, so no graph is built.
    fn predict(&self, batch: &Batch) -> Result<Tensor<f32>>;

    /// The evaluation protocol (depth caps, clipping, δ thresholds) of the task's dataset.
    fn eval_options(&self) -> EvalOptions;

    /// For a model whose output is defined only up to a scale and shift (MiDaS), that raw output
    /// (relative inverse depth, `N×1×H×W`): its [`Task::predict`] aligns it to the batch's ground
    /// truth, which an input without ground truth does not have, so `fathom predict` writes this
    /// instead. Called like `predict`. `None` (the default): `predict` gives metres on its own.
    fn relative_prediction(&self, _batch: &Batch) -> Option<Result<Tensor<f32>>> {
        None
    }

    /// The pixels the protocol scores, `N×1×H×W` 0/1, when the task's protocol decides them from
    /// the batch (TransCG's: the ground truth inside the depth range and within μ ± c·σ of the
    /// raw depth). `None` (the default): the batch's `mask`. Called like `predict`.
    fn eval_mask(&self, _batch: &Batch) -> Option<Result<Tensor<f32>>> {
        None
    }

    /// Data-dependent initialisation of the output layer, called once at the start of a fresh run
    /// (not on resume, not over loaded weights) with the training depth's mean and standard
    /// deviation — fastai's practice of starting the last layer at the target's statistics, so
    /// training starts from the constant-depth predictor instead of spending its first epochs
    /// finding the scale (Adam moves a weight by about one learning rate per step, so an output
    /// scale initialised at 1 needs thousands of steps to reach a spread of tens of metres). The
    /// default does nothing.
    fn init_output(&mut self, _depth: DepthStats) -> Result<()> {
        Ok(())
    }

    /// The layer group of parameter `name` (0 nearest the input), for discriminative learning
    /// rates (`train.lr_min`) and group freezing (`train.freeze_groups`) — fastai's `splitter`.
    /// `None` (the default): the model is one group.
    fn layer_group(&self, _name: &str) -> Option<usize> {
        None
    }

    /// The training criterion on a validation batch's prediction (from [`Task::predict`]), for
    /// fastai's `valid_loss`: [`evaluate`](super::evaluate()) reports its mean over the validation
    /// images as the metric `valid_loss`. `None` (the default): not reported.
    fn val_loss(&self, _batch: &Batch, _pred: &Tensor<f32>) -> Option<Result<f64>> {
        None
    }

    /// The training state the task keeps outside its module — the optimizers it steps itself in
    /// [`Task::custom_step`] (a GAN's generator and discriminator optimizers), a GAN's image
    /// pool — under names unique among them; the trainer keeps it in the resumable checkpoint
    /// beside its own optimizer's state. Empty by default.
    fn training_state(&self) -> Vec<(String, Tensor<f32>)> {
        vec![]
    }

    /// Restores what [`Task::training_state`] returned when a run resumes; fails naming a
    /// missing or mis-shaped entry. The default accepts only an empty list.
    fn load_training_state(&mut self, state: &[(String, Tensor<f32>)]) -> Result<()> {
        match state.first() {
            None => Ok(()),
            Some((k, _)) => Err(fathom_tensor::Error::invalid(
                "resume",
                format!(
                    "{} keeps no optimizer of its own, but the checkpoint has {k}",
                    self.name()
                ),
            )),
        }
    }

    /// A training step the task runs itself (several optimizers, as a GAN needs). Return `None`
    /// (the default) to let the trainer run loss → backward → optimizer step.
    fn custom_step(
        &mut self,
        _batch: &Batch,
        _step: u64,
        _lr_scale: f64,
    ) -> Option<Result<StepOutcome>> {
        None
    }
}
