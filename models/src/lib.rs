//! # fathom-models
//!
//! The architectures of the five source documents (GuideDepth, UwDepth, FastDepth, the Dynamic U-Net,
//! Pix2Pix, CycleGAN, SRNet-Trans, …). Filled by the model issues.
//!
//! The lightweight underwater knowledge-distillation paper (seed 000): [`ddrnet23_slim`],
//! [`guidedepth`] (student backbone), [`uwdepth`] (teacher) and [`kd_student`] (GTM + GLFM).

#![warn(missing_docs)]

pub use fathom_tensor as tensor;

pub mod ddrnet23_slim;
pub mod guidedepth;
pub mod kd_blocks;
pub mod kd_student;
pub mod uwdepth;
