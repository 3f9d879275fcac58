//! # fathom-models
//!
//! The architectures of the five source documents (GuideDepth, UwDepth, FastDepth, the Dynamic U-Net,
//! Pix2Pix, CycleGAN, SRNet-Trans, …). Filled by the model issues.
//!
//! - [`fastdepth`]: FastDepth (MobileNet-v1 encoder, NNConv5 depthwise decoder, additive skips),
//!   trainable through autograd, with PyTorch `state_dict` names. Every model runs inference
//!   (evaluation mode under `no_grad`) with its BatchNorms folded into the convs before them and
//!   the activations in the conv epilogues (`fathom_nn::layers::conv_bn_act`).
//!
//! The lightweight underwater knowledge-distillation paper (seed 000): [`ddrnet23_slim`],
//! [`guidedepth`] (student backbone), [`uwdepth`] (teacher) and [`kd_student`] (GTM + GLFM).
//! State names equal the original PyTorch `state_dict` keys, so checkpoints converted with
//! `tools/convert_pth.py` load strictly through `fathom_nn::checkpoint::load`.
//!
//! | model | constructor | forward | output |
//! |---|---|---|---|
//! | GuideDepth / -S | `GuideDepth::new`, `GuideDepth::small` | `Forward::forward(x)` | N×1×H×W inverse depth D/d |
//! | UwDepth (80 bins) | `UwDepth::new` | `forward(rgb, prior)` | depth N×1×H/2×W/2 (m), bin edges, M, R |
//! | KD student | `KdStudent::new(KdVariant)` | `Forward::forward(x)`, `forward_all(x)` | N×1×H×W metres (+ M_l, M_g, M_f, F_S) |
//! | ResNet-34 / -50 (seed 001's encoders) | `ResNet::new(ResNetDepth, classes)`, `ResNet::body` | `Forward::forward(x)`, `features(x)` | N×classes logits (+ the stem and the four stages) |
//! | Dynamic U-Net (seed 001, fastai's) | `DynamicUnet::new(ResNetDepth, img_size, UnetOptions)` | `Forward::forward(x)` | N×n_out×H×W |
//! | Pix2Pix `unet_256` generator, PatchGAN (seed 002) | `UnetGenerator::unet_256`, `NLayerDiscriminator::patch_gan` | `Forward::forward(x)` | N×out×H×W in (−1, 1); N×1×(H/8−2)×(W/8−2) logits |
//! | CycleGAN `resnet_9blocks` generator (seed 002) | `ResnetGenerator::resnet_9blocks` | `Forward::forward(x)` | N×out×H×W in (−1, 1) |
//! | MiDaS v2.1 small (seed 003's comparison) | `MidasSmall::new` | `Forward::forward(x)` | N×1×H×W relative inverse depth |
//! | DFNet (TransCG's baseline, seed 004's comparison) | `DfNet::new` | `Forward::forward(x)` on cat(RGB, depth) | N×1×H×W depth |
//! | SRNet-Trans (seed 004) | `SrnetTrans::new(SrnetTransConfig)` | `forward(rgb, sparse, rays)` | N×1×H×W depth per stage and fused, confidences |
//! | Eigen et al.'s multi-scale network (seed 002) | `MultiScaleNet::new(h, w, fine_dropout)` | `Forward::forward(x)`, `forward_coarse(x)` | N×1×(H/4)×(W/4)-ish log-depth (`MultiScaleGeometry`) |

#![warn(missing_docs)]

pub mod fastdepth;

pub use fastdepth::FastDepth;
pub use fathom_tensor as tensor;

pub mod cyclegan;
pub mod ddrnet23_slim;
pub mod dfnet;
pub mod guidedepth;
pub mod kd_blocks;
pub mod kd_student;
pub mod midas_small;
pub mod multiscale;
pub mod pix2pix;
pub mod resnet;
pub mod srnet_trans;
pub mod style_transfer;
pub mod unet;
pub mod uwdepth;
