//! # fathom-nn
//!
//! Layers, initialisers, losses, metrics, optimizers, schedules and checkpoints. Filled by the nn issue.

pub use fathom_tensor as tensor;
