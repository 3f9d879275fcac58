//! Learning-rate (and momentum) schedules: fastai's one-cycle and PyTorch's step, multi-step,
//! cosine, exponential and polynomial schedules, and pix2pix's linear decay.
//!
//! A schedule maps a position `t` (the number of scheduler steps taken: batches for one-cycle,
//! usually epochs for the PyTorch ones) to a learning rate, in closed form, so that a resumed run
//! only needs `t`.

use std::f64::consts::PI;

/// A learning-rate schedule.
pub trait Schedule {
    /// The learning rate at position `t`.
    fn lr(&self, t: usize) -> f64;
    /// The momentum (β1) at position `t`, for schedules that cycle it.
    fn momentum(&self, _t: usize) -> Option<f64> {
        None
    }
}

/// fastai's cosine annealing from `start` to `end` at `pos ∈ [0, 1]` (`SchedCos`).
pub fn sched_cos(start: f64, end: f64, pos: f64) -> f64 {
    start + (1.0 + (PI * (1.0 - pos)).cos()) * (end - start) / 2.0
}

/// fastai's `combined_cos(pct, start, middle, end)` at `pos`: cosine from `start` to `middle` over
/// the first `pct` of training, then from `middle` to `end`.
pub fn combined_cos(pct: f64, start: f64, middle: f64, end: f64, pos: f64) -> f64 {
    if pos < pct || pct >= 1.0 {
        sched_cos(start, middle, if pct > 0.0 { pos / pct } else { 1.0 })
    } else {
        sched_cos(middle, end, (pos - pct) / (1.0 - pct))
    }
}

/// fastai's `fit_one_cycle`: lr rises from `lr_max/div` to `lr_max` over `pct_start` of the
/// steps and falls to `lr_max/div_final`, both by cosine; momentum goes 0.95 → 0.85 → 0.95.
/// Step `t` of `total` is evaluated at `pos = t / total`, as fastai's `pct_train`.
#[derive(Clone, Copy, Debug)]
pub struct OneCycle {
    /// Peak learning rate.
    pub lr_max: f64,
    /// Total number of steps (batches).
    pub total: usize,
    /// Fraction of the steps spent warming up (fastai default 0.25).
    pub pct_start: f64,
    /// `lr_max / div` is the starting rate (default 25).
    pub div: f64,
    /// `lr_max / div_final` is the final rate (default 1e5).
    pub div_final: f64,
    /// Momentum at start, middle and end (default 0.95, 0.85, 0.95).
    pub moms: (f64, f64, f64),
}

impl OneCycle {
    /// fastai's defaults for `lr_max` over `total` steps.
    pub fn new(lr_max: f64, total: usize) -> Self {
        OneCycle {
            lr_max,
            total,
            pct_start: 0.25,
            div: 25.0,
            div_final: 1e5,
            moms: (0.95, 0.85, 0.95),
        }
    }
    fn pos(&self, t: usize) -> f64 {
        (t as f64 / self.total.max(1) as f64).min(1.0)
    }
}

impl Schedule for OneCycle {
    fn lr(&self, t: usize) -> f64 {
        combined_cos(
            self.pct_start,
            self.lr_max / self.div,
            self.lr_max,
            self.lr_max / self.div_final,
            self.pos(t),
        )
    }
    fn momentum(&self, t: usize) -> Option<f64> {
        Some(combined_cos(
            self.pct_start,
            self.moms.0,
            self.moms.1,
            self.moms.2,
            self.pos(t),
        ))
    }
}

/// PyTorch's closed-form schedules (`StepLR`, `MultiStepLR`, `CosineAnnealingLR`,
/// `ExponentialLR`, `PolynomialLR`) and pix2pix's linear decay, from a base rate.
#[derive(Clone, Debug)]
pub enum TorchSchedule {
    /// `base · γ^⌊t / step_size⌋`.
    Step {
        /// Base learning rate.
        base: f64,
        /// Period.
        step_size: usize,
        /// Factor.
        gamma: f64,
    },
    /// `base · γ^(number of milestones ≤ t)`.
    MultiStep {
        /// Base learning rate.
        base: f64,
        /// Sorted milestones.
        milestones: Vec<usize>,
        /// Factor.
        gamma: f64,
    },
    /// `η_min + (base − η_min)(1 + cos(π·t/T_max))/2`.
    Cosine {
        /// Base learning rate.
        base: f64,
        /// Half period.
        t_max: usize,
        /// Floor.
        eta_min: f64,
    },
    /// `base · γ^t`.
    Exponential {
        /// Base learning rate.
        base: f64,
        /// Factor.
        gamma: f64,
    },
    /// `base · (1 − min(t, total)/total)^power`.
    Polynomial {
        /// Base learning rate.
        base: f64,
        /// Steps to reach zero.
        total: usize,
        /// Exponent.
        power: f64,
    },
    /// pix2pix/CycleGAN `linear` policy: `base · (1 − max(0, t + epoch_count − n_epochs) / (n_epochs_decay + 1))`.
    LinearDecay {
        /// Base learning rate.
        base: f64,
        /// Epochs at the base rate.
        n_epochs: usize,
        /// Epochs of linear decay.
        n_epochs_decay: usize,
        /// The starting epoch count (pix2pix default 1).
        epoch_count: usize,
    },
}

impl Schedule for TorchSchedule {
    fn lr(&self, t: usize) -> f64 {
        match self {
            TorchSchedule::Step {
                base,
                step_size,
                gamma,
            } => base * gamma.powi((t / step_size.max(&1)) as i32),
            TorchSchedule::MultiStep {
                base,
                milestones,
                gamma,
            } => base * gamma.powi(milestones.iter().filter(|&&m| m <= t).count() as i32),
            TorchSchedule::Cosine {
                base,
                t_max,
                eta_min,
            } => {
                eta_min
                    + (base - eta_min) * (1.0 + (PI * t as f64 / *t_max.max(&1) as f64).cos()) / 2.0
            }
            TorchSchedule::Exponential { base, gamma } => base * gamma.powi(t as i32),
            TorchSchedule::Polynomial { base, total, power } => {
                base * (1.0 - t.min(*total) as f64 / *total.max(&1) as f64).powf(*power)
            }
            TorchSchedule::LinearDecay {
                base,
                n_epochs,
                n_epochs_decay,
                epoch_count,
            } => {
                let over = (t + epoch_count).saturating_sub(*n_epochs) as f64;
                base * (1.0 - over / (*n_epochs_decay as f64 + 1.0))
            }
        }
    }
}
