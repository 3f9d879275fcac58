//! # fathom-models
//!
//! The architectures of the five source documents (GuideDepth, UwDepth, FastDepth, the Dynamic U-Net,
//! Pix2Pix, CycleGAN, SRNet-Trans, …). Filled by the model issues.

pub use fathom_tensor as tensor;
