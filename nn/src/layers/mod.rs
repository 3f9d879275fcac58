//! Layers, each in a small file and named after its PyTorch counterpart; state names follow the
//! PyTorch module's `state_dict`.

pub mod activation;
pub mod attention;
pub mod batch_norm;
pub mod conv;
pub mod conv_bn;
pub mod dropout;
pub mod linear;
pub mod misc;
pub mod norm;
pub mod self_attention;
pub mod sequential;
pub mod shape;
pub mod spectral_norm;
pub mod weight_norm;

pub use activation::{activate, Activation, Softmax};
pub use attention::{MultiheadAttention, TransformerEncoderLayer};
pub use batch_norm::{unfused, BatchNorm1d, BatchNorm2d};
pub use conv::Conv2d;
pub use conv_bn::conv_bn_act;
pub use dropout::Dropout;
pub use linear::Linear;
pub use misc::{ConvTranspose2d, GatedConv2d, PRelu, SpectralGatedConv2d, SqueezeExcitation};
pub use norm::{GroupNorm, InstanceNorm2d, LayerNorm};
pub use self_attention::SelfAttention;
pub use sequential::Sequential;
pub use shape::Spatial;
pub use spectral_norm::{SpectralNorm, SpectralNormConv1d, SpectralNormConv2d};
pub use weight_norm::WeightNormConv2d;
