//! fastai v2's Dynamic U-Net on a torchvision ResNet-34 / ResNet-50 (seed 001; fastai 2.8
//! `vision/models/unet.py` as `create_unet_model(arch, n_out, img_size, pretrained=False, …)`
//! builds it; docs/models/unet.md has the layer table and the parameter counts).
//!
//! `layers.0` is the ResNet body (`create_body(…, cut=-2)`, torchvision names under it), then
//! `layers.1` BatchNorm and `layers.2` ReLU on the deepest features, `layers.3` the middle convs
//! (`C → 2C → C`), one [`UnetBlock`] per encoder stage where the spatial size changes (the
//! "hooks", deepest first; self-attention in the third-last), a last [`PixelShuffleIcnr`] back
//! to the input's scale, `ResizeToOrig` (nearest, when the size still differs), `last_cross`
//! (the input concatenated, a [`ResBlock`]), the 1×1 head and optionally `SigmoidRange`. The
//! indices are fastai's (`layers.4` … `layers.12` for the default options), so a fastai
//! `state_dict` converted to safetensors loads strictly.

pub mod blocks;

use fathom_autograd::Var;
use fathom_nn::layers::BatchNorm2d;
use fathom_nn::{Forward, Module};
use fathom_tensor::{Error, Result, Rng};

pub use blocks::{ConvLayer, PixelShuffleIcnr, ResBlock, UnetBlock, UnetBlockOptions, UnetNorm};

use crate::resnet::{ResNet, ResNetDepth, ResNetFeatures};
use blocks::{fastai_batch_norm, resize_nearest};

/// The options of `create_unet_model` that seed 001 uses (fastai's defaults in `Default`).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct UnetOptions {
    /// Output channels (`n_out`).
    pub n_out: usize,
    /// Blur after each pixel shuffle (`blur`, default false).
    pub blur: bool,
    /// Blur in the last block too when `blur` is on (`blur_final`, default true).
    pub blur_final: bool,
    /// Self-attention after the third-last block's convs (`self_attention`, default false).
    pub self_attention: bool,
    /// `SigmoidRange(lo, hi)` on the output (`y_range`, default none).
    pub y_range: Option<(f32, f32)>,
    /// Concatenate the input and run a `ResBlock` before the head (`last_cross`, default true).
    pub last_cross: bool,
    /// The decoder convs' `norm_type` (default none).
    pub norm: UnetNorm,
}

impl Default for UnetOptions {
    fn default() -> Self {
        UnetOptions {
            n_out: 1,
            blur: false,
            blur_final: true,
            self_attention: false,
            y_range: None,
            last_cross: true,
            norm: UnetNorm::None,
        }
    }
}

/// Which encoder output a [`UnetBlock`] takes as its skip (fastai's hook on `encoder[i]`).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Skip {
    /// `encoder[2]`, the stem's ReLU (64 channels, H/2).
    Stem,
    /// `encoder[4 + k]`, the output of `layer{k+1}` (k = 0, 1, 2).
    Layer(usize),
}

impl Skip {
    fn pick(self, f: &ResNetFeatures) -> &Var<f32> {
        match self {
            Skip::Stem => &f.stem,
            Skip::Layer(k) => &f.layers[k],
        }
    }

    fn channels(self, depth: ResNetDepth) -> usize {
        match self {
            Skip::Stem => 64,
            Skip::Layer(k) => (64 << k) * depth.expansion(),
        }
    }
}

/// The encoder children whose output size differs from the next child's, deepest first, for
/// an `h × w` input (fastai's `_get_sz_change_idxs` on `model_sizes`, which compares widths
/// only). The body's children are conv1, bn1, relu, maxpool, layer1…layer4; each stride-2
/// step maps a width `w` to `⌈w/2⌉`, so only relu (index 2) and layer1–layer3 (4–6) can change.
pub fn skips_for(w: usize) -> Vec<Skip> {
    let half = |v: usize| v.div_ceil(2);
    let c1 = half(w);
    let c2 = half(c1);
    let c3 = half(c2);
    let c4 = half(c3);
    let c5 = half(c4);
    // Widths after conv1, bn1, relu, maxpool, layer1, layer2, layer3, layer4.
    let widths = [c1, c1, c1, c2, c2, c3, c4, c5];
    let mut skips: Vec<Skip> = (0..7)
        .filter(|&i| widths[i] != widths[i + 1])
        .map(|i| match i {
            2 => Skip::Stem,
            i => Skip::Layer(i - 4),
        })
        .collect();
    skips.reverse();
    skips
}

/// fastai's body naming of a ResNet: children `0` (conv1), `1` (bn1), `4`…`7` (layer1…layer4).
struct FastaiBody<'a>(&'a ResNet);

impl Module for FastaiBody<'_> {
    fn children(&self, f: &mut dyn FnMut(&str, &dyn Module)) {
        f("0", &self.0.conv1);
        f("1", &self.0.bn1);
        for (i, l) in self.0.layers.iter().enumerate() {
            f(&(4 + i).to_string(), l);
        }
    }
}

/// The Dynamic U-Net (see the module documentation).
pub struct DynamicUnet {
    /// `layers.0`: the ResNet body.
    pub encoder: ResNet,
    /// `layers.1`: fastai's BatchNorm on the deepest features.
    pub bn: BatchNorm2d,
    /// `layers.3.0`, `layers.3.1`: 3×3 convs C → 2C → C, each with a ReLU.
    pub middle: [ConvLayer; 2],
    /// `layers.4…`: the blocks, deepest first, with the skip each takes.
    pub blocks: Vec<(UnetBlock, Skip)>,
    /// The last pixel shuffle (the stem halves the input; fastai adds it when the input size
    /// differs from conv1's output size).
    pub shuffle: Option<PixelShuffleIcnr>,
    /// The `last_cross` block on cat[decoder, input].
    pub res_block: Option<ResBlock>,
    /// The 1×1 head, no activation.
    pub head: ConvLayer,
    /// The options it was built with.
    pub options: UnetOptions,
}

impl DynamicUnet {
    /// `create_unet_model(resnet34 | resnet50, n_out, img_size = (h, w), pretrained=False, …)`:
    /// the hooks from the encoder's sizes at `img_size`, fastai's initialisation (torchvision's
    /// in the encoder). Any input size runs through it afterwards, as in fastai.
    pub fn new(
        depth: ResNetDepth,
        img_size: (usize, usize),
        options: UnetOptions,
        rng: &mut Rng,
    ) -> Result<Self> {
        let (h, w) = img_size;
        let skips = skips_for(w);
        if h == 0 || w == 0 || skips.len() < 3 && options.self_attention || options.n_out == 0 {
            return Err(Error::invalid(
                "DynamicUnet",
                format!(
                    "cannot build for img_size {h}×{w} with n_out {} (self-attention needs three \
                     size changes in the encoder)",
                    options.n_out
                ),
            ));
        }
        let norm = options.norm;
        let encoder = ResNet::body(depth, rng);
        let ni = depth.out_channels();
        let middle = [
            ConvLayer::new(ni, ni * 2, 3, true, norm, rng),
            ConvLayer::new(ni * 2, ni, 3, true, norm, rng),
        ];
        let mut c = ni;
        let mut blocks = Vec::with_capacity(skips.len());
        for (i, &skip) in skips.iter().enumerate() {
            let not_final = i != skips.len() - 1;
            let o = UnetBlockOptions {
                final_div: not_final,
                blur: options.blur && (not_final || options.blur_final),
                self_attention: options.self_attention && i + 3 == skips.len(),
                norm,
            };
            let block = UnetBlock::new(c, skip.channels(depth), o, rng)?;
            c = block.out_channels();
            blocks.push((block, skip));
        }
        let conv1_size = (h.div_ceil(2), w.div_ceil(2));
        let shuffle = (conv1_size != (h, w))
            .then(|| PixelShuffleIcnr::new(c, c, false, norm, rng))
            .transpose()?;
        let res_block = options.last_cross.then(|| ResBlock::new(c + 3, norm, rng));
        if options.last_cross {
            c += 3;
        }
        let head = ConvLayer::new(c, options.n_out, 1, false, norm, rng);
        for m in &middle {
            m.init_kaiming_normal(rng);
        }
        Ok(DynamicUnet {
            encoder,
            bn: fastai_batch_norm(ni),
            middle,
            blocks,
            shuffle,
            res_block,
            head,
            options,
        })
    }

    /// The ResNet depth of the encoder.
    pub fn depth(&self) -> ResNetDepth {
        self.encoder.depth
    }

    /// fastai's layer group (0, 1 or 2) of the parameter or buffer `name` of a ResNet U-Net
    /// (`_resnet_split`: `m[0][:6]`, `m[0][6:]`, `m[1:]`): conv1 … layer2, then layer3 and
    /// layer4, then the whole decoder. Discriminative learning rates and `freeze` work on these.
    pub fn layer_group(name: &str) -> usize {
        match name.strip_prefix("layers.0.") {
            Some(rest) => match rest.split('.').next().and_then(|c| c.parse::<usize>().ok()) {
                Some(child) if child < 6 => 0,
                _ => 1,
            },
            None => 2,
        }
    }
}

impl Module for DynamicUnet {
    fn children(&self, f: &mut dyn FnMut(&str, &dyn Module)) {
        f("layers.0", &FastaiBody(&self.encoder));
        f("layers.1", &self.bn);
        f("layers.3.0", &self.middle[0]);
        f("layers.3.1", &self.middle[1]);
        let mut i = 4;
        for (b, _) in &self.blocks {
            f(&format!("layers.{i}"), b);
            i += 1;
        }
        if let Some(s) = &self.shuffle {
            f(&format!("layers.{i}"), s);
            i += 1;
        }
        // ResizeToOrig, then MergeLayer when last_cross: no parameters.
        i += 1;
        if let Some(r) = &self.res_block {
            f(&format!("layers.{}", i + 1), r);
            i += 2;
        }
        f(&format!("layers.{i}"), &self.head);
    }
}

impl Forward for DynamicUnet {
    /// N × 3 × H × W (normalised as the encoder expects) → N × n_out × H × W.
    fn forward(&self, x: &Var<f32>) -> Result<Var<f32>> {
        let f = self.encoder.features(x)?;
        let (h, w) = (x.shape()[2], x.shape()[3]);
        let mut y = self.bn.forward(&f.layers[3])?.relu();
        y = self.middle[1].forward(&self.middle[0].forward(&y)?)?;
        for (block, skip) in &self.blocks {
            y = block.forward(&y, skip.pick(&f))?;
        }
        if let Some(s) = &self.shuffle {
            y = s.forward(&y)?;
        }
        y = resize_nearest(&y, h, w)?;
        if let Some(r) = &self.res_block {
            y = r.forward(&Var::concat(&[&y, x], 1)?)?;
        }
        y = self.head.forward(&y)?;
        Ok(match self.options.y_range {
            Some((lo, hi)) => y.sigmoid().mul_scalar(hi - lo).add_scalar(lo),
            None => y,
        })
    }
}
