//! # fathom-nn
//!
//! The toolbox models are built from, matching PyTorch (and fastai where the seeds use it):
//! - [`Module`]: named parameters, buffers and counters following PyTorch's `state_dict` names,
//!   train/eval mode, freezing; [`layers`] named after their PyTorch counterparts; [`init`]ialisers.
//! - [`loss`]: masked depth losses (SILog, RMSE, BerHu, …), MAE-KD, SSIM, smoothness, cGAN, chamfer.
//! - [`metrics`]: the benchmark depth metrics with caps, crops and both averaging protocols.
//! - [`optim`]: SGD, Adam, AdamW, fastai's Adam, parameter groups, clipping, the LR finder;
//!   [`schedule`]: one-cycle and PyTorch's schedules.
//! - [`checkpoint`]: weights in safetensors (strict/non-strict); [`train_state`]: exact resume.

#![warn(missing_docs)]

pub mod checkpoint;
pub mod init;
pub mod layers;
pub mod loss;
pub mod metrics;
pub mod module;
pub mod optim;
pub mod param;
pub mod schedule;
pub mod train_state;

pub use fathom_tensor as tensor;
pub use module::{
    named_parameters, parameter_count, set_trainable, training_modes, walk, Entry, Forward, Module,
};
pub use param::{Buffer, Counter, Param, RngState};
