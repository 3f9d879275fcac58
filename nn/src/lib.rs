//! # fathom-nn
//!
//! The toolbox models are built from. So far: [`Module`] (named parameters, buffers and counters
//! following PyTorch's `state_dict` names, train/eval mode, freezing), the first layers
//! ([`layers`]), PyTorch's initialisers ([`init`]) and safetensors checkpoints ([`checkpoint`]).
//! Losses, metrics, optimizers and schedules arrive with the nn issue.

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
pub use module::{named_parameters, parameter_count, set_trainable, Entry, Forward, Module};
pub use param::{Buffer, Counter, Param, RngState};
