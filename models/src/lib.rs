//! # fathom-models
//!
//! The architectures of the five source documents (GuideDepth, UwDepth, FastDepth, the Dynamic U-Net,
//! Pix2Pix, CycleGAN, SRNet-Trans, …). Filled by the model issues.
//!
//! - [`fastdepth`]: FastDepth (MobileNet-v1 encoder, NNConv5 depthwise decoder, additive skips),
//!   trainable through autograd, with PyTorch `state_dict` names;
//!   [`fastdepth_infer`]: its inference engine (BatchNorm folded, activations fused, buffers
//!   reused across calls).

#![warn(missing_docs)]

pub mod fastdepth;
pub mod fastdepth_infer;

pub use fastdepth::FastDepth;
pub use fastdepth_infer::FastDepthInfer;
pub use fathom_tensor as tensor;
