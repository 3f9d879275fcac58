//! What a run's configuration sets up before the first step: the optimizer with its parameter
//! groups, the learning-rate schedule, the step plan (steps per epoch, steps in all) and the
//! checks of the configuration against the data.

use fathom_nn::optim::{
    split_decay_groups, Adam, AdamConfig, Optimizer, ParamGroup, Sgd, SgdConfig,
};
use fathom_nn::schedule::{OneCycle, Schedule};
use fathom_nn::Param;
use fathom_tensor::{Error, Result};

use super::config::{OptimizerKind, ScheduleKind, TrainConfig};
use super::task::Task;
use super::trainer::TrainData;

/// The step arithmetic of a run.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) struct Plan {
    /// Batches per optimizer step (`train.accumulate`).
    pub accumulate: u64,
    /// Optimizer steps per epoch.
    pub steps_per_epoch: u64,
    /// Batches an epoch consumes (a remainder smaller than `accumulate` is left out).
    pub batches_used: usize,
    /// Optimizer steps of the whole run (`train.max_steps` when smaller, or with no epochs).
    pub total: u64,
    /// Epochs of the whole run (from `total` when `train.epochs` is 0).
    pub epochs: usize,
}

impl Plan {
    /// The plan of `cfg` over a loader of `batches_per_epoch` batches.
    pub fn new(cfg: &TrainConfig, batches_per_epoch: usize) -> Plan {
        let accumulate = cfg.accumulate.max(1) as u64;
        let steps_per_epoch = batches_per_epoch as u64 / accumulate;
        let mut total = steps_per_epoch * cfg.epochs as u64;
        if cfg.max_steps > 0 && (total == 0 || cfg.max_steps < total) {
            total = cfg.max_steps;
        }
        let epochs = if cfg.epochs == 0 {
            total.div_ceil(steps_per_epoch.max(1)) as usize
        } else {
            cfg.epochs
        };
        Plan {
            accumulate,
            steps_per_epoch,
            batches_used: (steps_per_epoch * accumulate) as usize,
            total,
            epochs,
        }
    }

    /// Steps already done in `epoch` after `step` steps in all.
    pub fn steps_into(&self, epoch: u64, step: u64) -> u64 {
        step - epoch * self.steps_per_epoch
    }
}

/// The optimizer the config asks for, over every parameter of `task` (frozen ones included, so
/// unfreezing later trains them); biases and norm parameters get no weight decay.
pub(crate) fn build_optimizer(task: &dyn Task, cfg: &TrainConfig) -> Box<dyn Optimizer<f32>> {
    let (decay, no_decay) = split_decay_groups(task.module());
    let group = |params: Vec<Param<f32>>, wd: f64, momentum: f64| {
        let mut g = ParamGroup::new(params, cfg.lr);
        g.weight_decay = wd;
        g.momentum = momentum;
        g
    };
    match cfg.optimizer {
        OptimizerKind::Sgd => {
            let c = SgdConfig {
                momentum: cfg.momentum,
                weight_decay: cfg.weight_decay,
                ..SgdConfig::new(cfg.lr)
            };
            Box::new(Sgd::with_groups(
                vec![
                    group(decay, cfg.weight_decay, cfg.momentum),
                    group(no_decay, 0.0, cfg.momentum),
                ],
                c,
            ))
        }
        kind => {
            let mut c = match kind {
                OptimizerKind::Adam => AdamConfig::adam(cfg.lr),
                OptimizerKind::AdamW => AdamConfig::adamw(cfg.lr),
                _ => AdamConfig::fastai(cfg.lr),
            };
            c.weight_decay = cfg.weight_decay;
            Box::new(Adam::with_groups(
                vec![
                    group(decay, cfg.weight_decay, c.beta1),
                    group(no_decay, 0.0, c.beta1),
                ],
                c,
            ))
        }
    }
}

/// Learning rate and (for one-cycle) momentum at `step` of `total`.
pub(crate) fn schedule_at(
    cfg: &TrainConfig,
    step: u64,
    total: u64,
    steps_per_epoch: u64,
) -> (f64, Option<f64>) {
    match cfg.schedule {
        ScheduleKind::Constant => (cfg.lr, None),
        ScheduleKind::OneCycle => {
            let s = OneCycle {
                pct_start: cfg.pct_start,
                div: cfg.div,
                div_final: cfg.div_final,
                ..OneCycle::new(cfg.lr, total as usize)
            };
            (s.lr(step as usize), s.momentum(step as usize))
        }
        ScheduleKind::Step => {
            let epoch = step / steps_per_epoch.max(1);
            (
                cfg.lr
                    * cfg
                        .gamma
                        .powi((epoch / cfg.step_epochs.max(1) as u64) as i32),
                None,
            )
        }
        ScheduleKind::Cosine => {
            let t = (step as f64 / total.max(1) as f64).min(1.0);
            (
                cfg.lr * 0.5 * (1.0 + (std::f64::consts::PI * t).cos()),
                None,
            )
        }
    }
}

/// Checks the configuration against the data before anything runs.
pub(crate) fn validate_config(cfg: &TrainConfig, data: &TrainData) -> Result<()> {
    let bad = |m: String| Err(Error::invalid("train config", m));
    if cfg.epochs == 0 && cfg.max_steps == 0 {
        return bad("epochs and max_steps are both 0: nothing to train".into());
    }
    if cfg.accumulate == 0 {
        return bad("accumulate must be at least 1".into());
    }
    if !(cfg.lr.is_finite() && cfg.lr > 0.0) {
        return bad(format!("lr must be a positive number, got {}", cfg.lr));
    }
    if data.train.batches_per_epoch() < cfg.accumulate {
        return bad(format!(
            "the training set gives {} batches per epoch, fewer than accumulate = {} (use a smaller batch_size or more data)",
            data.train.batches_per_epoch(),
            cfg.accumulate
        ));
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn cfg(epochs: usize, max_steps: u64, accumulate: usize) -> TrainConfig {
        TrainConfig {
            epochs,
            max_steps,
            accumulate,
            ..TrainConfig::default()
        }
    }

    #[test]
    fn the_plan_counts_whole_steps_and_caps_at_max_steps() {
        // 10 batches, 3 per step: 3 steps an epoch, the tenth batch left out.
        let p = Plan::new(&cfg(4, 0, 3), 10);
        assert_eq!(
            (p.steps_per_epoch, p.batches_used, p.total, p.epochs),
            (3, 9, 12, 4)
        );
        assert_eq!(p.steps_into(2, 7), 1);
        // max_steps below the epochs' total caps it; the epoch count stays.
        let p = Plan::new(&cfg(4, 5, 1), 10);
        assert_eq!((p.total, p.epochs), (5, 4));
        // With no epochs, max_steps sets both.
        let p = Plan::new(&cfg(0, 25, 1), 10);
        assert_eq!((p.total, p.epochs), (25, 3));
        // max_steps above the epochs' total changes nothing.
        let p = Plan::new(&cfg(2, 100, 2), 10);
        assert_eq!((p.total, p.epochs), (10, 2));
    }

    #[test]
    fn schedules_start_where_they_should() {
        let mut c = cfg(1, 0, 1);
        c.lr = 0.1;
        c.schedule = ScheduleKind::Cosine;
        assert_eq!(schedule_at(&c, 0, 100, 10).0, 0.1);
        assert!(schedule_at(&c, 100, 100, 10).0.abs() < 1e-12);
        c.schedule = ScheduleKind::Step;
        c.gamma = 0.5;
        c.step_epochs = 2;
        assert_eq!(schedule_at(&c, 39, 100, 10).0, 0.1 * 0.5);
        assert_eq!(schedule_at(&c, 40, 100, 10).0, 0.1 * 0.25);
    }
}
