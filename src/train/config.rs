//! The `[train]` section of a run's TOML: every setting of the training loop, with defaults.

use serde::{Deserialize, Serialize};

/// Which optimizer (PyTorch's update rules; `fastai` is fastai's Adam with true weight decay).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum OptimizerKind {
    /// `torch.optim.Adam` (L2 weight decay added to the gradient).
    Adam,
    /// `torch.optim.AdamW` (decoupled weight decay).
    AdamW,
    /// fastai's `Adam` (decoupled decay, eps 1e-5, β = (0.9, 0.99)).
    Fastai,
    /// `torch.optim.SGD` with momentum.
    Sgd,
}

/// Learning-rate schedule, evaluated every optimizer step.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ScheduleKind {
    /// Constant `lr`.
    Constant,
    /// fastai's one-cycle over the whole run (`pct_start`, `div`, `div_final`).
    OneCycle,
    /// `StepLR`: multiply by `gamma` every `step_epochs` epochs.
    Step,
    /// `MultiStepLR`: multiply by `gamma` at each epoch of `milestones` (TransCG: 5, 15, 25, 35
    /// with γ 0.2).
    MultiStep,
    /// Cosine annealing from `lr` to 0 over the run.
    Cosine,
    /// fastai's `fine_tune`: the first `freeze_epochs` epochs with every layer group but the
    /// last frozen (norm layers training) in one cycle at `lr` (`pct_start` 0.99), then all
    /// unfrozen (optimizer state cleared) in one cycle at `lr/2` (`pct_start` 0.3, `div` 5) with
    /// the groups at `slice(lr/200, lr/2)`.
    FineTune,
    /// pix2pix's and CycleGAN's `linear` policy: `lr` for the first `epochs − decay_epochs`
    /// epochs, then falling by `lr / (decay_epochs + 1)` each epoch.
    LinearDecay,
    /// Successive `fit_one_cycle` calls on the same learner (`train.cycles`), its optimizer
    /// state kept from one to the next, as a fastai user trains block after block.
    Cycles,
}

/// One `fit_one_cycle(epochs, lr)` call of a `cycles` schedule.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CycleConfig {
    /// Epochs of the cycle.
    pub epochs: usize,
    /// Its peak learning rate (`lr_max`).
    pub lr: f64,
    /// Its `slice(lr_min, lr)` over the layer groups (0 = every group at `lr`).
    #[serde(default)]
    pub lr_min: f64,
    /// Its warm-up fraction (default `train.pct_start`).
    #[serde(default)]
    pub pct_start: Option<f64>,
}

/// What to do when the loss is NaN or infinite.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum NanPolicy {
    /// Stop the run, naming the step; the last good checkpoint stays.
    Stop,
    /// Skip the batch (no update) and count it.
    Skip,
}

/// Settings of the training loop.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct TrainConfig {
    /// Number of epochs.
    pub epochs: usize,
    /// Stop after this many optimizer steps (0 = no limit).
    pub max_steps: u64,
    /// Samples per batch.
    pub batch_size: usize,
    /// Batches whose gradients are summed before each optimizer step (1 = none).
    pub accumulate: usize,
    /// Optimizer.
    pub optimizer: OptimizerKind,
    /// Peak / base learning rate (the `cycles` schedule takes each cycle's own instead).
    pub lr: f64,
    /// fastai's `slice(lr_min, lr)` (0 = off): the model's layer groups (the U-Nets: fastai's
    /// three) get rates geometrically spaced from `lr_min` (the group nearest the input) to `lr`,
    /// each shaped by the schedule.
    pub lr_min: f64,
    /// Weight decay (L2 for `adam` and `sgd`, decoupled for `adamw` and `fastai`).
    pub weight_decay: f64,
    /// SGD momentum.
    pub momentum: f64,
    /// Learning-rate schedule.
    pub schedule: ScheduleKind,
    /// One-cycle: fraction of steps spent warming up.
    pub pct_start: f64,
    /// One-cycle: start at `lr / div`.
    pub div: f64,
    /// One-cycle: end at `lr / div / div_final`.
    pub div_final: f64,
    /// One-cycle momentum (β1 for Adam) at the start, middle and end of each cycle: fastai's
    /// `moms`, three values, or two (fastai v1's `(max, min)`, ending where it started).
    pub moms: Vec<f64>,
    /// The `cycles` schedule's cycles, in order; their epochs add up to `epochs`.
    pub cycles: Vec<CycleConfig>,
    /// `linear_decay`: the epochs at the end over which the rate falls (pix2pix's
    /// `n_epochs_decay`).
    pub decay_epochs: usize,
    /// Step schedule: period in epochs.
    pub step_epochs: usize,
    /// Step and multi-step schedules: factor.
    pub gamma: f64,
    /// Multi-step schedule: the epochs (counted from 0) from which the rate is multiplied by
    /// `gamma` once more.
    pub milestones: Vec<usize>,
    /// Clip the global gradient norm to this (0 = off).
    pub clip_grad_norm: f64,
    /// Validate every this many epochs (0 = only at the end).
    pub val_every_epochs: usize,
    /// Also validate every this many steps (0 = off).
    pub val_every_steps: u64,
    /// Log the running training loss to `metrics.csv` every this many steps.
    pub log_every_steps: u64,
    /// Write the resumable checkpoint every this many steps (0 = only at epoch ends).
    pub checkpoint_every_steps: u64,
    /// Validation metric that picks `best.safetensors` (`rmse`, `abs_rel`, `delta1`, …).
    pub best_metric: String,
    /// Stop when the best metric has not improved for this many validations (0 = never).
    pub early_stopping_patience: usize,
    /// What a NaN/Inf loss does.
    pub nan_policy: NanPolicy,
    /// Seed of data order, augmentation and initialisation.
    pub seed: u64,
    /// Parameter-name prefixes frozen at the start (e.g. `["encoder."]`).
    pub freeze: Vec<String>,
    /// `fine_tune`: epochs trained frozen before unfreezing (fastai's `freeze_epochs`, 1).
    pub freeze_epochs: usize,
    /// fastai's `freeze_to(n)`: the model's first `freeze_groups` layer groups are frozen at the
    /// start, their norm layers' parameters excepted (fastai's `train_bn`), 0 = none.
    pub freeze_groups: usize,
    /// Epoch at which the frozen prefixes and groups are unfrozen (0 = never).
    pub unfreeze_epoch: usize,
    /// Validation images drawn in the prediction panel after each validation.
    pub panel_images: usize,
    /// Batches decoded ahead of training.
    pub prefetch: usize,
}

impl Default for TrainConfig {
    fn default() -> Self {
        TrainConfig {
            epochs: 10,
            max_steps: 0,
            batch_size: 8,
            accumulate: 1,
            optimizer: OptimizerKind::Adam,
            lr: 1e-4,
            lr_min: 0.0,
            weight_decay: 0.0,
            momentum: 0.9,
            schedule: ScheduleKind::Constant,
            pct_start: 0.25,
            div: 25.0,
            div_final: 1e5,
            moms: vec![0.95, 0.85, 0.95],
            cycles: vec![],
            decay_epochs: 0,
            step_epochs: 15,
            milestones: vec![],
            gamma: 0.1,
            clip_grad_norm: 0.0,
            val_every_epochs: 1,
            val_every_steps: 0,
            log_every_steps: 10,
            checkpoint_every_steps: 0,
            best_metric: "rmse".into(),
            early_stopping_patience: 0,
            nan_policy: NanPolicy::Stop,
            seed: 0,
            freeze: vec![],
            freeze_epochs: 1,
            freeze_groups: 0,
            unfreeze_epoch: 0,
            panel_images: 4,
            prefetch: 2,
        }
    }
}

impl TrainConfig {
    /// True when a larger value of `best_metric` is better (the δ accuracies `delta1..3`).
    pub fn higher_is_better(&self) -> bool {
        self.best_metric.starts_with("delta")
    }

    /// `moms` as (start, middle, end); a pair `(max, min)` ends at `max`. Checked to hold two or
    /// three values before a run starts.
    pub fn moms_triple(&self) -> (f64, f64, f64) {
        match self.moms[..] {
            [a, b, c] => (a, b, c),
            [a, b] => (a, b, a),
            _ => (0.95, 0.85, 0.95),
        }
    }
}
