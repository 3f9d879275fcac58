//! The trainer: one training loop for every model ([`fit`]), its configuration ([`TrainConfig`]),
//! the run folder it writes ([`RunDir`]), evaluation against ground truth and the constant-depth
//! baseline ([`evaluate`], [`constant_baseline`]), progress reporting and the curve plot.

mod checkpointed;
pub mod config;
pub mod evaluate;
pub mod plot;
pub mod report;
pub mod run_dir;
mod schedule;
mod setup;
pub mod task;
pub mod trainer;

pub use config::{CycleConfig, NanPolicy, OptimizerKind, ScheduleKind, TrainConfig};
pub use evaluate::{
    constant_baseline, depth_stats, evaluate, evaluate_each, DepthStats, Evaluation,
};
pub use report::{OutputMode, Reporter};
pub use run_dir::{MetricRow, RunDir};
pub use setup::optimizer_for;
pub use task::{LossOutput, StepOutcome, Task};
pub use trainer::{fit, install_stop_handler, FitOptions, FitOutcome, FitStatus, TrainData};
