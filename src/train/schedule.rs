//! The learning rate, momentum and layer-group rate multipliers of every optimizer step, from
//! `train.schedule` in closed form: a resumed run needs only its step count.
//!
//! fastai's practice lives here: `fit_one_cycle` (`one_cycle`), `fine_tune` (`fine_tune`), the
//! same learner trained again by further `fit_one_cycle` calls (`cycles`), and
//! `slice(lr_min, lr)` over the layer groups.

use fathom_nn::optim::discriminative_lrs;
use fathom_nn::schedule::{OneCycle, Schedule, TorchSchedule};

use super::config::{ScheduleKind, TrainConfig};

/// fastai's `fine_tune(lr_mult=100)`: the unfrozen phase's first group runs 100× slower.
pub(crate) const FINE_TUNE_LR_MULT: f64 = 100.0;

/// The one-cycle schedule of `lr` over `total` steps with the run's `div`, `div_final`, `moms`
/// and the given `pct_start`.
fn one_cycle(cfg: &TrainConfig, lr: f64, total: u64, pct_start: f64) -> OneCycle {
    OneCycle {
        pct_start,
        div: cfg.div,
        div_final: cfg.div_final,
        moms: cfg.moms_triple(),
        ..OneCycle::new(lr, total as usize)
    }
}

/// Where `step` falls in a `cycles` schedule: the cycle's index, its first step and its length
/// in steps (`epochs × steps_per_epoch`). Steps past the last cycle belong to it.
pub(crate) fn cycle_at(cfg: &TrainConfig, step: u64, steps_per_epoch: u64) -> (usize, u64, u64) {
    let mut start = 0;
    let last = cfg.cycles.len().saturating_sub(1);
    for (i, c) in cfg.cycles.iter().enumerate() {
        let len = c.epochs as u64 * steps_per_epoch;
        if step < start + len || i == last {
            return (i, start, len);
        }
        start += len;
    }
    (0, 0, 0)
}

/// Learning rate and (for the one-cycle schedules) momentum at `step` of `total`.
pub(crate) fn schedule_at(
    cfg: &TrainConfig,
    step: u64,
    total: u64,
    steps_per_epoch: u64,
) -> (f64, Option<f64>) {
    let cycled = |s: OneCycle, t: u64| (s.lr(t as usize), s.momentum(t as usize));
    match cfg.schedule {
        ScheduleKind::Constant => (cfg.lr, None),
        ScheduleKind::OneCycle => cycled(one_cycle(cfg, cfg.lr, total, cfg.pct_start), step),
        ScheduleKind::MultiStep => {
            let epoch = step / steps_per_epoch.max(1);
            let passed = cfg
                .milestones
                .iter()
                .filter(|&&m| m as u64 <= epoch)
                .count();
            (cfg.lr * cfg.gamma.powi(passed as i32), None)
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
        // `pct_start=0.3, div=5` (`div_final` and `moms` both times).
        ScheduleKind::FineTune => {
            let b = fine_tune_boundary(cfg, total, steps_per_epoch);
            if step < b {
                cycled(
                    OneCycle {
                        div: 25.0,
                        ..one_cycle(cfg, cfg.lr, b, 0.99)
                    },
                    step,
                )
            } else {
                cycled(
                    OneCycle {
                        div: 5.0,
                        ..one_cycle(cfg, cfg.lr / 2.0, total - b, 0.3)
                    },
                    step - b,
                )
            }
        }
        // The scheduler steps once per epoch: epoch t (from 0) runs at the rate of step t.
        ScheduleKind::LinearDecay => {
            let s = TorchSchedule::LinearDecay {
                base: cfg.lr,
                n_epochs: cfg.epochs.saturating_sub(cfg.decay_epochs),
                n_epochs_decay: cfg.decay_epochs,
                epoch_count: 1,
            };
            (s.lr((step / steps_per_epoch.max(1)) as usize), None)
        }
        // `fit_one_cycle(epochs, lr)` called once per cycle on the same learner: each cycle
        // starts its own warm-up from its own `lr / div`.
        ScheduleKind::Cycles => {
            let (i, start, len) = cycle_at(cfg, step, steps_per_epoch);
            let c = &cfg.cycles[i];
            let pct = c.pct_start.unwrap_or(cfg.pct_start);
            cycled(one_cycle(cfg, c.lr, len, pct), step - start)
        }
    }
}

/// The first step of `fine_tune`'s unfrozen phase: `train.freeze_epochs` epochs in (at most the
/// run's length).
pub(crate) fn fine_tune_boundary(cfg: &TrainConfig, total: u64, steps_per_epoch: u64) -> u64 {
    (cfg.freeze_epochs as u64 * steps_per_epoch).min(total)
}

/// The learning-rate multiplier of each of `layers` layer groups at `step` (the rate of the last
/// group is the schedule's): fastai's `slice(lr_min, lr)` (`even_mults`) with `train.lr_min`, or
/// the current cycle's `lr_min` under `cycles`; under `fine_tune`, `slice(lr)` = 1/10 for all
/// but the last group while frozen and `slice(lr/200, lr/2)` after (the rate the schedule gives
/// is already lr/2); 1 otherwise.
pub(crate) fn layer_lr_mults(
    cfg: &TrainConfig,
    layers: usize,
    step: u64,
    total: u64,
    steps_per_epoch: u64,
) -> Vec<f64> {
    let even = |lo: f64, hi: f64| -> Vec<f64> {
        discriminative_lrs(lo, hi, layers)
            .into_iter()
            .map(|lr| lr / hi)
            .collect()
    };
    if layers <= 1 {
        return vec![1.0; layers];
    }
    match cfg.schedule {
        ScheduleKind::FineTune if step < fine_tune_boundary(cfg, total, steps_per_epoch) => {
            let mut m = vec![0.1; layers];
            m[layers - 1] = 1.0;
            m
        }
        ScheduleKind::FineTune => even(1.0 / FINE_TUNE_LR_MULT, 1.0),
        ScheduleKind::Cycles => {
            let c = &cfg.cycles[cycle_at(cfg, step, steps_per_epoch).0];
            if c.lr_min > 0.0 {
                even(c.lr_min, c.lr)
            } else {
                vec![1.0; layers]
            }
        }
        _ if cfg.lr_min > 0.0 => even(cfg.lr_min, cfg.lr),
        _ => vec![1.0; layers],
    }
}

#[cfg(test)]
mod tests {
    use super::super::config::CycleConfig;
    use super::*;
    use fathom_nn::schedule::combined_cos;

    fn close(a: f64, b: f64) -> bool {
        (a - b).abs() <= 1e-12 * b.abs().max(1e-30)
    }

    #[test]
    fn schedules_start_where_they_should() {
        let mut c = TrainConfig {
            lr: 0.1,
            schedule: ScheduleKind::Cosine,
            ..TrainConfig::default()
        };
        assert_eq!(schedule_at(&c, 0, 100, 10).0, 0.1);
        assert!(schedule_at(&c, 100, 100, 10).0.abs() < 1e-12);
        c.schedule = ScheduleKind::Step;
        c.gamma = 0.5;
        c.step_epochs = 2;
        assert_eq!(schedule_at(&c, 39, 100, 10).0, 0.1 * 0.5);
        assert_eq!(schedule_at(&c, 40, 100, 10).0, 0.1 * 0.25);
        // MultiStepLR(milestones=[1, 3], gamma=0.2), stepped once an epoch: epoch 0 at lr,
        // epochs 1–2 at 0.2·lr, from epoch 3 at 0.04·lr.
        c.schedule = ScheduleKind::MultiStep;
        c.gamma = 0.2;
        c.milestones = vec![3, 1];
        assert_eq!(schedule_at(&c, 9, 100, 10).0, 0.1);
        assert_eq!(schedule_at(&c, 10, 100, 10).0, 0.1 * 0.2);
        assert_eq!(schedule_at(&c, 29, 100, 10).0, 0.1 * 0.2);
        assert!((schedule_at(&c, 30, 100, 10).0 - 0.1 * 0.2 * 0.2).abs() < 1e-15);
    }

    /// fastai's `fine_tune(3, base_lr=1e-3, freeze_epochs=1)` over 10 steps an epoch: one cycle
    /// over the frozen epoch (start lr/25, `pct_start` 0.99), then one at lr/2 (start lr/2/5,
    /// peak after 30 % of the rest), the groups at `slice(lr)` then `slice(lr/200, lr/2)`.
    #[test]
    fn fine_tune_follows_fastai() {
        let c = TrainConfig {
            lr: 1e-3,
            schedule: ScheduleKind::FineTune,
            ..TrainConfig::default()
        };
        let lr = |step| schedule_at(&c, step, 40, 10).0;
        assert_eq!(fine_tune_boundary(&c, 40, 10), 10);
        assert!(close(lr(0), 1e-3 / 25.0));
        assert!(close(lr(10), 5e-4 / 5.0), "{}", lr(10));
        assert!(close(lr(19), 5e-4), "{}", lr(19));
        assert!(close(
            lr(5),
            combined_cos(0.99, 1e-3 / 25.0, 1e-3, 1e-8, 0.5)
        ));
        assert!(close(
            lr(30),
            combined_cos(0.3, 1e-4, 5e-4, 5e-9, 20.0 / 30.0)
        ));
        let m = schedule_at(&c, 10, 40, 10).1.unwrap();
        assert!(close(m, 0.95), "momentum restarts with the second cycle");
        let (p1, p2) = (
            layer_lr_mults(&c, 3, 9, 40, 10),
            layer_lr_mults(&c, 3, 10, 40, 10),
        );
        assert_eq!(p1, [0.1, 0.1, 1.0]);
        assert!(
            p2.iter().zip([0.01, 0.1, 1.0]).all(|(a, b)| close(*a, b)),
            "{p2:?}"
        );
    }

    /// pix2pix's 100 + 100 epochs: constant, then 1/101 less each epoch, reaching lr/101 in the
    /// last.
    #[test]
    fn linear_decay_is_pix2pix_s() {
        let c = TrainConfig {
            lr: 2e-4,
            epochs: 200,
            decay_epochs: 100,
            schedule: ScheduleKind::LinearDecay,
            ..TrainConfig::default()
        };
        let at = |epoch: u64| schedule_at(&c, epoch * 3 + 1, 600, 3).0;
        assert_eq!(at(0), 2e-4);
        assert_eq!(at(99), 2e-4);
        assert!(close(at(100), 2e-4 * (1.0 - 1.0 / 101.0)));
        assert!(close(at(199), 2e-4 / 101.0));
    }

    /// The thesis's ResNet-34 blocks as three `fit_one_cycle` calls (5 epochs at 1e-3 with
    /// `pct_start` 0.8, 10 at 1e-5, 35 at 1e-6) with `moms=(0.975, 0.93)`: each cycle is
    /// fastai's one-cycle over its own steps, its momentum restarting at the top.
    #[test]
    fn cycles_are_successive_fit_one_cycle_calls() {
        let cycle = |epochs, lr, pct_start| CycleConfig {
            epochs,
            lr,
            lr_min: 0.0,
            pct_start,
        };
        let c = TrainConfig {
            epochs: 50,
            schedule: ScheduleKind::Cycles,
            pct_start: 0.25,
            moms: vec![0.975, 0.93],
            cycles: vec![
                cycle(5, 1e-3, Some(0.8)),
                cycle(10, 1e-5, None),
                CycleConfig {
                    lr_min: 1e-8,
                    ..cycle(35, 1e-6, None)
                },
            ],
            ..TrainConfig::default()
        };
        let spe = 4;
        let at = |step| schedule_at(&c, step, 200, spe);
        assert_eq!(cycle_at(&c, 19, spe), (0, 0, 20));
        assert_eq!(cycle_at(&c, 20, spe), (1, 20, 40));
        assert_eq!(cycle_at(&c, 60, spe), (2, 60, 140));
        assert_eq!(
            cycle_at(&c, 500, spe),
            (2, 60, 140),
            "past the end: the last cycle"
        );
        let fastai =
            |pct, lr: f64, t: f64, n: f64| combined_cos(pct, lr / 25.0, lr, lr / 1e5, t / n);
        let mom = |pct, t: f64, n: f64| combined_cos(pct, 0.975, 0.93, 0.975, t / n);
        for (step, pct, lr, t, n) in [
            (0u64, 0.8, 1e-3, 0.0, 20.0),
            (16, 0.8, 1e-3, 16.0, 20.0),
            (19, 0.8, 1e-3, 19.0, 20.0),
            (20, 0.25, 1e-5, 0.0, 40.0),
            (30, 0.25, 1e-5, 10.0, 40.0),
            (59, 0.25, 1e-5, 39.0, 40.0),
            (60, 0.25, 1e-6, 0.0, 140.0),
            (150, 0.25, 1e-6, 90.0, 140.0),
        ] {
            let (l, m) = at(step);
            assert!(close(l, fastai(pct, lr, t, n)), "step {step}: lr {l}");
            assert!(close(m.unwrap(), mom(pct, t, n)), "step {step}: momentum");
        }
        assert!(close(at(16).0, 1e-3), "the first cycle peaks at 80 %");
        assert!(close(at(20).1.unwrap(), 0.975), "momentum restarts");
        // A cycle's own slice, only in that cycle.
        assert_eq!(layer_lr_mults(&c, 3, 59, 200, spe), [1.0; 3]);
        let m = layer_lr_mults(&c, 3, 60, 200, spe);
        assert!(
            m.iter().zip([0.01, 0.1, 1.0]).all(|(a, b)| close(*a, b)),
            "{m:?}"
        );
    }
}
