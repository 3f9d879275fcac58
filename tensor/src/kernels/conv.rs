//! 2-D convolution and transposed convolution (NCHW, PyTorch semantics), forward and backward.
//!
//! * Forward: tiled im2col + faer GEMM. Each task takes one image, one group and one tile of output
//!   pixels, unfolds the input patch into a per-thread `K × P` column buffer (`K = C_in/g · kh · kw`)
//!   and multiplies `W_g (C_out/g × K) · col (K × P)`. The pixel dimension `P` is the long contiguous
//!   one, which is what faer's column-major micro-kernels want. Bias and activation are applied
//!   while the output tile is in cache. A 1×1, stride-1, unpadded conv skips im2col entirely.
//! * Input gradient: for stride 1 (and padding within the dilated kernel extent) it is a forward
//!   conv of dY with the flipped, per-group transposed weight, run on the forward kernel. Otherwise
//!   `dcol = W_gᵀ · dY_tile`, then col2im (scatter-add). Tiles of one image overlap in dX, so tasks
//!   own whole `(image, group)` blocks of dX; when there are fewer blocks than threads the tiles of
//!   a block are split over private dX buffers that are summed afterwards.
//! * Weight gradient: `dW_g += dY_tile · col_tileᵀ` over all `(image, tile)` pairs, accumulated in
//!   per-task buffers and then summed.
//! * Depthwise convs (`groups == C_in`) use direct kernels (module `depthwise`), not GEMM.
//! * 3×3, stride-1, dilation-1 convs with at least 16 input and output channels per group (and an
//!   output of at least 4×4) run on Winograd instead: F(2×2, 3×3) (module `winograd`) for the
//!   forward, the stride-1 input gradient (through the flipped-weight forward above) and the weight
//!   gradient, and F(4×4, 3×3) (module `winograd4`) instead where the batch has enough 4×4 tiles
//!   and the channels are not too many (its weight gradient only on outputs at least 29 wide
//!   with at most 384 channels).
//!   [`ConvAlgo`] documents the rule;
//!   `FATHOM_CONV_ALGO=im2col|winograd|winograd4|auto` overrides it, and the `*_with_algo` entry
//!   points take the choice explicitly.
//! * `conv_transpose2d` is the adjoint of the conv returned by [`ConvTranspose2dGeometry::as_conv`]:
//!   its forward is that conv's input gradient, its input gradient is that conv's forward and its
//!   weight gradient is that conv's weight gradient with the roles of input and output swapped.
//!
//! Every entry point checks slice lengths and geometry and returns an [`Error`](crate::Error)
//! naming the tensor, the expected and actual lengths and the geometry.

use std::mem::MaybeUninit;

use rayon::prelude::*;

use super::im2col::{col2im_tile_add, im2col_tile, im2col_tile_parallel, with_scratch};
use super::winograd::F2;
use super::winograd4::F4;
use super::{channels_last, depthwise};
use super::{winograd, winograd4, winograd_driver};
use crate::{ensure, Float, MatLayout, Result};

/// Shapes and parameters of one 2-D convolution (PyTorch semantics).
///
/// Input `N × C_in × H × W`, weight `C_out × (C_in/groups) × kh × kw`, output `N × C_out × Ho × Wo`
/// with `(Ho, Wo)` from [`Conv2dGeometry::out_hw`].
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Conv2dGeometry {
    /// Batch size N.
    pub n: usize,
    /// Input channels C_in.
    pub c_in: usize,
    /// Input height H.
    pub h: usize,
    /// Input width W.
    pub w: usize,
    /// Output channels C_out.
    pub c_out: usize,
    /// Kernel height.
    pub kh: usize,
    /// Kernel width.
    pub kw: usize,
    /// Stride (vertical, horizontal).
    pub stride: (usize, usize),
    /// Zero padding `[top, bottom, left, right]` (asymmetric allowed).
    pub padding: [usize; 4],
    /// Dilation (vertical, horizontal).
    pub dilation: (usize, usize),
    /// Number of groups; C_in and C_out must both be divisible by it.
    pub groups: usize,
}

/// The activation of the forward epilogues ([`conv2d_forward_fused`]): fathom's one activation
/// type, defined in [`super::activation`].
pub use super::activation::Activation;

/// The algorithm for convolutions that can run more than one way (3×3, stride 1, dilation 1, not
/// depthwise): tiled im2col + GEMM, Winograd F(2×2, 3×3) (module `winograd`) or Winograd
/// F(4×4, 3×3) (module `winograd4`).
///
/// The entry points without an explicit algorithm use [`ConvAlgo::from_env`]. `Auto` picks Winograd
/// when `C_in/g ≥ 16`, `C_out/g ≥ 16`, the output is at least 4×4 and the batch has at least 200
/// 2×2 output tiles (of the conv itself, or of the forward conv that computes a stride-1 input
/// gradient); among those, the forward runs on F(4×4, 3×3) when the batch has at least 64 4×4
/// tiles and `C_in/g + C_out/g ≤ 512`, else on F(2×2, 3×3) — except that at AVX-512 a conv of
/// more than 512 input plus output channels per group stays on im2col (`docs/conv_algorithms.md`). The weight
/// gradient follows the forward, except that a conv whose forward runs on F(4×4, 3×3) computes
/// its weight gradient on F(2×2, 3×3) when its output is less than 29 wide or it has more than
/// 384 input plus output channels per group.
/// `Winograd` and `Winograd4` force their kernel wherever it applies (3×3, stride 1, dilation 1,
/// not depthwise; the input gradient additionally needs padding at most 2 per side) and fall back
/// to im2col elsewhere; `Im2col` never uses Winograd.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub enum ConvAlgo {
    /// The documented size rule.
    #[default]
    Auto,
    /// Always tiled im2col + GEMM.
    Im2col,
    /// Winograd F(2×2, 3×3) wherever it applies.
    Winograd,
    /// Winograd F(4×4, 3×3) wherever it applies.
    Winograd4,
}

/// A kernel a non-depthwise conv's forward pass or weight gradient runs on
/// ([`Conv2dGeometry::forward_kernel`], [`Conv2dGeometry::weight_kernel`]).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ConvKernel {
    /// Tiled im2col + GEMM.
    Im2col,
    /// Winograd F(2×2, 3×3) (module `winograd`).
    WinogradF2,
    /// Winograd F(4×4, 3×3) (module `winograd4`).
    WinogradF4,
}

impl ConvAlgo {
    /// The algorithm named by the environment variable `FATHOM_CONV_ALGO` (`im2col`, `winograd`,
    /// `winograd4` or `auto`; anything else or unset means `auto`), read once per process.
    pub fn from_env() -> ConvAlgo {
        static ALGO: std::sync::OnceLock<ConvAlgo> = std::sync::OnceLock::new();
        *ALGO.get_or_init(|| {
            match std::env::var("FATHOM_CONV_ALGO")
                .unwrap_or_default()
                .to_ascii_lowercase()
                .as_str()
            {
                "im2col" => ConvAlgo::Im2col,
                "winograd" => ConvAlgo::Winograd,
                "winograd4" => ConvAlgo::Winograd4,
                _ => ConvAlgo::Auto,
            }
        })
    }

    /// The kernel of the forward pass of a non-depthwise conv with this plan.
    fn forward_kernel(self, p: &ConvPlan) -> ConvKernel {
        let applies = winograd::applicable(p);
        match self {
            ConvAlgo::Im2col => ConvKernel::Im2col,
            ConvAlgo::Winograd if applies => ConvKernel::WinogradF2,
            ConvAlgo::Winograd4 if applies => ConvKernel::WinogradF4,
            ConvAlgo::Auto if winograd4::preferred(p) => ConvKernel::WinogradF4,
            ConvAlgo::Auto if winograd::preferred(p) => ConvKernel::WinogradF2,
            _ => ConvKernel::Im2col,
        }
    }

    /// The kernel of the weight gradient of a non-depthwise conv with this plan: F(4×4, 3×3)
    /// where forced, or under `Auto` where the forward runs on it, the output is at least 29
    /// wide (8 tiles per row) and `C_in/g + C_out/g ≤ 384`; otherwise F(2×2, 3×3) whenever the
    /// forward runs on a Winograd kernel, else im2col.
    fn weight_kernel(self, p: &ConvPlan) -> ConvKernel {
        match (self, self.forward_kernel(p)) {
            (ConvAlgo::Winograd4, ConvKernel::WinogradF4) => ConvKernel::WinogradF4,
            (ConvAlgo::Auto, ConvKernel::WinogradF4) if winograd4::preferred_weight_grad(p) => {
                ConvKernel::WinogradF4
            }
            (_, ConvKernel::Im2col) => ConvKernel::Im2col,
            _ => ConvKernel::WinogradF2,
        }
    }
}

impl Conv2dGeometry {
    /// Whether `algo` runs this conv's forward pass, and so its weight gradient, on a Winograd
    /// kernel (the input gradient is decided on its own equivalent forward conv).
    pub fn uses_winograd(&self, algo: ConvAlgo) -> bool {
        self.forward_kernel(algo) != ConvKernel::Im2col
    }

    /// The kernel `algo` runs this conv's weight gradient on (`Im2col` for depthwise convs and
    /// invalid geometries, as [`Conv2dGeometry::forward_kernel`]).
    pub fn weight_kernel(&self, algo: ConvAlgo) -> ConvKernel {
        if self.validate().is_ok() && !self.is_depthwise() {
            algo.weight_kernel(&self.plan())
        } else {
            ConvKernel::Im2col
        }
    }

    /// The kernel `algo` runs this conv's forward pass on (depthwise convs, which have kernels of
    /// their own, and invalid geometries report `Im2col`).
    pub fn forward_kernel(&self, algo: ConvAlgo) -> ConvKernel {
        if self.validate().is_ok() && !self.is_depthwise() {
            algo.forward_kernel(&self.plan())
        } else {
            ConvKernel::Im2col
        }
    }

    /// A one-line description of the shapes and parameters, used in error messages.
    pub fn describe(&self) -> String {
        format!(
            "input [{}, {}, {}, {}], weight [{}, {}, {}, {}], stride {:?}, padding [t, b, l, r] {:?}, dilation {:?}, groups {}",
            self.n,
            self.c_in,
            self.h,
            self.w,
            self.c_out,
            self.c_in.checked_div(self.groups).unwrap_or(0),
            self.kh,
            self.kw,
            self.stride,
            self.padding,
            self.dilation,
            self.groups
        )
    }

    /// Checks that the parameters describe a valid convolution: no zero dimension, stride and
    /// dilation at least 1, C_in and C_out divisible by groups, the dilated kernel fits the padded
    /// input. The message names the bad parameter and the shapes.
    pub fn validate(&self) -> Result<()> {
        let op = "conv2d";
        let d = self.describe();
        SharedChecks {
            n: self.n,
            c_in: self.c_in,
            h: self.h,
            w: self.w,
            c_out: self.c_out,
            kh: self.kh,
            kw: self.kw,
            stride: self.stride,
            dilation: self.dilation,
            groups: self.groups,
        }
        .check(op, &d)?;
        let [pt, pb, pl, pr] = self.padding;
        let eh = self.dilation.0 * (self.kh - 1) + 1;
        let ew = self.dilation.1 * (self.kw - 1) + 1;
        ensure!(
            self.h + pt + pb >= eh,
            op,
            "dilated kernel height {eh} exceeds padded input height {} ({d})",
            self.h + pt + pb
        );
        ensure!(
            self.w + pl + pr >= ew,
            op,
            "dilated kernel width {ew} exceeds padded input width {} ({d})",
            self.w + pl + pr
        );
        Ok(())
    }

    /// Output height and width: `floor((H + pt + pb - dil·(kh-1) - 1) / s) + 1` (and likewise for
    /// the width). Only meaningful for a geometry that passes [`Conv2dGeometry::validate`].
    pub fn out_hw(&self) -> (usize, usize) {
        let [pt, pb, pl, pr] = self.padding;
        let eh = self.dilation.0 * (self.kh.max(1) - 1) + 1;
        let ew = self.dilation.1 * (self.kw.max(1) - 1) + 1;
        let ho = (self.h + pt + pb).saturating_sub(eh) / self.stride.0.max(1) + 1;
        let wo = (self.w + pl + pr).saturating_sub(ew) / self.stride.1.max(1) + 1;
        (ho, wo)
    }

    /// Elements of the input, `N·C_in·H·W`.
    pub fn input_len(&self) -> usize {
        self.n * self.c_in * self.h * self.w
    }

    /// Elements of the weight, `C_out·(C_in/groups)·kh·kw`.
    pub fn weight_len(&self) -> usize {
        self.c_out * (self.c_in / self.groups.max(1)) * self.kh * self.kw
    }

    /// Elements of the output, `N·C_out·Ho·Wo`.
    pub fn output_len(&self) -> usize {
        let (ho, wo) = self.out_hw();
        self.n * self.c_out * ho * wo
    }

    /// Floating-point operations of the forward pass, `2·N·C_out·Ho·Wo·(C_in/g)·kh·kw`.
    pub fn flops(&self) -> f64 {
        let (ho, wo) = self.out_hw();
        2.0 * (self.n * self.c_out * ho * wo) as f64
            * (self.c_in / self.groups.max(1) * self.kh * self.kw) as f64
    }

    /// True when the direct depthwise kernels handle this conv (`groups == C_in`, one input channel
    /// per group, any channel multiplier).
    pub fn is_depthwise(&self) -> bool {
        self.groups == self.c_in
    }

    fn plan(&self) -> ConvPlan {
        let (ho, wo) = self.out_hw();
        self.plan_with_out(ho, wo)
    }

    fn plan_with_out(&self, ho: usize, wo: usize) -> ConvPlan {
        ConvPlan {
            n: self.n,
            groups: self.groups,
            cig: self.c_in / self.groups,
            cog: self.c_out / self.groups,
            h: self.h,
            w: self.w,
            ho,
            wo,
            kh: self.kh,
            kw: self.kw,
            sh: self.stride.0,
            sw: self.stride.1,
            dh: self.dilation.0,
            dw: self.dilation.1,
            pt: self.padding[0],
            pl: self.padding[2],
        }
    }
}

/// The internal description every kernel works from: a validated geometry with the output size
/// fixed explicitly (the transposed conv may use fewer output rows than `out_hw` reports, see
/// [`ConvTranspose2dGeometry::as_conv`]). Input row `ih = oh·sh + ky·dh - pt` (and likewise for
/// columns); rows outside `0..h` read as zero.
#[derive(Clone, Copy, Debug)]
pub(crate) struct ConvPlan {
    pub n: usize,
    pub groups: usize,
    pub cig: usize,
    pub cog: usize,
    pub h: usize,
    pub w: usize,
    pub ho: usize,
    pub wo: usize,
    pub kh: usize,
    pub kw: usize,
    pub sh: usize,
    pub sw: usize,
    pub dh: usize,
    pub dw: usize,
    pub pt: usize,
    pub pl: usize,
}

impl ConvPlan {
    /// Rows of the column matrix, `cig·kh·kw`.
    pub fn k(&self) -> usize {
        self.cig * self.kh * self.kw
    }
    /// Input channels.
    pub fn c_in(&self) -> usize {
        self.cig * self.groups
    }
    /// Output channels.
    pub fn c_out(&self) -> usize {
        self.cog * self.groups
    }
    /// Pixels of one input plane.
    pub fn hw(&self) -> usize {
        self.h * self.w
    }
    /// Pixels of one output plane.
    pub fn howo(&self) -> usize {
        self.ho * self.wo
    }
    /// 1×1, stride 1, no padding: the column matrix of an image is the image itself.
    pub fn is_pointwise(&self) -> bool {
        self.kh == 1
            && self.kw == 1
            && self.sh == 1
            && self.sw == 1
            && self.pt == 0
            && self.pl == 0
            && self.ho == self.h
            && self.wo == self.w
    }
}

/// A raw output pointer shared by tasks that write provably disjoint elements.
#[derive(Clone, Copy)]
pub(crate) struct SendPtr<T>(pub(crate) *mut T);
// SAFETY: only used to write disjoint regions from different tasks (see each use).
unsafe impl<T: Send> Send for SendPtr<T> {}
// SAFETY: as above.
unsafe impl<T: Send> Sync for SendPtr<T> {}
impl<T> SendPtr<T> {
    pub(crate) fn get(self) -> *mut T {
        self.0
    }
}

/// Pixels per im2col tile: the column tile should stay within ~1 MiB of L2, span 64–1024
/// pixels, and there should be enough tiles for every thread to get several.
fn tile_pixels(k: usize, howo: usize, outer: usize, elem: usize) -> usize {
    let threads = rayon::current_num_threads().max(1);
    let budget = (1024 * 1024 / elem) / k.max(1);
    let mut p = budget.clamp(64, 1024);
    while p > 128 && outer * howo.div_ceil(p) < 4 * threads {
        p /= 2;
    }
    if p >= howo {
        return howo.max(1);
    }
    // Even out the tiles, keeping a multiple of 16 pixels.
    let tiles = howo.div_ceil(p);
    (howo.div_ceil(tiles)).div_ceil(16) * 16
}

fn check_len<T>(op: &'static str, what: &str, s: &[T], want: usize, geo: &str) -> Result<()> {
    ensure!(
        s.len() == want,
        op,
        "{what} has {} elements, expected {want} ({geo})",
        s.len()
    );
    Ok(())
}

/// The checks every forward entry makes: a valid geometry and operands of its lengths.
fn check_forward<T: Float>(
    op: &'static str,
    g: &Conv2dGeometry,
    x: &[T],
    w: &[T],
    bias: Option<&[T]>,
) -> Result<()> {
    g.validate()?;
    let d = g.describe();
    check_len(op, "x", x, g.input_len(), &d)?;
    check_len(op, "weight", w, g.weight_len(), &d)?;
    if let Some(b) = bias {
        check_len(op, "bias", b, g.c_out, &d)?;
    }
    Ok(())
}

/// Forward pass of a 2-D convolution: `y = conv(x, w) + bias`, output `N × C_out × Ho × Wo`.
///
/// `x` is `N × C_in × H × W`, `w` is `C_out × (C_in/groups) × kh × kw`, `bias` has `C_out` elements.
pub fn conv2d_forward<T: Float>(
    g: &Conv2dGeometry,
    x: &[T],
    w: &[T],
    bias: Option<&[T]>,
) -> Result<Vec<T>> {
    conv2d_forward_fused(g, x, w, bias, Activation::None)
}

/// [`conv2d_forward`] followed by an activation, applied while each output tile is in cache.
pub fn conv2d_forward_fused<T: Float>(
    g: &Conv2dGeometry,
    x: &[T],
    w: &[T],
    bias: Option<&[T]>,
    act: Activation,
) -> Result<Vec<T>> {
    crate::flops::add(g.flops());
    conv2d_forward_with_algo(g, x, w, bias, act, ConvAlgo::from_env())
}

/// [`conv2d_forward_fused`] with an explicit choice of algorithm.
pub fn conv2d_forward_with_algo<T: Float>(
    g: &Conv2dGeometry,
    x: &[T],
    w: &[T],
    bias: Option<&[T]>,
    act: Activation,
    algo: ConvAlgo,
) -> Result<Vec<T>> {
    check_forward("conv2d_forward", g, x, w, bias)?;
    let plan = g.plan();
    record(g);
    if g.is_depthwise() {
        return Ok(depthwise::forward(&plan, x, w, bias, act));
    }
    Ok(forward_plan(&plan, x, w, bias, act, algo))
}

/// [`conv2d_forward_with_algo`] into a caller-provided output buffer, for inference engines that
/// allocate their activations once and reuse them: `y` must have exactly `g.output_len()`
/// elements, and every one of them is overwritten (its previous contents do not matter). The
/// kernels are the same as those of [`conv2d_forward_with_algo`] (depthwise direct, Winograd or
/// tiled im2col + GEMM), so the results are identical.
pub fn conv2d_forward_into<T: Float>(
    g: &Conv2dGeometry,
    x: &[T],
    w: &[T],
    bias: Option<&[T]>,
    act: Activation,
    algo: ConvAlgo,
    y: &mut [T],
) -> Result<()> {
    let op = "conv2d_forward_into";
    check_forward(op, g, x, w, bias)?;
    check_len(op, "y", y, g.output_len(), &g.describe())?;
    let plan = g.plan();
    // SAFETY: the kernels write only initialised values.
    let y = unsafe { crate::ops::as_uninit_mut(y) };
    if g.is_depthwise() {
        depthwise::forward_uninit(&plan, x, w, bias, act, y);
    } else {
        forward_plan_uninit(&plan, x, w, bias, act, algo, y);
    }
    Ok(())
}

/// Whether inference convolutions keep their activations channels-last
/// ([`conv2d_forward_channels_last`], through [`Tensor::conv2d_inference`](crate::Tensor::conv2d_inference)):
/// only when the environment variable `FATHOM_CHANNELS_LAST=1` asks for it (read once). It is
/// off by default because it does not pay yet: the depthwise kernel wins on small planes, but
/// faer's GEMM over NHWC tiles is slower than over NCHW for the 1×1 convs between them
/// (`docs/conv_algorithms.md`, "Channels-last inference").
/// [`with_channels_last`] overrides the environment on its thread.
pub fn channels_last_enabled() -> bool {
    static ENV: std::sync::OnceLock<bool> = std::sync::OnceLock::new();
    CHANNELS_LAST.with(|c| c.get()).unwrap_or_else(|| {
        *ENV.get_or_init(|| std::env::var("FATHOM_CHANNELS_LAST").as_deref() == Ok("1"))
    })
}

thread_local! {
    static CHANNELS_LAST: std::cell::Cell<Option<bool>> = const { std::cell::Cell::new(None) };
}

/// Runs `f` with channels-last inference convolutions switched on or off on this thread (the
/// layout is chosen on the thread that calls the op), whatever the environment says; the
/// previous setting is restored afterwards.
pub fn with_channels_last<R>(on: bool, f: impl FnOnce() -> R) -> R {
    struct Restore(Option<bool>);
    impl Drop for Restore {
        fn drop(&mut self) {
            CHANNELS_LAST.with(|c| c.set(self.0));
        }
    }
    let _restore = Restore(CHANNELS_LAST.with(|c| c.replace(Some(on))));
    f()
}

/// Which channels-last kernel, if any, runs a convolution of geometry `g`.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ChannelsLastKernel {
    /// Depthwise with channel multiplier 1 (`groups == C_in == C_out`): reads NHWC or NCHW
    /// (transposed band by band as it is read) and writes NHWC.
    Depthwise,
    /// 1×1, stride 1, no padding, one group: one GEMM per pixel tile from NHWC to NHWC.
    Pointwise,
}

impl Conv2dGeometry {
    /// The channels-last kernel for this geometry, `None` when only the NCHW kernels run it.
    pub fn channels_last_kernel(&self) -> Option<ChannelsLastKernel> {
        let p = self.plan();
        if self.is_depthwise() && self.c_out == self.c_in {
            Some(ChannelsLastKernel::Depthwise)
        } else if p.is_pointwise() && self.groups == 1 {
            Some(ChannelsLastKernel::Pointwise)
        } else {
            None
        }
    }
}

/// A convolution into channels-last activations: `x` holds the input in NHWC order (in NCHW
/// order when `x_nchw`, which only the depthwise kernel reads) and the result is the output in
/// NHWC order (`N × Ho × Wo × C_out`), with `bias` and `act` applied as in
/// [`conv2d_forward_fused`]. `w` is the usual `C_out × C_in/groups × kh × kw`. Only the
/// geometries of [`Conv2dGeometry::channels_last_kernel`] run here; others are an error.
pub fn conv2d_forward_channels_last<T: Float>(
    g: &Conv2dGeometry,
    x: &[T],
    x_nchw: bool,
    w: &[T],
    bias: Option<&[T]>,
    act: Activation,
) -> Result<Vec<T>> {
    let op = "conv2d_forward_channels_last";
    check_forward(op, g, x, w, bias)?;
    let d = g.describe();
    let kernel = g.channels_last_kernel().ok_or_else(|| {
        crate::Error::invalid(
            op,
            format!("{d} has no channels-last kernel (depthwise with multiplier 1, or 1×1 only)"),
        )
    })?;
    ensure!(
        !x_nchw || kernel == ChannelsLastKernel::Depthwise,
        op,
        "{d}: only the depthwise kernel reads an NCHW input"
    );
    crate::flops::add(g.flops());
    record(g);
    let p = g.plan();
    Ok(match kernel {
        ChannelsLastKernel::Depthwise => {
            channels_last::depthwise_forward(&p, x, x_nchw, w, bias, act)
        }
        ChannelsLastKernel::Pointwise => channels_last::pointwise_forward(&p, x, w, bias, act),
    })
}

thread_local! {
    static RECORDED: std::cell::RefCell<Option<Vec<Conv2dGeometry>>> =
        const { std::cell::RefCell::new(None) };
}

/// Runs `f` and returns, with its result, the geometry of every forward convolution it ran on this
/// thread through [`conv2d_forward_fused`] / [`conv2d_forward_with_algo`], in call order (what
/// `fathom bench --convs` times each algorithm on). Recordings do not nest: an inner call takes
/// its own convolutions and the outer one continues after it without them.
pub fn record_geometries<R>(f: impl FnOnce() -> R) -> (R, Vec<Conv2dGeometry>) {
    let outer = RECORDED.with(|r| r.borrow_mut().replace(Vec::new()));
    let out = f();
    let inner = RECORDED.with(|r| std::mem::replace(&mut *r.borrow_mut(), outer));
    (out, inner.unwrap_or_default())
}

fn record(g: &Conv2dGeometry) {
    RECORDED.with(|r| {
        if let Some(v) = r.borrow_mut().as_mut() {
            v.push(*g);
        }
    });
}

/// Input gradient of a 2-D convolution: `dL/dx` (`N × C_in × H × W`) from `dy` (`N × C_out × Ho × Wo`).
pub fn conv2d_backward_input<T: Float>(g: &Conv2dGeometry, dy: &[T], w: &[T]) -> Result<Vec<T>> {
    conv2d_backward_input_with_algo(g, dy, w, ConvAlgo::from_env())
}

/// [`conv2d_backward_input`] with an explicit choice of algorithm.
pub fn conv2d_backward_input_with_algo<T: Float>(
    g: &Conv2dGeometry,
    dy: &[T],
    w: &[T],
    algo: ConvAlgo,
) -> Result<Vec<T>> {
    let op = "conv2d_backward_input";
    g.validate()?;
    let d = g.describe();
    check_len(op, "dy", dy, g.output_len(), &d)?;
    check_len(op, "weight", w, g.weight_len(), &d)?;
    let plan = g.plan();
    if g.is_depthwise() {
        return Ok(depthwise::backward_input(&plan, dy, w));
    }
    Ok(gemm_backward_input(&plan, dy, w, algo))
}

/// Weight gradient of a 2-D convolution: `dL/dw` (`C_out × (C_in/groups) × kh × kw`).
pub fn conv2d_backward_weight<T: Float>(g: &Conv2dGeometry, x: &[T], dy: &[T]) -> Result<Vec<T>> {
    conv2d_backward_weight_with_algo(g, x, dy, ConvAlgo::from_env())
}

/// [`conv2d_backward_weight`] with an explicit choice of algorithm.
pub fn conv2d_backward_weight_with_algo<T: Float>(
    g: &Conv2dGeometry,
    x: &[T],
    dy: &[T],
    algo: ConvAlgo,
) -> Result<Vec<T>> {
    let op = "conv2d_backward_weight";
    g.validate()?;
    let d = g.describe();
    check_len(op, "x", x, g.input_len(), &d)?;
    check_len(op, "dy", dy, g.output_len(), &d)?;
    let plan = g.plan();
    if g.is_depthwise() {
        return Ok(depthwise::backward_weight(&plan, x, dy));
    }
    Ok(backward_weight_plan(&plan, x, dy, algo))
}

/// Bias gradient of a 2-D convolution: `dy` summed over batch, height and width (`C_out` values).
///
/// # Panics
/// If `dy` is shorter than `g.output_len()`.
pub fn conv2d_backward_bias<T: Float>(g: &Conv2dGeometry, dy: &[T]) -> Vec<T> {
    let (ho, wo) = g.out_hw();
    bias_grad(g.n, g.c_out, ho * wo, dy)
}

fn bias_grad<T: Float>(n: usize, c: usize, plane: usize, dy: &[T]) -> Vec<T> {
    assert!(
        dy.len() >= n * c * plane,
        "backward_bias: dy has {} elements, expected {}",
        dy.len(),
        n * c * plane
    );
    (0..c)
        .into_par_iter()
        .map(|ci| {
            let mut acc = T::ZERO;
            for ni in 0..n {
                let s = &dy[(ni * c + ci) * plane..][..plane];
                acc += sum_lanes(s);
            }
            acc
        })
        .collect()
}

/// A sum with 8 independent partial sums, so that the loop vectorises.
fn sum_lanes<T: Float>(s: &[T]) -> T {
    let mut acc = [T::ZERO; 8];
    let chunks = s.chunks_exact(8);
    let rest = chunks.remainder();
    for c in chunks {
        for i in 0..8 {
            acc[i] += c[i];
        }
    }
    let mut total = rest.iter().fold(T::ZERO, |a, &b| a + b);
    for a in acc {
        total += a;
    }
    total
}

// ---------------------------------------------------------------------------------------------
// GEMM kernels
// ---------------------------------------------------------------------------------------------

/// The column matrix of pixels `p0..p0+plen` of one image/group: either built in `col`, or (for a
/// pointwise conv) a view straight into the input.
fn col_view<'a, T: Float>(
    p: &ConvPlan,
    x_img: &'a [T],
    p0: usize,
    plen: usize,
    col: &'a mut [T],
) -> (&'a [T], MatLayout) {
    let k = p.k();
    if p.is_pointwise() {
        (&x_img[p0..], MatLayout::row_major_ld(k, plen, p.hw()))
    } else {
        im2col_tile(p, x_img, p0, plen, &mut col[..k * plen]);
        (&col[..k * plen], MatLayout::row_major(k, plen))
    }
}

/// Forward conv of a non-depthwise plan on the kernel `algo` picks.
fn forward_plan<T: Float>(
    p: &ConvPlan,
    x: &[T],
    w: &[T],
    bias: Option<&[T]>,
    act: Activation,
    algo: ConvAlgo,
) -> Vec<T> {
    // SAFETY: both kernels write every element of their output (`N × C_out × Ho × Wo`).
    unsafe {
        crate::ops::written_vec(p.n * p.c_out() * p.howo(), |y| {
            forward_plan_uninit(p, x, w, bias, act, algo, y)
        })
    }
}

/// [`forward_plan`] into a caller-provided output (`N × C_out × Ho × Wo`), every element of which
/// is written; its previous contents, initialised or not, are never read.
fn forward_plan_uninit<T: Float>(
    p: &ConvPlan,
    x: &[T],
    w: &[T],
    bias: Option<&[T]>,
    act: Activation,
    algo: ConvAlgo,
    y: &mut [MaybeUninit<T>],
) {
    match algo.forward_kernel(p) {
        ConvKernel::WinogradF4 => winograd_driver::forward_uninit::<F4, T>(p, x, w, bias, act, y),
        ConvKernel::WinogradF2 => winograd_driver::forward_uninit::<F2, T>(p, x, w, bias, act, y),
        ConvKernel::Im2col => gemm_forward_uninit(p, x, w, bias, act, y),
    }
}

/// Weight gradient of a non-depthwise plan on the kernel `algo` picks.
fn backward_weight_plan<T: Float>(p: &ConvPlan, x: &[T], dy: &[T], algo: ConvAlgo) -> Vec<T> {
    match algo.weight_kernel(p) {
        ConvKernel::WinogradF4 => winograd_driver::backward_weight::<F4, T>(p, x, dy),
        ConvKernel::WinogradF2 => winograd_driver::backward_weight::<F2, T>(p, x, dy),
        ConvKernel::Im2col => gemm_backward_weight(p, x, dy),
    }
}

/// Output channels per task of the forward, which splits each `(image, group, tile)` item into
/// blocks of that many rows of `W_g`: all `cog` while the items already give every thread two,
/// else halved (to a multiple of 8, at least 16) until they do. Small-spatial convs at batch 1 (a
/// 7×8 decoder, a 1×1 at 7×7) are one pixel tile and ran on one thread before; the row blocks
/// split them without extra work (the forward builds each tile's column matrix once for all of
/// its blocks).
fn rows_per_task(items: usize, cog: usize) -> usize {
    let threads = rayon::current_num_threads().max(1);
    let mut blocks = 1;
    while items * blocks < 2 * threads && cog / (2 * blocks) >= 16 {
        blocks *= 2;
    }
    if blocks == 1 {
        cog
    } else {
        cog.div_ceil(blocks).div_ceil(8) * 8
    }
}

/// Item `it` (`(image · groups + group) · tiles + tile`) of the tiled forward, for tiles of `tp`
/// pixels: its image and group, the image/group's input planes, first pixel and pixel count.
struct TileItem<'a, T> {
    ni: usize,
    gi: usize,
    x_img: &'a [T],
    p0: usize,
    plen: usize,
}

impl<'a, T: Float> TileItem<'a, T> {
    fn new(p: &ConvPlan, x: &'a [T], it: usize, tp: usize) -> Self {
        let (howo, hw) = (p.howo(), p.hw());
        let ntiles = howo.div_ceil(tp);
        let (t, ng) = (it % ntiles, it / ntiles);
        let (ni, gi) = (ng / p.groups, ng % p.groups);
        let p0 = t * tp;
        TileItem {
            ni,
            gi,
            x_img: &x[(ni * p.c_in() + gi * p.cig) * hw..][..p.cig * hw],
            p0,
            plen: tp.min(howo - p0),
        }
    }
}

/// The tiled im2col + GEMM forward into `y` (`N × C_out × Ho × Wo`): every element is written,
/// none is read.
fn gemm_forward_uninit<T: Float>(
    p: &ConvPlan,
    x: &[T],
    w: &[T],
    bias: Option<&[T]>,
    act: Activation,
    y: &mut [MaybeUninit<T>],
) {
    let (k, cog, howo) = (p.k(), p.cog, p.howo());
    let c_out = p.c_out();
    let tp = tile_pixels(k, howo, p.n * p.groups, std::mem::size_of::<T>());
    let ntiles = howo.div_ceil(tp);
    let tiles = p.n * p.groups * ntiles;
    let rows = rows_per_task(tiles, cog);
    let blocks = cog.div_ceil(rows.max(1));
    assert_eq!(y.len(), p.n * c_out * howo, "gemm_forward: output length");
    let yp = SendPtr(y.as_mut_ptr().cast::<T>());
    let pointwise = p.is_pointwise();
    // Split into row blocks, a tile's column matrix is built once and read by all its blocks
    // (while the tiles' matrices together stay within 16 MiB; else each block builds its own).
    let shared = !pointwise && blocks > 1 && tiles * k * tp * std::mem::size_of::<T>() <= 16 << 20;
    let shared_cols = if shared {
        let mut cols = vec![T::ZERO; tiles * k * tp];
        cols.par_chunks_mut(k * tp)
            .enumerate()
            .for_each(|(it, col)| {
                let t = TileItem::new(p, x, it, tp);
                im2col_tile_parallel(p, t.x_img, t.p0, t.plen, &mut col[..k * t.plen]);
            });
        cols
    } else {
        Vec::new()
    };
    let col_len = if pointwise || shared { 0 } else { k * tp };
    (0..tiles * blocks).into_par_iter().for_each(|it| {
        let (it, bi) = (it / blocks, it % blocks);
        let (r0, rlen) = (bi * rows, rows.min(cog - bi * rows));
        with_scratch(col_len + rlen * tp, |buf: &mut [T]| {
            let (col, out) = buf.split_at_mut(col_len);
            let TileItem {
                ni,
                gi,
                x_img,
                p0,
                plen,
            } = TileItem::new(p, x, it, tp);
            let (rhs, rl) = if shared {
                let col = &shared_cols[it * k * tp..][..k * plen];
                (col, MatLayout::row_major(k, plen))
            } else {
                col_view(p, x_img, p0, plen, col)
            };
            let wg = &w[(gi * cog + r0) * k..][..rlen * k];
            let out = &mut out[..rlen * plen];
            T::gemm(
                out,
                MatLayout::row_major(rlen, plen),
                wg,
                MatLayout::row_major(rlen, k),
                rhs,
                rl,
                T::ONE,
                false,
                false,
            );
            for r in 0..rlen {
                let co = gi * cog + r0 + r;
                let row = &mut out[r * plen..][..plen];
                act.apply_with_bias(row, bias.map_or(T::ZERO, |b| b[co]));
                let dst = ((ni * c_out + co) * howo + p0) as isize;
                // SAFETY: `y` has n·c_out·howo elements and `p0 + plen <= howo`, so the destination is
                // in bounds. Each (image, group, tile, row block) item writes the pixels p0..p0+plen
                // of its own output channels only, so no two tasks write the same element, and `y`
                // is not otherwise accessed until the parallel loop has finished.
                unsafe { std::ptr::copy_nonoverlapping(row.as_ptr(), yp.get().offset(dst), plen) };
            }
        })
    });
}

/// Accumulates the input gradient of tiles `tiles` of image `ni`, group `gi` into `dxc`
/// (`cig × H × W`); `parallel`: each tile's GEMM on all threads (for the one task of a batch-1
/// transposed convolution on a small plane, whose GEMM streams megabytes of weights).
#[allow(clippy::too_many_arguments)]
fn dx_tiles<T: Float>(
    p: &ConvPlan,
    dy: &[T],
    w: &[T],
    ni: usize,
    gi: usize,
    tp: usize,
    tiles: std::ops::Range<usize>,
    dxc: &mut [T],
    dcol: &mut [T],
    parallel: bool,
) {
    let (k, cog, howo) = (p.k(), p.cog, p.howo());
    let dy_img = &dy[(ni * p.c_out() + gi * cog) * howo..][..cog * howo];
    let wg = &w[gi * cog * k..][..cog * k];
    for t in tiles {
        let p0 = t * tp;
        let plen = tp.min(howo - p0);
        let dcol = &mut dcol[..k * plen];
        T::gemm(
            dcol,
            MatLayout::row_major(k, plen),
            wg,
            MatLayout::row_major(cog, k).t(),
            &dy_img[p0..],
            MatLayout::row_major_ld(cog, plen, howo),
            T::ONE,
            false,
            parallel,
        );
        col2im_tile_add(p, dcol, p0, plen, dxc);
    }
}

/// For a stride-1 conv whose padding does not exceed the dilated kernel extent, the input gradient
/// is itself a stride-1 convolution of `dy` with the spatially flipped, per-group transposed weight
/// and padding `d·(k-1) - p`: `dx[ih] = Σ dy[ih + ky'·d - p'] · w[kh-1-ky']`. Returns that plan and
/// weight, so the gradient runs on the (faster, scatter-free) forward kernel.
fn backward_input_as_forward<T: Float>(p: &ConvPlan, w: &[T]) -> Option<(ConvPlan, Vec<T>)> {
    let (eh, ew) = (p.dh * (p.kh - 1), p.dw * (p.kw - 1));
    if p.sh != 1 || p.sw != 1 || p.pt > eh || p.pl > ew {
        return None;
    }
    let q = ConvPlan {
        cig: p.cog,
        cog: p.cig,
        h: p.ho,
        w: p.wo,
        ho: p.h,
        wo: p.w,
        pt: eh - p.pt,
        pl: ew - p.pl,
        ..*p
    };
    let taps = p.kh * p.kw;
    let mut wt = vec![T::ZERO; w.len()];
    // wt[g·cig + ci][co][ky][kx] = w[g·cog + co][ci][kh-1-ky][kw-1-kx]
    for g in 0..p.groups {
        for ci in 0..p.cig {
            for co in 0..p.cog {
                let src = &w[((g * p.cog + co) * p.cig + ci) * taps..][..taps];
                let dst = &mut wt[((g * p.cig + ci) * p.cog + co) * taps..][..taps];
                for (t, d) in dst.iter_mut().enumerate() {
                    *d = src[taps - 1 - t];
                }
            }
        }
    }
    Some((q, wt))
}

pub(crate) fn gemm_backward_input<T: Float>(
    p: &ConvPlan,
    dy: &[T],
    w: &[T],
    algo: ConvAlgo,
) -> Vec<T> {
    let (k, cog, howo, hw) = (p.k(), p.cog, p.howo(), p.hw());
    let blocks = p.n * p.groups;
    let threads = rayon::current_num_threads().max(1);
    if !p.is_pointwise() {
        if let Some((q, wt)) = backward_input_as_forward(p, w) {
            return forward_plan(&q, dy, &wt, None, Activation::None, algo);
        }
    }
    let mut dx = vec![T::ZERO; p.n * p.c_in() * hw];
    let chunk = p.cig * hw;
    if p.is_pointwise() {
        let big = blocks < threads;
        dx.par_chunks_mut(chunk).enumerate().for_each(|(ng, dxc)| {
            let (ni, gi) = (ng / p.groups, ng % p.groups);
            let dy_img = &dy[(ni * p.c_out() + gi * cog) * howo..][..cog * howo];
            let wg = &w[gi * cog * k..][..cog * k];
            T::gemm(
                dxc,
                MatLayout::row_major(p.cig, hw),
                wg,
                MatLayout::row_major(cog, k).t(),
                dy_img,
                MatLayout::row_major(cog, howo),
                T::ONE,
                false,
                big,
            );
        });
        return dx;
    }
    let tp = tile_pixels(k, howo, blocks, std::mem::size_of::<T>());
    let ntiles = howo.div_ceil(tp);
    let parts = if blocks >= threads {
        1
    } else {
        threads.div_ceil(blocks).min(ntiles)
    };
    // Fewer images·groups than threads and one tile each: nothing to split but the GEMM.
    let gemm_parallel = parts <= 1 && blocks < threads;
    dx.par_chunks_mut(chunk).enumerate().for_each(|(ng, dxc)| {
        let (ni, gi) = (ng / p.groups, ng % p.groups);
        if parts <= 1 {
            with_scratch(k * tp, |dcol: &mut [T]| {
                dx_tiles(p, dy, w, ni, gi, tp, 0..ntiles, dxc, dcol, gemm_parallel)
            });
            return;
        }
        let per = ntiles.div_ceil(parts);
        let bufs: Vec<Vec<T>> = (0..parts)
            .into_par_iter()
            .map(|pi| {
                let mut buf = vec![T::ZERO; chunk];
                let lo = (pi * per).min(ntiles);
                let hi = ((pi + 1) * per).min(ntiles);
                with_scratch(k * tp, |dcol: &mut [T]| {
                    dx_tiles(p, dy, w, ni, gi, tp, lo..hi, &mut buf, dcol, false)
                });
                buf
            })
            .collect();
        for b in &bufs {
            add_into(dxc, b);
        }
    });
    dx
}

/// `dst += src`, elementwise (equal lengths): the reduction step of per-thread partial sums.
fn add_into<T: Float>(dst: &mut [T], src: &[T]) {
    dst.iter_mut().zip(src).for_each(|(d, &v)| *d += v);
}

/// The sum of the per-thread partial buffers `bufs` (each `len` long; zeros when there are
/// none), accumulated into the first.
pub(crate) fn sum_buffers<T: Float>(bufs: Vec<Vec<T>>, len: usize) -> Vec<T> {
    let mut bufs = bufs.into_iter();
    let Some(mut sum) = bufs.next() else {
        return vec![T::ZERO; len];
    };
    for b in bufs {
        add_into(&mut sum, &b);
    }
    sum
}

pub(crate) fn gemm_backward_weight<T: Float>(p: &ConvPlan, x: &[T], dy: &[T]) -> Vec<T> {
    let (k, cog, howo, hw) = (p.k(), p.cog, p.howo(), p.hw());
    let (c_in, c_out) = (p.c_in(), p.c_out());
    let threads = rayon::current_num_threads().max(1);
    let tp = tile_pixels(k, howo, p.n * p.groups, std::mem::size_of::<T>());
    let ntiles = howo.div_ceil(tp);
    let items = p.n * p.groups * ntiles;
    let parts = threads.min(items).max(1);
    let per = items.div_ceil(parts);
    let wlen = c_out * k;
    let pointwise = p.is_pointwise();
    let bufs: Vec<Vec<T>> = (0..parts)
        .into_par_iter()
        .map(|pi| {
            let mut acc = vec![T::ZERO; wlen];
            with_scratch(if pointwise { 0 } else { k * tp }, |col: &mut [T]| {
                for it in (pi * per).min(items)..((pi + 1) * per).min(items) {
                    // Group-major order keeps one group's accumulator hot.
                    let gi = it / (p.n * ntiles);
                    let ni = (it / ntiles) % p.n;
                    let t = it % ntiles;
                    let p0 = t * tp;
                    let plen = tp.min(howo - p0);
                    let x_img = &x[(ni * c_in + gi * p.cig) * hw..][..p.cig * hw];
                    let (cm, cl) = col_view(p, x_img, p0, plen, col);
                    let dy_t = &dy[(ni * c_out + gi * cog) * howo + p0..];
                    T::gemm(
                        &mut acc[gi * cog * k..][..cog * k],
                        MatLayout::row_major(cog, k),
                        dy_t,
                        MatLayout::row_major_ld(cog, plen, howo),
                        cm,
                        cl.t(),
                        T::ONE,
                        true,
                        parts == 1 && threads > 1,
                    );
                }
            });
            acc
        })
        .collect();
    sum_buffers(bufs, wlen)
}

// ---------------------------------------------------------------------------------------------
// Transposed convolution
// ---------------------------------------------------------------------------------------------

/// Shapes and parameters of one 2-D transposed convolution (PyTorch `conv_transpose2d`).
///
/// Input `N × C_in × H × W`, weight `C_in × (C_out/groups) × kh × kw`, symmetric padding
/// `(ph, pw)`, `output_padding (oph, opw)` with each component smaller than `max(stride, dilation)`
/// of its axis; output `N × C_out × Ho × Wo` with `(Ho, Wo)` from [`ConvTranspose2dGeometry::out_hw`].
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct ConvTranspose2dGeometry {
    /// Batch size N.
    pub n: usize,
    /// Input channels C_in.
    pub c_in: usize,
    /// Input height H.
    pub h: usize,
    /// Input width W.
    pub w: usize,
    /// Output channels C_out.
    pub c_out: usize,
    /// Kernel height.
    pub kh: usize,
    /// Kernel width.
    pub kw: usize,
    /// Stride (vertical, horizontal).
    pub stride: (usize, usize),
    /// Padding `[top, bottom, left, right]` removed from the output, the same on both sides of
    /// each axis (as PyTorch's `(ph, pw)`).
    pub padding: [usize; 4],
    /// Extra rows/columns added at the bottom/right of the output.
    pub output_padding: (usize, usize),
    /// Dilation (vertical, horizontal).
    pub dilation: (usize, usize),
    /// Number of groups; C_in and C_out must both be divisible by it.
    pub groups: usize,
}

impl ConvTranspose2dGeometry {
    /// A one-line description of the shapes and parameters, used in error messages.
    pub fn describe(&self) -> String {
        format!(
            "input [{}, {}, {}, {}], weight [{}, {}, {}, {}], stride {:?}, padding {:?}, output_padding {:?}, dilation {:?}, groups {}",
            self.n,
            self.c_in,
            self.h,
            self.w,
            self.c_in,
            self.c_out.checked_div(self.groups).unwrap_or(0),
            self.kh,
            self.kw,
            self.stride,
            self.padding,
            self.output_padding,
            self.dilation,
            self.groups
        )
    }

    /// Checks the parameters: no zero dimension, stride and dilation at least 1, C_in and C_out
    /// divisible by groups, output padding below `max(stride, dilation)`, a non-empty output.
    pub fn validate(&self) -> Result<()> {
        let op = "conv_transpose2d";
        let d = self.describe();
        ensure!(
            self.padding[0] == self.padding[1] && self.padding[2] == self.padding[3],
            op,
            "padding must be the same on both sides of each axis (PyTorch's (ph, pw)), got [top, bottom, left, right] = {:?} ({d})",
            self.padding
        );
        SharedChecks {
            n: self.n,
            c_in: self.c_in,
            h: self.h,
            w: self.w,
            c_out: self.c_out,
            kh: self.kh,
            kw: self.kw,
            stride: self.stride,
            dilation: self.dilation,
            groups: self.groups,
        }
        .check(op, &d)?;
        ensure!(
            self.output_padding.0 < self.stride.0.max(self.dilation.0)
                && self.output_padding.1 < self.stride.1.max(self.dilation.1),
            op,
            "output_padding {:?} must be smaller than max(stride, dilation) per axis ({d})",
            self.output_padding
        );
        let full_h = (self.h - 1) * self.stride.0
            + self.dilation.0 * (self.kh - 1)
            + self.output_padding.0
            + 1;
        let full_w = (self.w - 1) * self.stride.1
            + self.dilation.1 * (self.kw - 1)
            + self.output_padding.1
            + 1;
        ensure!(
            full_h > 2 * self.padding[0] && full_w > 2 * self.padding[2],
            op,
            "padding {:?} leaves an empty output (unpadded output {full_h}×{full_w}) ({d})",
            self.padding
        );
        Ok(())
    }

    /// Output height and width: `(H-1)·s - 2p + d·(k-1) + op + 1` per axis.
    pub fn out_hw(&self) -> (usize, usize) {
        let f = |i: usize, s: usize, p: usize, d: usize, k: usize, op: usize| {
            ((i.max(1) - 1) * s + d * (k.max(1) - 1) + op + 1).saturating_sub(2 * p)
        };
        (
            f(
                self.h,
                self.stride.0,
                self.padding[0],
                self.dilation.0,
                self.kh,
                self.output_padding.0,
            ),
            f(
                self.w,
                self.stride.1,
                self.padding[2],
                self.dilation.1,
                self.kw,
                self.output_padding.1,
            ),
        )
    }

    /// Elements of the input, `N·C_in·H·W`.
    pub fn input_len(&self) -> usize {
        self.n * self.c_in * self.h * self.w
    }

    /// Elements of the weight, `C_in·(C_out/groups)·kh·kw`.
    pub fn weight_len(&self) -> usize {
        self.c_in * (self.c_out / self.groups.max(1)) * self.kh * self.kw
    }

    /// Elements of the output, `N·C_out·Ho·Wo`.
    pub fn output_len(&self) -> usize {
        let (ho, wo) = self.out_hw();
        self.n * self.c_out * ho * wo
    }

    /// Floating-point operations of the forward pass, `2·N·C_in·H·W·(C_out/g)·kh·kw`.
    pub fn flops(&self) -> f64 {
        2.0 * (self.n * self.c_in * self.h * self.w) as f64
            * (self.c_out / self.groups.max(1) * self.kh * self.kw) as f64
    }

    /// The convolution whose input gradient this transposed convolution is: input `N × C_out × Ho × Wo`
    /// (this op's output), `C_in` output channels, weight `C_in × (C_out/g) × kh × kw` (this op's
    /// weight, unchanged), same stride, dilation and groups, padding `[p, pb, p, pr]`.
    ///
    /// The bottom/right padding `pb = (p + s - 1).saturating_sub(op)` makes that conv's `out_hw` equal
    /// `(H, W)` whenever `op < s + p`; otherwise (output padding of at least `s + p`, possible only with
    /// dilation > stride) its `out_hw` is larger and the transposed kernels use its first `H × W`
    /// output pixels only.
    pub fn as_conv(&self) -> Conv2dGeometry {
        let (ho, wo) = self.out_hw();
        let pb = (self.padding[0] + self.stride.0 - 1).saturating_sub(self.output_padding.0);
        let pr = (self.padding[2] + self.stride.1 - 1).saturating_sub(self.output_padding.1);
        Conv2dGeometry {
            n: self.n,
            c_in: self.c_out,
            h: ho,
            w: wo,
            c_out: self.c_in,
            kh: self.kh,
            kw: self.kw,
            stride: self.stride,
            padding: [self.padding[0], pb, self.padding[2], pr],
            dilation: self.dilation,
            groups: self.groups,
        }
    }

    fn plan(&self) -> ConvPlan {
        self.as_conv().plan_with_out(self.h, self.w)
    }
}

/// Forward pass of a transposed convolution: output `N × C_out × Ho × Wo`, plus `bias` (`C_out`).
pub fn conv_transpose2d_forward<T: Float>(
    g: &ConvTranspose2dGeometry,
    x: &[T],
    w: &[T],
    bias: Option<&[T]>,
) -> Result<Vec<T>> {
    let op = "conv_transpose2d_forward";
    g.validate()?;
    crate::flops::add(g.flops());
    let d = g.describe();
    check_len(op, "x", x, g.input_len(), &d)?;
    check_len(op, "weight", w, g.weight_len(), &d)?;
    if let Some(b) = bias {
        check_len(op, "bias", b, g.c_out, &d)?;
    }
    let plan = g.plan();
    let mut y = if g.as_conv().is_depthwise() {
        depthwise::backward_input(&plan, x, w)
    } else {
        gemm_backward_input(&plan, x, w, ConvAlgo::from_env())
    };
    if let Some(b) = bias {
        let (ho, wo) = g.out_hw();
        let plane = ho * wo;
        y.par_chunks_mut(plane).enumerate().for_each(|(i, pl)| {
            let bv = b[i % g.c_out];
            pl.iter_mut().for_each(|v| *v += bv);
        });
    }
    Ok(y)
}

/// Input gradient of a transposed convolution: `dL/dx` (`N × C_in × H × W`) from `dy`
/// (`N × C_out × Ho × Wo`).
pub fn conv_transpose2d_backward_input<T: Float>(
    g: &ConvTranspose2dGeometry,
    dy: &[T],
    w: &[T],
) -> Result<Vec<T>> {
    let op = "conv_transpose2d_backward_input";
    g.validate()?;
    let d = g.describe();
    check_len(op, "dy", dy, g.output_len(), &d)?;
    check_len(op, "weight", w, g.weight_len(), &d)?;
    let plan = g.plan();
    if g.as_conv().is_depthwise() {
        return Ok(depthwise::forward(&plan, dy, w, None, Activation::None));
    }
    Ok(forward_plan(
        &plan,
        dy,
        w,
        None,
        Activation::None,
        ConvAlgo::from_env(),
    ))
}

/// Weight gradient of a transposed convolution: `dL/dw` (`C_in × (C_out/groups) × kh × kw`).
pub fn conv_transpose2d_backward_weight<T: Float>(
    g: &ConvTranspose2dGeometry,
    x: &[T],
    dy: &[T],
) -> Result<Vec<T>> {
    let op = "conv_transpose2d_backward_weight";
    g.validate()?;
    let d = g.describe();
    check_len(op, "x", x, g.input_len(), &d)?;
    check_len(op, "dy", dy, g.output_len(), &d)?;
    let plan = g.plan();
    if g.as_conv().is_depthwise() {
        return Ok(depthwise::backward_weight(&plan, dy, x));
    }
    Ok(backward_weight_plan(&plan, dy, x, ConvAlgo::from_env()))
}

/// Bias gradient of a transposed convolution: `dy` summed over batch, height and width (`C_out`).
///
/// # Panics
/// If `dy` is shorter than `g.output_len()`.
pub fn conv_transpose2d_backward_bias<T: Float>(g: &ConvTranspose2dGeometry, dy: &[T]) -> Vec<T> {
    let (ho, wo) = g.out_hw();
    bias_grad(g.n, g.c_out, ho * wo, dy)
}

/// The checks both convolution geometries share: no zero dimension, stride and dilation at least
/// 1, channel counts divisible by the groups.
struct SharedChecks {
    n: usize,
    c_in: usize,
    h: usize,
    w: usize,
    c_out: usize,
    kh: usize,
    kw: usize,
    stride: (usize, usize),
    dilation: (usize, usize),
    groups: usize,
}

impl SharedChecks {
    fn check(&self, op: &'static str, d: &str) -> Result<()> {
        ensure!(
            self.n > 0 && self.c_in > 0 && self.h > 0 && self.w > 0,
            op,
            "input has a zero dimension ({d})"
        );
        ensure!(
            self.c_out > 0 && self.kh > 0 && self.kw > 0,
            op,
            "weight has a zero dimension ({d})"
        );
        ensure!(self.groups > 0, op, "groups must be at least 1 ({d})");
        ensure!(
            self.stride.0 > 0 && self.stride.1 > 0,
            op,
            "stride must be at least 1, got {:?} ({d})",
            self.stride
        );
        ensure!(
            self.dilation.0 > 0 && self.dilation.1 > 0,
            op,
            "dilation must be at least 1, got {:?} ({d})",
            self.dilation
        );
        ensure!(
            self.c_in % self.groups == 0,
            op,
            "c_in {} is not divisible by groups {} ({d})",
            self.c_in,
            self.groups
        );
        ensure!(
            self.c_out % self.groups == 0,
            op,
            "c_out {} is not divisible by groups {} ({d})",
            self.c_out,
            self.groups
        );
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn geo() -> Conv2dGeometry {
        Conv2dGeometry {
            n: 2,
            c_in: 4,
            h: 7,
            w: 5,
            c_out: 6,
            kh: 3,
            kw: 2,
            stride: (2, 1),
            padding: [1, 0, 2, 1],
            dilation: (1, 2),
            groups: 2,
        }
    }

    #[test]
    fn out_hw_lengths_and_flops() {
        let g = geo();
        g.validate().unwrap();
        // (7 + 1 + 0 - 2 - 1) / 2 + 1 = 3; (5 + 3 - 2 - 1) / 1 + 1 = 6
        assert_eq!(g.out_hw(), (3, 6));
        assert_eq!(g.input_len(), 2 * 4 * 7 * 5);
        assert_eq!(g.weight_len(), 6 * 2 * 3 * 2);
        assert_eq!(g.output_len(), 2 * 6 * 3 * 6);
        assert_eq!(g.flops(), 2.0 * (2 * 6 * 3 * 6) as f64 * 12.0);
    }

    #[test]
    fn validate_names_the_bad_parameter() {
        let mut g = geo();
        g.groups = 3;
        let e = g.validate().unwrap_err().to_string();
        assert!(e.contains("c_in 4 is not divisible by groups 3"), "{e}");
        let mut g = geo();
        g.stride = (0, 1);
        assert!(g.validate().unwrap_err().to_string().contains("stride"));
        let mut g = geo();
        g.kh = 9;
        g.padding = [0; 4];
        assert!(g
            .validate()
            .unwrap_err()
            .to_string()
            .contains("kernel height"));
    }

    #[test]
    fn transpose_as_conv_inverts_the_output_size() {
        for (h, s, p, d, k, op) in [
            (5, 2, 1, 1, 3, 1),
            (4, 3, 0, 2, 2, 2),
            (3, 1, 0, 3, 2, 2),
            (6, 2, 2, 1, 5, 0),
        ] {
            let t = ConvTranspose2dGeometry {
                n: 1,
                c_in: 2,
                h,
                w: h,
                c_out: 3,
                kh: k,
                kw: k,
                stride: (s, s),
                padding: [p, p, p, p],
                output_padding: (op, op),
                dilation: (d, d),
                groups: 1,
            };
            t.validate().unwrap();
            let c = t.as_conv();
            c.validate().unwrap();
            if op < s + p {
                assert_eq!(c.out_hw(), (h, h), "{t:?}");
            }
            assert_eq!(c.weight_len(), t.weight_len());
        }
    }
}
