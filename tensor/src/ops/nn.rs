//! Tensor methods over the NCHW kernels of [`crate::kernels`]: convolution, transposed convolution,
//! pooling, interpolation, pixel shuffle and batch normalisation.
//!
//! These validate ranks and channel counts (naming the tensors and shapes in errors) and build the
//! kernels' geometry structs; the autograd crate calls the same kernels for the backward passes.

use crate::kernels::batch_norm;
use crate::kernels::conv::{self, Activation, Conv2dGeometry, ConvTranspose2dGeometry};
use crate::kernels::interp::{self, InterpGeometry};
use crate::kernels::pixel_shuffle::{self, PixelShuffleGeometry};
use crate::kernels::pool::{self, AdaptivePool2dGeometry, Pool2dGeometry};
use crate::{ensure, Float, Result, Tensor};

/// Parameters of [`Tensor::conv2d`] (PyTorch's defaults: stride 1, padding 0, dilation 1, groups 1).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Conv2dOptions {
    /// Stride (vertical, horizontal).
    pub stride: (usize, usize),
    /// Zero padding `[top, bottom, left, right]`.
    pub padding: [usize; 4],
    /// Dilation (vertical, horizontal).
    pub dilation: (usize, usize),
    /// Groups.
    pub groups: usize,
}

impl Default for Conv2dOptions {
    fn default() -> Self {
        Conv2dOptions {
            stride: (1, 1),
            padding: [0; 4],
            dilation: (1, 1),
            groups: 1,
        }
    }
}

impl Conv2dOptions {
    /// PyTorch's defaults.
    pub fn new() -> Self {
        Self::default()
    }
    /// The same stride in both directions.
    pub fn stride(mut self, s: usize) -> Self {
        self.stride = (s, s);
        self
    }
    /// The same padding on all four sides.
    pub fn padding(mut self, p: usize) -> Self {
        self.padding = [p; 4];
        self
    }
    /// Padding `(vertical, horizontal)`, symmetric.
    pub fn padding2(mut self, ph: usize, pw: usize) -> Self {
        self.padding = [ph, ph, pw, pw];
        self
    }
    /// Asymmetric padding `[top, bottom, left, right]`.
    pub fn padding_asym(mut self, p: [usize; 4]) -> Self {
        self.padding = p;
        self
    }
    /// The same dilation in both directions.
    pub fn dilation(mut self, d: usize) -> Self {
        self.dilation = (d, d);
        self
    }
    /// Groups (`groups = C_in` for a depthwise convolution).
    pub fn groups(mut self, g: usize) -> Self {
        self.groups = g;
        self
    }
}

/// Parameters of [`Tensor::conv_transpose2d`].
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct ConvTranspose2dOptions {
    /// Stride (vertical, horizontal).
    pub stride: (usize, usize),
    /// Padding `[top, bottom, left, right]`, the same on both sides of each axis (as PyTorch's
    /// `(ph, pw)`).
    pub padding: [usize; 4],
    /// Output padding (vertical, horizontal).
    pub output_padding: (usize, usize),
    /// Dilation (vertical, horizontal).
    pub dilation: (usize, usize),
    /// Groups.
    pub groups: usize,
}

impl Default for ConvTranspose2dOptions {
    fn default() -> Self {
        ConvTranspose2dOptions {
            stride: (1, 1),
            padding: [0, 0, 0, 0],
            output_padding: (0, 0),
            dilation: (1, 1),
            groups: 1,
        }
    }
}

impl ConvTranspose2dOptions {
    /// PyTorch's defaults.
    pub fn new() -> Self {
        Self::default()
    }
    /// The same stride in both directions.
    pub fn stride(mut self, s: usize) -> Self {
        self.stride = (s, s);
        self
    }
    /// The same padding on every side.
    pub fn padding(mut self, p: usize) -> Self {
        self.padding = [p; 4];
        self
    }
    /// Padding `ph` above and below, `pw` left and right.
    pub fn padding2(mut self, ph: usize, pw: usize) -> Self {
        self.padding = [ph, ph, pw, pw];
        self
    }
    /// The same output padding in both directions.
    pub fn output_padding(mut self, p: usize) -> Self {
        self.output_padding = (p, p);
        self
    }
    /// The same dilation in both directions.
    pub fn dilation(mut self, d: usize) -> Self {
        self.dilation = (d, d);
        self
    }
    /// Groups.
    pub fn groups(mut self, g: usize) -> Self {
        self.groups = g;
        self
    }
}

/// Parameters of the pooling methods. The stride defaults to the kernel size, as in PyTorch.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Pool2dOptions {
    /// Kernel (height, width).
    pub kernel: (usize, usize),
    /// Stride (height, width); `None` means the kernel size.
    pub stride: Option<(usize, usize)>,
    /// Zero padding `[top, bottom, left, right]`, the same on both sides of each axis (as
    /// PyTorch's `(ph, pw)`).
    pub padding: [usize; 4],
    /// Dilation (max pooling only).
    pub dilation: (usize, usize),
    /// Round output sizes up.
    pub ceil_mode: bool,
}

impl Pool2dOptions {
    /// A square `k × k` window with PyTorch's defaults.
    pub fn new(k: usize) -> Self {
        Pool2dOptions {
            kernel: (k, k),
            stride: None,
            padding: [0, 0, 0, 0],
            dilation: (1, 1),
            ceil_mode: false,
        }
    }
    /// The same stride in both directions.
    pub fn stride(mut self, s: usize) -> Self {
        self.stride = Some((s, s));
        self
    }
    /// The same padding on every side.
    pub fn padding(mut self, p: usize) -> Self {
        self.padding = [p; 4];
        self
    }
    /// Padding `ph` above and below, `pw` left and right.
    pub fn padding2(mut self, ph: usize, pw: usize) -> Self {
        self.padding = [ph, ph, pw, pw];
        self
    }
    /// The same dilation in both directions.
    pub fn dilation(mut self, d: usize) -> Self {
        self.dilation = (d, d);
        self
    }
    /// Sets `ceil_mode`.
    pub fn ceil_mode(mut self, c: bool) -> Self {
        self.ceil_mode = c;
        self
    }
}

/// How [`Tensor::interpolate`] resamples.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum InterpMode {
    /// PyTorch `mode='nearest'`.
    Nearest,
    /// PyTorch `mode='bilinear'` with the given `align_corners`.
    Bilinear {
        /// Map corner pixel centres onto each other.
        align_corners: bool,
    },
}

/// The target of [`Tensor::interpolate`]: an output size or scale factors.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum InterpTarget {
    /// `size=(h, w)`.
    Size(usize, usize),
    /// `scale_factor=(sh, sw)` (with `recompute_scale_factor` unset).
    Scale(f64, f64),
}

/// Checks `x` is N×C×H×W and returns its dims.
pub fn nchw<T: Float>(op: &'static str, name: &str, x: &Tensor<T>) -> Result<[usize; 4]> {
    ensure!(
        x.ndim() == 4,
        op,
        "{name} must be 4-D (N, C, H, W), got shape {:?}",
        x.shape()
    );
    let s = x.shape();
    Ok([s[0], s[1], s[2], s[3]])
}

impl<T: Float> Tensor<T> {
    /// The kernel geometry of `self.conv2d(w, …)`, after checking ranks and channel counts.
    pub fn conv2d_geometry(&self, w: &Tensor<T>, o: &Conv2dOptions) -> Result<Conv2dGeometry> {
        let [n, c_in, h, wd] = nchw("conv2d", "input", self)?;
        let [c_out, cpg, kh, kw] = nchw("conv2d", "weight", w)?;
        ensure!(o.groups >= 1, "conv2d", "groups must be >= 1");
        ensure!(
            cpg * o.groups == c_in,
            "conv2d",
            "input of shape {:?} has {c_in} channels but weight of shape {:?} with groups {} expects {}",
            self.shape(),
            w.shape(),
            o.groups,
            cpg * o.groups
        );
        let g = Conv2dGeometry {
            n,
            c_in,
            h,
            w: wd,
            c_out,
            kh,
            kw,
            stride: o.stride,
            padding: o.padding,
            dilation: o.dilation,
            groups: o.groups,
        };
        g.validate()?;
        Ok(g)
    }

    /// 2-D convolution (`F.conv2d`): input N×C_in×H×W, weight C_out×(C_in/groups)×kh×kw, bias C_out.
    pub fn conv2d(
        &self,
        w: &Tensor<T>,
        bias: Option<&Tensor<T>>,
        o: &Conv2dOptions,
    ) -> Result<Tensor<T>> {
        self.conv2d_fused(w, bias, o, Activation::None)
    }

    /// [`Tensor::conv2d`] with a ReLU/ReLU6 fused into the output epilogue (inference).
    pub fn conv2d_fused(
        &self,
        w: &Tensor<T>,
        bias: Option<&Tensor<T>>,
        o: &Conv2dOptions,
        act: Activation,
    ) -> Result<Tensor<T>> {
        let g = self.conv2d_geometry(w, o)?;
        let y = conv::conv2d_forward_fused(&g, self.data(), w.data(), bias.map(|b| b.data()), act)?;
        let (ho, wo) = g.out_hw();
        Tensor::from_vec(y, &[g.n, g.c_out, ho, wo])
    }

    /// The kernel geometry of `self.conv_transpose2d(w, …)`.
    pub fn conv_transpose2d_geometry(
        &self,
        w: &Tensor<T>,
        o: &ConvTranspose2dOptions,
    ) -> Result<ConvTranspose2dGeometry> {
        let [n, c_in, h, wd] = nchw("conv_transpose2d", "input", self)?;
        let [wc_in, opg, kh, kw] = nchw("conv_transpose2d", "weight", w)?;
        ensure!(
            wc_in == c_in,
            "conv_transpose2d",
            "input of shape {:?} has {c_in} channels but weight of shape {:?} expects {wc_in}",
            self.shape(),
            w.shape()
        );
        let g = ConvTranspose2dGeometry {
            n,
            c_in,
            h,
            w: wd,
            c_out: opg * o.groups,
            kh,
            kw,
            stride: o.stride,
            padding: o.padding,
            output_padding: o.output_padding,
            dilation: o.dilation,
            groups: o.groups,
        };
        g.validate()?;
        Ok(g)
    }

    /// Transposed 2-D convolution (`F.conv_transpose2d`): weight C_in×(C_out/groups)×kh×kw.
    pub fn conv_transpose2d(
        &self,
        w: &Tensor<T>,
        bias: Option<&Tensor<T>>,
        o: &ConvTranspose2dOptions,
    ) -> Result<Tensor<T>> {
        let g = self.conv_transpose2d_geometry(w, o)?;
        let y = conv::conv_transpose2d_forward(&g, self.data(), w.data(), bias.map(|b| b.data()))?;
        let (ho, wo) = g.out_hw();
        Tensor::from_vec(y, &[g.n, g.c_out, ho, wo])
    }

    /// The pooling geometry of this N×C×H×W tensor under `o`.
    pub fn pool2d_geometry(&self, op: &'static str, o: &Pool2dOptions) -> Result<Pool2dGeometry> {
        let [n, c, h, w] = nchw(op, "input", self)?;
        let g = Pool2dGeometry {
            n,
            c,
            h,
            w,
            kh: o.kernel.0,
            kw: o.kernel.1,
            stride: o.stride.unwrap_or(o.kernel),
            padding: o.padding,
            dilation: o.dilation,
            ceil_mode: o.ceil_mode,
        };
        g.validate()?;
        Ok(g)
    }

    /// Max pooling (`F.max_pool2d`), returning the values and the argmax indices (flat within each
    /// input plane, as PyTorch's `return_indices=True`).
    pub fn max_pool2d(&self, o: &Pool2dOptions) -> Result<(Tensor<T>, Vec<u32>)> {
        let g = self.pool2d_geometry("max_pool2d", o)?;
        let (y, idx) = pool::max_pool2d_forward(&g, self.data())?;
        let (ho, wo) = g.out_hw();
        Ok((Tensor::from_vec(y, &[g.n, g.c, ho, wo])?, idx))
    }

    /// Min pooling, defined as `-max_pool2d(-x)` (a composition; see [`pool::min_pool2d_forward`]).
    pub fn min_pool2d(&self, o: &Pool2dOptions) -> Result<(Tensor<T>, Vec<u32>)> {
        let g = self.pool2d_geometry("min_pool2d", o)?;
        let (y, idx) = pool::min_pool2d_forward(&g, self.data())?;
        let (ho, wo) = g.out_hw();
        Ok((Tensor::from_vec(y, &[g.n, g.c, ho, wo])?, idx))
    }

    /// Average pooling (`F.avg_pool2d`).
    pub fn avg_pool2d(&self, o: &Pool2dOptions, count_include_pad: bool) -> Result<Tensor<T>> {
        let g = self.pool2d_geometry("avg_pool2d", o)?;
        let y = pool::avg_pool2d_forward(&g, self.data(), count_include_pad)?;
        let (ho, wo) = g.out_hw();
        Tensor::from_vec(y, &[g.n, g.c, ho, wo])
    }

    /// Adaptive average pooling to `oh × ow` (`F.adaptive_avg_pool2d`).
    pub fn adaptive_avg_pool2d(&self, oh: usize, ow: usize) -> Result<Tensor<T>> {
        let [n, c, h, w] = nchw("adaptive_avg_pool2d", "input", self)?;
        let y = pool::adaptive_avg_pool2d_forward(
            &AdaptivePool2dGeometry::new(n, c, h, w, oh, ow),
            self.data(),
        )?;
        Tensor::from_vec(y, &[n, c, oh, ow])
    }

    /// Global average pooling to N×C×1×1.
    pub fn global_avg_pool2d(&self) -> Result<Tensor<T>> {
        let [n, c, h, w] = nchw("global_avg_pool2d", "input", self)?;
        Tensor::from_vec(
            pool::global_avg_pool2d_forward(
                &AdaptivePool2dGeometry::global(n, c, h, w),
                self.data(),
            )?,
            &[n, c, 1, 1],
        )
    }

    /// [`Tensor::conv2d_fused`] for inference, in the memory layout its kernel is fastest in,
    /// when [`conv::channels_last_enabled`]: a depthwise conv (multiplier 1) writes channels-last
    /// storage (from either layout; row-major when its output has one channel or one pixel, where
    /// the two orders agree), a 1×1 conv of a channels-last input stays channels-last
    /// ([`conv::conv2d_forward_channels_last`]), every other conv runs over NCHW. Otherwise, and
    /// for every other conv, this is [`Tensor::conv2d_fused`]. The values are those of
    /// [`Tensor::conv2d_fused`] up to the summation order of the 1×1 GEMM; only the storage
    /// differs, which [`Tensor::data`] hides.
    pub fn conv2d_inference(
        &self,
        w: &Tensor<T>,
        bias: Option<&Tensor<T>>,
        o: &Conv2dOptions,
        act: Activation,
    ) -> Result<Tensor<T>> {
        let g = self.conv2d_geometry(w, o)?;
        let kernel = g
            .channels_last_kernel()
            .filter(|_| conv::channels_last_enabled());
        let cl = self.channels_last_data();
        let (x, x_nchw) = match (kernel, cl) {
            (Some(_), Some(x)) => (x, false),
            (Some(conv::ChannelsLastKernel::Depthwise), None) => (self.data(), true),
            _ => return self.conv2d_fused(w, bias, o, act),
        };
        let y = conv::conv2d_forward_channels_last(
            &g,
            x,
            x_nchw,
            w.data(),
            bias.map(|b| b.data()),
            act,
        )?;
        let (ho, wo) = g.out_hw();
        Tensor::from_channels_last(y, &[g.n, g.c_out, ho, wo])
    }

    /// The interpolation geometry of this N×C×H×W tensor.
    pub fn interp_geometry(&self, target: InterpTarget) -> Result<InterpGeometry> {
        let [n, c, h, w] = nchw("interpolate", "input", self)?;
        let g = match target {
            InterpTarget::Size(oh, ow) => InterpGeometry::with_size(n, c, h, w, oh, ow),
            InterpTarget::Scale(sh, sw) => InterpGeometry::with_scale(n, c, h, w, sh, sw)?,
        };
        g.validate()?;
        Ok(g)
    }

    /// Resampling (`F.interpolate`) with `mode` to `target`.
    pub fn interpolate(&self, target: InterpTarget, mode: InterpMode) -> Result<Tensor<T>> {
        let g = self.interp_geometry(target)?;
        if let (InterpMode::Nearest, Some(x)) = (mode, self.channels_last_data()) {
            // Channels-last in, channels-last out: whole pixels copied.
            let y = crate::kernels::channels_last::nearest_forward(&g, x);
            return Tensor::from_channels_last(y, &[g.n, g.c, g.out_h, g.out_w]);
        }
        let y = match mode {
            InterpMode::Nearest => interp::upsample_nearest2d_forward(&g, self.data())?,
            InterpMode::Bilinear { align_corners } => {
                interp::upsample_bilinear2d_forward(&g, self.data(), align_corners)?
            }
        };
        Tensor::from_vec(y, &[g.n, g.c, g.out_h, g.out_w])
    }

    /// `F.pixel_shuffle`: N×(C·r²)×H×W → N×C×(H·r)×(W·r).
    pub fn pixel_shuffle(&self, r: usize) -> Result<Tensor<T>> {
        let [n, c, h, w] = nchw("pixel_shuffle", "input", self)?;
        ensure!(
            r > 0 && c % (r * r) == 0,
            "pixel_shuffle",
            "channels {c} of shape {:?} are not divisible by r² = {}",
            self.shape(),
            r * r
        );
        Tensor::from_vec(
            pixel_shuffle::pixel_shuffle(&PixelShuffleGeometry::new(n, c, h, w, r), self.data())?,
            &[n, c / (r * r), h * r, w * r],
        )
    }

    /// `F.pixel_unshuffle`: N×C×(H·r)×(W·r) → N×(C·r²)×H×W.
    pub fn pixel_unshuffle(&self, r: usize) -> Result<Tensor<T>> {
        let [n, c, h, w] = nchw("pixel_unshuffle", "input", self)?;
        ensure!(
            r > 0 && h % r == 0 && w % r == 0,
            "pixel_unshuffle",
            "spatial size of shape {:?} is not divisible by r = {r}",
            self.shape()
        );
        Tensor::from_vec(
            pixel_shuffle::pixel_unshuffle(&PixelShuffleGeometry::new(n, c, h, w, r), self.data())?,
            &[n, c * r * r, h / r, w / r],
        )
    }

    /// (N, C, H·W) of an N×C×H×W or N×C tensor, for batch norm.
    pub fn batch_norm_dims(&self) -> Result<(usize, usize, usize)> {
        let s = self.shape();
        ensure!(
            s.len() >= 2,
            "batch_norm",
            "input must be at least 2-D (N, C, …), got shape {s:?}"
        );
        Ok((s[0], s[1], s[2..].iter().product()))
    }

    /// Training-mode batch norm: normalises with the batch statistics and returns
    /// `(y, batch mean, biased batch variance)`.
    pub fn batch_norm_train(
        &self,
        gamma: Option<&Tensor<T>>,
        beta: Option<&Tensor<T>>,
        eps: f64,
    ) -> Result<(Tensor<T>, Vec<T>, Vec<T>)> {
        self.batch_norm_train_act(gamma, beta, eps, Activation::None)
    }

    /// [`Tensor::batch_norm_train`] followed by `act` in the same pass.
    pub fn batch_norm_train_act(
        &self,
        gamma: Option<&Tensor<T>>,
        beta: Option<&Tensor<T>>,
        eps: f64,
        act: Activation,
    ) -> Result<(Tensor<T>, Vec<T>, Vec<T>)> {
        let (n, c, hw) = self.batch_norm_dims()?;
        let (mean, var) = batch_norm::channel_mean_var(self.data(), n, c, hw)?;
        let y = batch_norm::batch_norm_forward_act(
            self.data(),
            n,
            c,
            hw,
            &mean,
            &var,
            gamma.map(|g| g.data()),
            beta.map(|b| b.data()),
            eps,
            act,
        )?;
        Ok((Tensor::from_vec(y, self.shape())?, mean, var))
    }

    /// Evaluation-mode batch norm with given (running) statistics.
    pub fn batch_norm_eval(
        &self,
        mean: &[T],
        var: &[T],
        gamma: Option<&Tensor<T>>,
        beta: Option<&Tensor<T>>,
        eps: f64,
    ) -> Result<Tensor<T>> {
        self.batch_norm_eval_act(mean, var, gamma, beta, eps, Activation::None)
    }

    /// [`Tensor::batch_norm_eval`] followed by `act` in the same pass.
    pub fn batch_norm_eval_act(
        &self,
        mean: &[T],
        var: &[T],
        gamma: Option<&Tensor<T>>,
        beta: Option<&Tensor<T>>,
        eps: f64,
        act: Activation,
    ) -> Result<Tensor<T>> {
        let (n, c, hw) = self.batch_norm_dims()?;
        let y = batch_norm::batch_norm_forward_act(
            self.data(),
            n,
            c,
            hw,
            mean,
            var,
            gamma.map(|g| g.data()),
            beta.map(|b| b.data()),
            eps,
            act,
        )?;
        Tensor::from_vec(y, self.shape())
    }
}
