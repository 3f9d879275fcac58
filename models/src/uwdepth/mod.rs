//! UwDepth / UDFNet (Ebner et al., "Metrically scaled monocular depth estimation through sparse
//! priors for underwater robots", ICRA 2024; docs/models/uwdepth.md; uw_depth `depth_estimation/model/model.py`):
//! the teacher of the underwater KD paper (seed 000, Fig. 2(a)).
//!
//! MobileNetV2 encoder → decoder with the sparse prior at every scale → M = cat[decoder, prior]
//! (48×H/2×W/2, the paper's `D^T = 48`) → mViT adaptive bins (80) → metric depth at H/2.

pub mod decoder;
pub mod mobilenet_v2;
pub mod mvit;
pub mod prior;

use fathom_autograd::Var;
use fathom_nn::layers::{Sequential, Softmax};
use fathom_nn::Module;
use fathom_tensor::{Error, Result, Rng, Tensor};

pub use decoder::{CombinedUpsample, UwDecoder};
pub use mobilenet_v2::MobileNetV2;
pub use mvit::{EncoderLayer, MViT, MViTOutput};
pub use prior::{
    parse_prior_csv, prior_from_points, prior_from_sparse_map, select_prior_points, PriorPoint,
};

use crate::kd_blocks::{check_input, conv};

/// The number of bins UwDepth trains and tests with (the class default is 128).
pub const UW_N_BINS: usize = 80;

/// `Encoder`: the torchvision MobileNetV2 under `original_model`.
pub struct UwEncoder {
    /// The full torchvision model, classifier included.
    pub original_model: MobileNetV2,
}

impl Module for UwEncoder {
    fn children(&self, f: &mut dyn FnMut(&str, &dyn Module)) {
        f("original_model", &self.original_model);
    }
}

/// The outputs of [`UwDepth::forward`].
pub struct UwDepthOutput {
    /// Metric depth N×1×h×w (h×w = the size of f[2], H/2×W/2).
    pub depth: Var<f32>,
    /// Bin edges N×(n_bins+1), from 0 to d_max.
    pub bin_edges: Var<f32>,
    /// The mViT input M = cat[decoder(46), prior(2)], N×48×h×w (an alternative KD tap).
    pub mvit_input: Var<f32>,
    /// The range-attention maps R, N×48×h×w (the KD teacher tap F_T, docs/models/kd_student.md).
    pub range_attention_maps: Var<f32>,
}

/// `UDFNet(n_bins, max_depth)`.
pub struct UwDepth {
    /// MobileNetV2 encoder.
    pub encoder: UwEncoder,
    /// Decoder, 46 output channels.
    pub decoder: UwDecoder,
    /// Adaptive-bins head.
    pub mvit: MViT,
    /// `Conv1×1 48→n_bins (bias) · Softmax(dim=1)`.
    pub conv_out: Sequential,
    /// Fixed maximum depth replacing the predicted one (`None` in UwDepth's scripts).
    pub max_depth: Option<f32>,
    /// Number of bins.
    pub n_bins: usize,
}

impl UwDepth {
    /// `UDFNet(n_bins, max_depth=None)` with PyTorch / torchvision initialisation.
    pub fn with_bins(n_bins: usize, rng: &mut Rng) -> Self {
        UwDepth {
            encoder: UwEncoder {
                original_model: MobileNetV2::new(rng),
            },
            decoder: UwDecoder::new(rng),
            mvit: MViT::new(48, n_bins, rng),
            conv_out: Sequential::new()
                .push(conv(48, n_bins, 1, 1, 0, true, rng))
                .push(Softmax(1)),
            max_depth: None,
            n_bins,
        }
    }

    /// UwDepth as trained: 80 bins (15,594,325 parameters).
    pub fn new(rng: &mut Rng) -> Self {
        Self::with_bins(UW_N_BINS, rng)
    }

    /// `UDFNet.forward(rgb, prior_parametrization)`.
    ///
    /// `rgb`: N×3×H×W in [0, 1] (divided by 255, no ImageNet normalisation; 480×640 in UwDepth);
    /// `prior`: N×2×h×w with h×w = ⌈H/2⌉×⌈W/2⌉ (see [`prior`]). The head needs between 49 and
    /// 500 patches of 16×16 in h×w (480×640 gives 300).
    pub fn forward(&self, rgb: &Var<f32>, prior: &Var<f32>) -> Result<UwDepthOutput> {
        let (n, h, w) = check_input("UwDepth", rgb, 3)?;
        let (hh, hw) = (h.div_ceil(2), w.div_ceil(2));
        if prior.shape() != [n, 2, hh, hw] {
            return Err(Error::invalid(
                "UwDepth",
                format!(
                    "the prior must be N×2×⌈H/2⌉×⌈W/2⌉ = {:?} for a {h}×{w} image, got {:?}",
                    [n, 2, hh, hw],
                    prior.shape()
                ),
            ));
        }
        let tokens = (hh / 16) * (hw / 16);
        if !(49..=mvit::MAX_TOKENS).contains(&tokens) {
            return Err(Error::invalid(
                "UwDepth",
                format!(
                    "a {h}×{w} image gives {tokens} mViT patches (16×16 at H/2); 49 to 500 are \
                     needed, e.g. 480×640 (300)"
                ),
            ));
        }
        let features = self.encoder.original_model.feature_list(rgb)?;
        let dec = self.decoder.forward(&features, prior)?;
        let m = Var::concat(&[&dec, prior], 1)?;
        let head = self.mvit.forward(&m)?;
        // Edges = d_max · [0, cumsum(w)]; the cumulative sum as a product with an upper
        // triangular matrix of ones.
        let nb = self.n_bins;
        let mut tri = vec![0f32; nb * nb];
        for i in 0..nb {
            for j in i..nb {
                tri[i * nb + j] = 1.0;
            }
        }
        let cum = head
            .bin_widths_normed
            .matmul(&Var::constant(Tensor::from_vec(tri, &[nb, nb])?))?;
        let edges_normed = Var::concat(&[&Var::constant(Tensor::zeros(&[n, 1])), &cum], 1)?;
        let edges = match self.max_depth {
            None => edges_normed.mul(&head.max_depth)?,
            Some(d) => edges_normed.mul_scalar(d),
        };
        let centres = edges
            .narrow(1, 0, nb)?
            .add(&edges.narrow(1, 1, nb)?)?
            .mul_scalar(0.5);
        let scores = fathom_nn::Forward::forward(&self.conv_out, &head.range_attention_maps)?;
        let depth = scores
            .mul(&centres.reshape(&[n, nb, 1, 1])?)?
            .sum(&[1], true)?;
        Ok(UwDepthOutput {
            depth,
            bin_edges: edges,
            mvit_input: m,
            range_attention_maps: head.range_attention_maps,
        })
    }
}

impl Module for UwDepth {
    fn children(&self, f: &mut dyn FnMut(&str, &dyn Module)) {
        f("encoder", &self.encoder);
        f("decoder", &self.decoder);
        f("mViT", &self.mvit);
        f("conv_out", &self.conv_out);
    }
}
