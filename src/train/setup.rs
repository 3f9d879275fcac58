//! What a run's configuration sets up before the first step: the optimizer with its parameter
//! groups (their rates at each step: `schedule.rs`), the step plan (steps per epoch, steps in all) and the
//! checks of the configuration against the data.

use fathom_nn::optim::{param_roles, Adam, AdamConfig, Optimizer, ParamGroup, Sgd, SgdConfig};
use fathom_nn::Param;
use fathom_tensor::{Error, Result};

use super::config::{OptimizerKind, ScheduleKind, TrainConfig};
use super::schedule::layer_lr_mults;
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

/// The optimizer the config asks for, over every parameter of `task` (frozen ones included, so
/// unfreezing later trains them); biases and norm parameters get no weight decay. Parameter
/// groups: (with decay, without) for each of the task's layer groups, in order, each at the
/// rate of [`layer_lr_mults`] (set again at every step).
pub(crate) fn build_optimizer(task: &dyn Task, cfg: &TrainConfig) -> OptimizerSetup {
    let n = layer_group_count(task);
    let mults = layer_lr_mults(cfg, n, 0, 1, 1);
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

/// The optimizer `cfg` asks for over every parameter of `task`, with the trainer's parameter
/// groups (layer groups, no weight decay on biases and norms) at the rate `cfg.lr` — for tools
/// that step a task outside [`fit`](super::fit), such as the learning-rate finder.
pub fn optimizer_for(task: &dyn Task, cfg: &TrainConfig) -> Box<dyn Optimizer<f32>> {
    build_optimizer(task, cfg).opt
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
    check_schedule(cfg)?;
    if data.train.batches_per_epoch() < cfg.accumulate {
        return bad(format!(
            "the training set gives {} batches per epoch, fewer than accumulate = {} (use a smaller batch_size or more data)",
            data.train.batches_per_epoch(),
            cfg.accumulate
        ));
    }
    Ok(())
}

/// `train.moms` (two or three momentums in [0, 1)) and `train.cycles` against `train.schedule`
/// and `train.epochs`: cycles only with the `cycles` schedule, at least one, each with epochs
/// and a positive rate, their epochs adding up to the run's.
fn check_schedule(cfg: &TrainConfig) -> Result<()> {
    let bad = |m: String| Err(Error::invalid("train config", m));
    if !matches!(cfg.moms.len(), 2 | 3) || cfg.moms.iter().any(|m| !(0.0..1.0).contains(m)) {
        return bad(format!(
            "moms must be two (max, min) or three (start, middle, end) momentums in [0, 1), got {:?}",
            cfg.moms
        ));
    }
    if cfg.schedule == ScheduleKind::LinearDecay && cfg.decay_epochs > cfg.epochs {
        return bad(format!(
            "decay_epochs = {} is more than epochs = {}",
            cfg.decay_epochs, cfg.epochs
        ));
    }
    let cycled = cfg.schedule == ScheduleKind::Cycles;
    if !cycled {
        if !cfg.cycles.is_empty() {
            return bad(format!(
                "train.cycles is set but schedule = {:?}; use schedule = \"cycles\"",
                cfg.schedule
            ));
        }
        return Ok(());
    }
    if cfg.cycles.is_empty() {
        return bad(
            "schedule = \"cycles\" needs train.cycles = [{ epochs = …, lr = … }, …]".into(),
        );
    }
    for (i, c) in cfg.cycles.iter().enumerate() {
        if c.epochs == 0 || !(c.lr.is_finite() && c.lr > 0.0) {
            return bad(format!(
                "train.cycles[{i}] needs epochs ≥ 1 and a positive lr, got epochs = {}, lr = {}",
                c.epochs, c.lr
            ));
        }
        if !(0.0..c.lr).contains(&c.lr_min) {
            return bad(format!(
                "train.cycles[{i}]: lr_min = {} must be in [0, lr = {})",
                c.lr_min, c.lr
            ));
        }
    }
    let sum: usize = cfg.cycles.iter().map(|c| c.epochs).sum();
    if sum != cfg.epochs {
        return bad(format!(
            "train.cycles add up to {sum} epochs but train.epochs = {}",
            cfg.epochs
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

    /// fastai's `fine_tune` freezes all groups but the last for `freeze_epochs`.
    #[test]
    fn fine_tune_freezes_all_but_the_last_group() {
        let c = TrainConfig {
            schedule: ScheduleKind::FineTune,
            ..TrainConfig::default()
        };
        assert_eq!(group_freezing(&c, 3), (2, 1));
        assert_eq!(group_freezing(&c, 1), (0, 1));
    }

    /// Bad `moms` and `cycles` are refused before a run starts, naming the key.
    #[test]
    fn schedule_settings_are_checked() {
        use super::super::config::CycleConfig;
        let cycle = |epochs, lr| CycleConfig {
            epochs,
            lr,
            lr_min: 0.0,
            pct_start: None,
        };
        let ok = TrainConfig {
            epochs: 15,
            schedule: ScheduleKind::Cycles,
            moms: vec![0.975, 0.93],
            cycles: vec![cycle(5, 1e-3), cycle(10, 1e-5)],
            ..TrainConfig::default()
        };
        assert!(check_schedule(&ok).is_ok());
        assert_eq!(ok.moms_triple(), (0.975, 0.93, 0.975));
        let err = |c: TrainConfig| check_schedule(&c).unwrap_err().to_string();
        let e = err(TrainConfig {
            epochs: 20,
            ..ok.clone()
        });
        assert!(
            e.contains("add up to 15 epochs") && e.contains("epochs = 20"),
            "{e}"
        );
        let e = err(TrainConfig {
            cycles: vec![],
            ..ok.clone()
        });
        assert!(e.contains("needs train.cycles"), "{e}");
        let e = err(TrainConfig {
            cycles: vec![cycle(5, 1e-3), cycle(10, 0.0)],
            ..ok.clone()
        });
        assert!(e.contains("train.cycles[1]"), "{e}");
        let e = err(TrainConfig {
            schedule: ScheduleKind::OneCycle,
            ..ok.clone()
        });
        assert!(e.contains("train.cycles is set"), "{e}");
        for moms in [vec![0.9], vec![0.95, 0.85, 0.95, 0.9], vec![1.2, 0.9]] {
            let e = err(TrainConfig {
                moms: moms.clone(),
                ..ok.clone()
            });
            assert!(e.contains("moms must be"), "{moms:?}: {e}");
        }
    }
}
