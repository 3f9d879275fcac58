//! Eigen et al.'s multi-scale deep network (NIPS 2014), seed 002's baseline: a coarse network
//! that sees the whole image through fully connected layers, and a fine network that refines the
//! coarse prediction with the image at a quarter of its resolution. Layer table, sizes and our
//! choices where the paper is silent: docs/models/multiscale.md. The output is log-depth.
//!
//! State names are the paper's layer names (`coarse1` … `coarse7`, `fine1` … `fine3`; our choice:
//! the original implementation is not public).

use fathom_autograd::Var;
use fathom_nn::layers::{Conv2d, Dropout, Linear};
use fathom_nn::{Forward, Module};
use fathom_tensor::ops::nn::{Conv2dOptions, Pool2dOptions};
use fathom_tensor::{ensure, Result, Rng};

/// The sizes that follow from an input of `h × w`.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct MultiScaleGeometry {
    /// The input.
    pub input: (usize, usize),
    /// The output (the fine network's resolution, the coarse network's reshaped FC output).
    pub output: (usize, usize),
    /// The coarse network's last feature map (its FC input is 256 × this).
    pub coarse5: (usize, usize),
}

impl MultiScaleGeometry {
    /// The geometry of an `h × w` input; 228 × 304 (the paper's NYU crop) gives a 55 × 74
    /// output and a 6 × 8 `coarse5`. An error when the input is too small for the network.
    pub fn new(h: usize, w: usize) -> Result<Self> {
        ensure!(
            h >= 64 && w >= 64,
            "MultiScaleNet",
            "input {h}×{w}: both sides must be at least 64 (the coarse path pools five times)"
        );
        // A window of k at stride s without padding: convs and poolings alike.
        let window = |n: usize, k: usize, s: usize| (n - k) / s + 1;
        // coarse1: conv 11×11 stride 4, no padding, then 2×2 pooling; coarse2: 5×5 same, pool 2;
        // coarse3–5: 3×3 same, then a 3×3 stride-2 pool.
        let coarse = |n| window(window(window(window(n, 11, 4), 2, 2), 2, 2), 3, 2);
        // fine1: conv 9×9 stride 2, no padding, then 2×2 pooling.
        let fine = |n| window(window(n, 9, 2), 2, 2);
        Ok(MultiScaleGeometry {
            input: (h, w),
            output: (fine(h), fine(w)),
            coarse5: (coarse(h), coarse(w)),
        })
    }
}

/// Eigen et al.'s coarse + fine network. `forward` is the fine network's output (log-depth,
/// `N×1×oh×ow`, [`MultiScaleGeometry::output`]); [`MultiScaleNet::forward_coarse`] the coarse
/// network's alone.
pub struct MultiScaleNet {
    /// 11×11 stride 4, 96 channels.
    pub coarse1: Conv2d,
    /// 5×5, 256.
    pub coarse2: Conv2d,
    /// 3×3, 384.
    pub coarse3: Conv2d,
    /// 3×3, 384.
    pub coarse4: Conv2d,
    /// 3×3, 256.
    pub coarse5: Conv2d,
    /// Fully connected, 4096, ReLU, dropout 0.5.
    pub coarse6: Linear,
    /// Fully connected to `oh · ow`, linear: the coarse depth map.
    pub coarse7: Linear,
    /// 9×9 stride 2, 63 channels (the coarse map makes the 64th).
    pub fine1: Conv2d,
    /// 5×5, 64.
    pub fine2: Conv2d,
    /// 5×5, 1, linear: the refined log-depth.
    pub fine3: Conv2d,
    coarse_dropout: Dropout,
    fine_dropout: Option<Dropout>,
    geometry: MultiScaleGeometry,
}

impl MultiScaleNet {
    /// The network for `h × w` inputs, PyTorch's default initialisation; `fine_dropout` adds
    /// dropout 0.5 after `fine1` and `fine2` (seed 002's variant).
    pub fn new(h: usize, w: usize, fine_dropout: bool, rng: &mut Rng) -> Result<Self> {
        let g = MultiScaleGeometry::new(h, w)?;
        let conv = |ci, co, k, s: usize, p: usize, rng: &mut Rng| {
            Conv2d::new(
                ci,
                co,
                k,
                Conv2dOptions::new().stride(s).padding(p),
                true,
                rng,
            )
        };
        let (oh, ow) = g.output;
        let fc_in = 256 * g.coarse5.0 * g.coarse5.1;
        Ok(MultiScaleNet {
            coarse1: conv(3, 96, 11, 4, 0, rng),
            coarse2: conv(96, 256, 5, 1, 2, rng),
            coarse3: conv(256, 384, 3, 1, 1, rng),
            coarse4: conv(384, 384, 3, 1, 1, rng),
            coarse5: conv(384, 256, 3, 1, 1, rng),
            coarse6: Linear::new(fc_in, 4096, true, rng),
            coarse7: Linear::new(4096, oh * ow, true, rng),
            fine1: conv(3, 63, 9, 2, 0, rng),
            fine2: conv(64, 64, 5, 1, 2, rng),
            fine3: conv(64, 1, 5, 1, 2, rng),
            coarse_dropout: Dropout::new(0.5, rng.next_u64()),
            fine_dropout: fine_dropout.then(|| Dropout::new(0.5, rng.next_u64())),
            geometry: g,
        })
    }

    /// The sizes this network was built for.
    pub fn geometry(&self) -> MultiScaleGeometry {
        self.geometry
    }

    fn check(&self, x: &Var<f32>) -> Result<()> {
        let s = x.shape();
        let (h, w) = self.geometry.input;
        ensure!(
            s.len() == 4 && s[1] == 3 && (s[2], s[3]) == (h, w),
            "MultiScaleNet",
            "input must be N×3×{h}×{w} (the size the fully connected layers were built for), got {s:?}"
        );
        Ok(())
    }

    /// The coarse network: the global depth map, `N×1×oh×ow`.
    pub fn forward_coarse(&self, x: &Var<f32>) -> Result<Var<f32>> {
        self.check(x)?;
        let pool2 = Pool2dOptions::new(2);
        let h = self.coarse1.forward(x)?.relu().max_pool2d(&pool2)?;
        let h = self.coarse2.forward(&h)?.relu().max_pool2d(&pool2)?;
        let h = self.coarse3.forward(&h)?.relu();
        let h = self.coarse4.forward(&h)?.relu();
        let h = self.coarse5.forward(&h)?.relu();
        let h = h.max_pool2d(&Pool2dOptions::new(3).stride(2))?;
        let n = x.shape()[0];
        let features: usize = h.shape()[1..].iter().product();
        let h = h.reshape(&[n, features])?;
        let h = self
            .coarse_dropout
            .forward(&self.coarse6.forward(&h)?.relu())?;
        let (oh, ow) = self.geometry.output;
        self.coarse7.forward(&h)?.reshape(&[n, 1, oh, ow])
    }

    /// The fine network on the image and a coarse map (its output, detached or not).
    pub fn forward_fine(&self, x: &Var<f32>, coarse: &Var<f32>) -> Result<Var<f32>> {
        self.check(x)?;
        let drop = |v: Var<f32>| match &self.fine_dropout {
            Some(d) => d.forward(&v),
            None => Ok(v),
        };
        let f = self
            .fine1
            .forward(x)?
            .relu()
            .max_pool2d(&Pool2dOptions::new(2))?;
        let f = drop(f)?;
        let f = Var::concat(&[&f, coarse], 1)?;
        let f = drop(self.fine2.forward(&f)?.relu())?;
        self.fine3.forward(&f)
    }
}

impl Module for MultiScaleNet {
    fn children(&self, f: &mut dyn FnMut(&str, &dyn Module)) {
        f("coarse1", &self.coarse1);
        f("coarse2", &self.coarse2);
        f("coarse3", &self.coarse3);
        f("coarse4", &self.coarse4);
        f("coarse5", &self.coarse5);
        f("coarse6", &self.coarse6);
        f("coarse_dropout", &self.coarse_dropout);
        f("coarse7", &self.coarse7);
        f("fine1", &self.fine1);
        if let Some(d) = &self.fine_dropout {
            f("fine_dropout", d);
        }
        f("fine2", &self.fine2);
        f("fine3", &self.fine3);
    }
}

impl Forward for MultiScaleNet {
    /// The refined log-depth: the fine network on the image and the coarse map.
    fn forward(&self, x: &Var<f32>) -> Result<Var<f32>> {
        let coarse = self.forward_coarse(x)?;
        self.forward_fine(x, &coarse)
    }
}
