//! What a run's configuration sets up before the first step: the optimizer with its parameter
//! groups, the learning-rate schedule, the step plan (steps per epoch, steps in all) and the
//! checks of the configuration against the data.

use fathom_nn::optim::{
    discriminative_lrs, param_roles, Adam, AdamConfig, Optimizer, ParamGroup, Sgd, SgdConfig,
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

/// The optimizer of a run and its number of layer groups: optimizer group `i` holds layer group
/// [`layer_of_group`]`(i)`.
pub(crate) struct OptimizerSetup {
    /// The optimizer.
    pub opt: Box<dyn Optimizer<f32>>,
    /// The number of layer groups.
    pub layers: usize,
}

/// The layer group of optimizer group `i`: [`build_optimizer`] makes two per layer group (with
/// weight decay, without).
pub(crate) fn layer_of_group(i: usize) -> usize {
    i / 2
}

/// The number of layer groups of `task` (1 when it has none).
pub(crate) fn layer_group_count(task: &dyn Task) -> usize {
    param_roles(task.module())
        .iter()
        .filter_map(|r| task.layer_group(&r.name))
        .max()
        .map_or(1, |g| g + 1)
}

/// The learning-rate multiplier of each of `layers` layer groups (the rate of the last group is
/// the schedule's): with `train.lr_min`, fastai's `slice(lr_min, lr)` (`even_mults`); under
/// `fine_tune`, `slice(lr)` = 1/10 for all but the last group while frozen (`phase2` false) and
/// `slice(lr/200, lr/2)` after (the rate the schedule gives is already lr/2); 1 otherwise.
pub(crate) fn layer_lr_mults(cfg: &TrainConfig, layers: usize, phase2: bool) -> Vec<f64> {
    let even = |lo: f64, hi: f64| -> Vec<f64> {
        discriminative_lrs(lo, hi, layers)
            .into_iter()
            .map(|lr| lr / hi)
            .collect()
    };
    match cfg.schedule {
        ScheduleKind::FineTune if layers > 1 && !phase2 => {
            let mut m = vec![0.1; layers];
            m[layers - 1] = 1.0;
            m
        }
        ScheduleKind::FineTune if layers > 1 => even(1.0 / FINE_TUNE_LR_MULT, 1.0),
        _ if cfg.lr_min > 0.0 && layers > 1 => even(cfg.lr_min, cfg.lr),
        _ => vec![1.0; layers],
    }
}

/// fastai's `fine_tune(lr_mult=100)`: the unfrozen phase's first group runs 100× slower.
pub(crate) const FINE_TUNE_LR_MULT: f64 = 100.0;

/// The optimizer the config asks for, over every parameter of `task` (frozen ones included, so
/// unfreezing later trains them); biases and norm parameters get no weight decay. Parameter
/// groups: (with decay, without) for each of the task's layer groups, in order, each at the
/// rate of [`layer_lr_mults`] (set again at every step).
pub(crate) fn build_optimizer(task: &dyn Task, cfg: &TrainConfig) -> OptimizerSetup {
    let n = layer_group_count(task);
    let mults = layer_lr_mults(cfg, n, false);
    // Per layer group: (with decay, without).
    let mut split: Vec<[Vec<Param<f32>>; 2]> = vec![[vec![], vec![]]; n];
    for r in param_roles(task.module()) {
        let g = task.layer_group(&r.name).unwrap_or(0).min(n - 1);
        split[g][usize::from(r.decay_exempt())].push(r.param);
    }
    let groups = |momentum: f64| -> Vec<ParamGroup<f32>> {
        let mut out = vec![];
        for ([decay, no_decay], m) in split.iter().zip(&mults) {
            for (params, wd) in [(decay, cfg.weight_decay), (no_decay, 0.0)] {
                let mut g = ParamGroup::new(params.clone(), cfg.lr * m);
                g.weight_decay = wd;
                g.momentum = momentum;
                out.push(g);
            }
        }
        out
    };
    let opt: Box<dyn Optimizer<f32>> = match cfg.optimizer {
        OptimizerKind::Sgd => {
            let c = SgdConfig {
                momentum: cfg.momentum,
                weight_decay: cfg.weight_decay,
                ..SgdConfig::new(cfg.lr)
            };
            Box::new(Sgd::with_groups(groups(cfg.momentum), c))
        }
        kind => {
            let mut c = match kind {
                OptimizerKind::Adam => AdamConfig::adam(cfg.lr),
                OptimizerKind::AdamW => AdamConfig::adamw(cfg.lr),
                _ => AdamConfig::fastai(cfg.lr),
            };
            c.weight_decay = cfg.weight_decay;
            Box::new(Adam::with_groups(groups(c.beta1), c))
        }
    };
    OptimizerSetup { opt, layers: n }
}

/// How many layer groups are frozen at the start and the epoch that unfreezes them:
/// `train.freeze_groups` and `train.unfreeze_epoch`, or under `fine_tune` fastai's `freeze()`
/// (all groups but the last) until `train.freeze_epochs`.
pub(crate) fn group_freezing(cfg: &TrainConfig, layers: usize) -> (usize, usize) {
    match cfg.schedule {
        ScheduleKind::FineTune => (layers - 1, cfg.freeze_epochs),
        _ => (cfg.freeze_groups, cfg.unfreeze_epoch),
    }
}

/// The parameters frozen with the task's first `frozen` layer groups: all but the norm layers'
/// (fastai's `freeze_to` with `train_bn=True`). An error when the task has no more groups than
/// that (the last must train).
pub(crate) fn group_frozen_params(task: &dyn Task, frozen: usize) -> Result<Vec<Param<f32>>> {
    if frozen == 0 {
        return Ok(vec![]);
    }
    let n = layer_group_count(task);
    if frozen >= n {
        return Err(Error::invalid(
            "train config",
            format!(
                "freeze_groups = {frozen} but {} has {n} layer group(s): at least the last one must train",
                task.name()
            ),
        ));
    }
    Ok(param_roles(task.module())
        .into_iter()
        .filter(|r| !r.norm && task.layer_group(&r.name).unwrap_or(0) < frozen)
        .map(|r| r.param)
        .collect())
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
        // fastai's `fine_tune(epochs, base_lr=lr, freeze_epochs)`: one cycle over the frozen
        // epochs at `lr` with `pct_start=0.99`, then one over the rest at `lr/2` with
        // `pct_start=0.3, div=5` (`div_final` both times).
        ScheduleKind::FineTune => {
            let b = fine_tune_boundary(cfg, total, steps_per_epoch);
            let (s, t) = if step < b {
                let s = OneCycle {
                    pct_start: 0.99,
                    div: 25.0,
                    div_final: cfg.div_final,
                    ..OneCycle::new(cfg.lr, b as usize)
                };
                (s, step)
            } else {
                let s = OneCycle {
                    pct_start: 0.3,
                    div: 5.0,
                    div_final: cfg.div_final,
                    ..OneCycle::new(cfg.lr / 2.0, (total - b) as usize)
                };
                (s, step - b)
            };
            (s.lr(t as usize), s.momentum(t as usize))
        }
    }
}

/// The first step of `fine_tune`'s unfrozen phase: `train.freeze_epochs` epochs in (at most the
/// run's length).
pub(crate) fn fine_tune_boundary(cfg: &TrainConfig, total: u64, steps_per_epoch: u64) -> u64 {
    (cfg.freeze_epochs as u64 * steps_per_epoch).min(total)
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

    /// A three-group model: a conv and its BatchNorm (group 0), a conv (1), a conv (2).
    struct Grouped(fathom_nn::layers::Sequential);

    impl Task for Grouped {
        fn name(&self) -> String {
            "grouped".into()
        }
        fn module(&self) -> &dyn fathom_nn::Module<f32> {
            &self.0
        }
        fn loss(&mut self, _: &fathom_data::Batch) -> Result<super::super::task::LossOutput> {
            unreachable!("not trained")
        }
        fn predict(&self, _: &fathom_data::Batch) -> Result<fathom_tensor::Tensor<f32>> {
            unreachable!("not evaluated")
        }
        fn eval_options(&self) -> fathom_nn::metrics::EvalOptions {
            fathom_nn::metrics::EvalOptions::default()
        }
        fn layer_group(&self, name: &str) -> Option<usize> {
            Some(match name.split('.').next().unwrap() {
                "0" | "1" => 0,
                "2" => 1,
                _ => 2,
            })
        }
    }

    fn grouped() -> Grouped {
        use fathom_nn::layers::{BatchNorm2d, Conv2d, Sequential};
        use fathom_tensor::ops::nn::Conv2dOptions;
        let mut rng = fathom_tensor::Rng::seed(0);
        let conv =
            |rng: &mut fathom_tensor::Rng| Conv2d::new(2, 2, 1, Conv2dOptions::new(), true, rng);
        Grouped(
            Sequential::new()
                .push(conv(&mut rng))
                .push(BatchNorm2d::new(2))
                .push(conv(&mut rng))
                .push(conv(&mut rng)),
        )
    }

    /// fastai's `slice(1e-5, 1e-3)` over three groups: 1e-5, 1e-4, 1e-3, each for the group's
    /// decayed and its exempt (bias, BatchNorm) parameters.
    #[test]
    fn layer_groups_get_fastai_s_discriminative_rates() {
        let task = grouped();
        let c = TrainConfig {
            lr: 1e-3,
            lr_min: 1e-5,
            weight_decay: 0.01,
            optimizer: OptimizerKind::Fastai,
            ..TrainConfig::default()
        };
        let s = build_optimizer(&task, &c);
        let got: Vec<(usize, f64, f64)> = s
            .opt
            .groups()
            .iter()
            .map(|g| (g.params.len(), g.lr, g.weight_decay))
            .collect();
        let want = [
            (1, 1e-5, 0.01), // 0.weight
            (3, 1e-5, 0.0),  // 0.bias, 1.weight, 1.bias (BatchNorm)
            (1, 1e-4, 0.01),
            (1, 1e-4, 0.0),
            (1, 1e-3, 0.01),
            (1, 1e-3, 0.0),
        ];
        assert_eq!(got.len(), want.len());
        for ((n, lr, wd), (wn, wlr, wwd)) in got.iter().zip(want) {
            assert_eq!((*n, *wd), (wn, wwd));
            assert!((lr - wlr).abs() <= 1e-12 * wlr, "{lr} against {wlr}");
        }
        let layers: Vec<usize> = (0..6).map(layer_of_group).collect();
        assert_eq!(layers, [0, 0, 1, 1, 2, 2]);
        // Without lr_min: one rate, the same groups.
        let s = build_optimizer(
            &task,
            &TrainConfig {
                lr_min: 0.0,
                ..c.clone()
            },
        );
        assert!(s.opt.groups().iter().all(|g| g.lr == 1e-3) && s.layers == 3);
    }

    /// fastai's `freeze_to(1)` with `train_bn`: group 0's conv is frozen, its BatchNorm is not;
    /// freezing every group is an error.
    #[test]
    fn freeze_groups_keeps_batch_norms_training() {
        let task = grouped();
        let c = TrainConfig {
            freeze_groups: 1,
            ..TrainConfig::default()
        };
        for p in group_frozen_params(&task, c.freeze_groups).unwrap() {
            p.set_trainable(false);
        }
        let roles = param_roles(task.module());
        let names: Vec<&str> = roles
            .iter()
            .filter(|r| !r.param.trainable())
            .map(|r| r.name.as_str())
            .collect();
        assert_eq!(names, ["0.weight", "0.bias"]);
        let e = group_frozen_params(&task, 3)
            .map(|_| ())
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("freeze_groups = 3") && e.contains("3 layer group"),
            "{e}"
        );
    }

    /// fastai's `fine_tune(3, base_lr=1e-3, freeze_epochs=1)` over 10 steps an epoch: one cycle
    /// over the frozen epoch (start lr/25, `pct_start` 0.99), then one at lr/2 (start lr/2/5,
    /// peak after 30 % of the rest), the groups at `slice(lr)` then `slice(lr/200, lr/2)`, all
    /// but the last group frozen for the first epoch.
    #[test]
    fn fine_tune_follows_fastai() {
        let c = TrainConfig {
            lr: 1e-3,
            schedule: ScheduleKind::FineTune,
            ..TrainConfig::default()
        };
        let close = |a: f64, b: f64| (a - b).abs() <= 1e-12 * b.abs().max(1e-30);
        let lr = |step| schedule_at(&c, step, 40, 10).0;
        assert_eq!(fine_tune_boundary(&c, 40, 10), 10);
        assert!(close(lr(0), 1e-3 / 25.0));
        assert!(close(lr(10), 5e-4 / 5.0), "{}", lr(10));
        assert!(close(lr(19), 5e-4), "{}", lr(19));
        let fastai = |pct: f64, lo: f64, hi: f64, end: f64, pos: f64| {
            fathom_nn::schedule::combined_cos(pct, lo, hi, end, pos)
        };
        assert!(close(lr(5), fastai(0.99, 1e-3 / 25.0, 1e-3, 1e-8, 0.5)));
        assert!(close(lr(30), fastai(0.3, 1e-4, 5e-4, 5e-9, 20.0 / 30.0)));
        let m = schedule_at(&c, 10, 40, 10).1.unwrap();
        assert!(close(m, 0.95), "momentum restarts with the second cycle");
        let (p1, p2) = (layer_lr_mults(&c, 3, false), layer_lr_mults(&c, 3, true));
        assert_eq!(p1, [0.1, 0.1, 1.0]);
        assert!(
            p2.iter().zip([0.01, 0.1, 1.0]).all(|(a, b)| close(*a, b)),
            "{p2:?}"
        );
        assert_eq!(group_freezing(&c, 3), (2, 1));
        assert_eq!(group_freezing(&c, 1), (0, 1));
    }
}
