//! Runs from configuration files: the TOML schema ([`ExperimentConfig`]), building the data
//! ([`data`]), the model registry ([`zoo`]) and a whole training run ([`train_run`]). The CLI and
//! the example binaries are thin layers over this module.

pub mod aligned;
pub mod config;
pub mod cyclegan_task;
pub mod data;
pub mod dfnet_task;
pub mod gan_common;
pub mod guidedepth_task;
pub mod image_pool;
pub mod kd_recipe;
pub mod kd_tasks;
pub mod midas_task;
pub mod multiscale_task;
pub mod pix2pix_task;
pub mod post_processed;
pub mod refined;
pub mod run;
pub mod srnet_task;
pub mod style_transfer_task;
pub mod transcg_table;
pub mod uav_eval;
pub mod unet_task;
pub mod zoo;

pub use config::{DataConfig, ExperimentConfig, ModelConfig, OutputConfig};
pub use run::{
    evaluate_run, evaluate_weights, metrics_table, read_summary, run_completed, train_run,
    write_panel, RunEvaluation, RunSummary,
};
pub use zoo::{build_task, task_for_benchmark, task_for_model, MODELS};
