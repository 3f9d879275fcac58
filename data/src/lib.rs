//! # fathom-data
//!
//! Dataset loaders (KITTI, NYU Depth v2, FLSea, TransCG, AirSim), the synthetic scene generator that is
//! fathom's embedded default data, augmentation and batching. Filled by the data issue.
//!
//! [`io`] reads and writes the file formats those datasets use: 8-bit RGB and 16-bit depth PNG,
//! 8-bit RGB and float32 depth TIFF, PFM, sparse-point CSV and `.npy` intrinsics. [`fill`] fills a
//! depth map's holes guided by its RGB image (the NYU toolbox's colorization fill).

#![warn(missing_docs)]

pub use fathom_tensor as tensor;

pub mod augment;
pub mod batch;
pub mod dataset;
pub mod datasets;
pub mod export;
pub mod fill;
pub mod inpaint;
pub mod io;
pub mod loader;
pub mod refine;
pub mod sample;
pub mod synth;
pub mod transcg_prep;
pub mod viz;

pub use batch::Batch;
pub use dataset::{Dataset, Split};
pub use loader::{scan, Loader, LoaderConfig, NonFiniteDepth, SampleTransform, SkippedSample};
pub use sample::{Intrinsics, Sample, SceneMeta};
