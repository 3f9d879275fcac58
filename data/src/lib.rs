//! # fathom-data
//!
//! Dataset loaders (KITTI, NYU Depth v2, FLSea, TransCG, AirSim), the synthetic scene generator that is
//! fathom's embedded default data, augmentation and batching. Filled by the data issue.

pub use fathom_tensor as tensor;
