//! The FastDepth inference engine: a trained [`FastDepth`] compiled into a fixed sequence of
//! fused kernels with preallocated activations.
//!
//! What [`FastDepthInfer::new`] does to the model:
//! - **BatchNorm folding** (evaluation semantics, running statistics): for every conv + BN pair,
//!   `s = γ/√(σ² + ε)`, `w' = w·s` per output channel and `b' = β − μ·s`, computed in f64 and
//!   rounded once to f32. The BN layers disappear.
//! - **Activation fusion**: the ReLU/ReLU6 after each BN runs in the conv's output epilogue
//!   ([`conv2d_forward_into`] with [`Activation`]), while the tile is in cache.
//! - **Kernel choice per layer** (the engine's own kernels, picked by shape): depthwise convs
//!   (encoder 3×3, decoder 5×5) run on the direct channel-blocked SIMD kernel; the pointwise
//!   convs with at most [`DIRECT_POINTWISE_MAX_C_IN`] input channels (the high-resolution ones)
//!   on the direct register-tiled 1×1 kernel ([`pointwise_forward_into`], no packing), the
//!   wider ones on the 1×1 GEMM path (no im2col, the activation plane is the GEMM operand);
//!   `conv0` (3×3 stride 2, 3 input channels) on tiled im2col + GEMM.
//! - **Upsample + skip fused**: the decoder's nearest ×2 upsample and the additive skip are one
//!   pass that reads the low-resolution map once and writes the high-resolution sum.
//! - **Head before the last upsample**: `decode_conv6` (1×1 conv + bias + ReLU, a per-pixel op)
//!   commutes with the final nearest upsample (which adds no skip), so it runs at half resolution
//!   and only its 1-channel result is upsampled — bit-identical to the original order.
//!
//! Buffers: on the first call for a given input shape a plan is built with two ping-pong
//! activation buffers (sized for the largest layer), one buffer per skip (`x1`, `x2`, `x3`) and
//! the output; later calls with the same shape reuse them, so a steady-state call allocates only
//! the returned output tensor (and small per-task bookkeeping inside the kernels). No autograd
//! graph is built.

use std::time::Instant;

use fathom_tensor::kernels::conv::{conv2d_forward_into, Activation, Conv2dGeometry, ConvAlgo};
use fathom_tensor::kernels::pointwise::pointwise_forward_into;
use fathom_tensor::{ensure, Result, Tensor};
use rayon::prelude::*;

use crate::fastdepth::{check_input, decoder_skip, ConvBnAct, FastDepth};

/// One conv with its BatchNorm folded in: weight `[c_out, c_in/groups, k, k]`, bias `[c_out]`.
#[derive(Clone, Debug)]
pub struct FoldedConv {
    /// Layer name (`conv0`, `conv3.dw`, `decode_conv2.pw`, …).
    pub name: String,
    /// Folded weight, `c_out × (c_in/groups) × k × k`, row-major.
    pub weight: Vec<f32>,
    /// Folded bias, `c_out`.
    pub bias: Vec<f32>,
    /// Input channels.
    pub c_in: usize,
    /// Output channels.
    pub c_out: usize,
    /// Square kernel size.
    pub k: usize,
    /// Stride (both axes).
    pub stride: usize,
    /// Zero padding (all sides).
    pub pad: usize,
    /// Groups (`c_in` for a depthwise conv).
    pub groups: usize,
    /// The fused activation.
    pub act: Activation,
}

impl FoldedConv {
    /// Folds `unit`'s BatchNorm (running statistics) into its conv.
    pub fn fold(name: &str, unit: &ConvBnAct) -> Result<Self> {
        let w = unit.conv.weight.value();
        let s = w.shape().to_vec();
        let o = unit.conv.options;
        ensure!(
            s[2] == s[3]
                && o.stride.0 == o.stride.1
                && o.padding.iter().all(|&p| p == o.padding[0]),
            "FastDepthInfer",
            "{name}: only square kernels, strides and symmetric padding are supported"
        );
        let (c_out, per) = (s[0], s[1] * s[2] * s[3]);
        let bn = &unit.bn;
        let (g, b) = (bn.weight.value(), bn.bias.value());
        let (m, v) = (bn.running_mean.value(), bn.running_var.value());
        let mut weight = vec![0.0f32; c_out * per];
        let mut bias = vec![0.0f32; c_out];
        let conv_bias = unit.conv.bias.as_ref().map(|p| p.value());
        for co in 0..c_out {
            let scale = g.data()[co] as f64 / (v.data()[co] as f64 + bn.eps).sqrt();
            for (d, &x) in weight[co * per..][..per]
                .iter_mut()
                .zip(&w.data()[co * per..][..per])
            {
                *d = (x as f64 * scale) as f32;
            }
            let cb = conv_bias.as_ref().map_or(0.0, |t| t.data()[co] as f64);
            bias[co] = ((cb - m.data()[co] as f64) * scale + b.data()[co] as f64) as f32;
        }
        Ok(FoldedConv {
            name: name.to_string(),
            weight,
            bias,
            c_in: s[1] * o.groups,
            c_out,
            k: s[2],
            stride: o.stride.0,
            pad: o.padding[0],
            groups: o.groups,
            act: unit.act,
        })
    }

    /// True when this layer runs on the direct pointwise kernel
    /// ([`pointwise_forward_into`]) rather than the GEMM path: a 1×1, stride-1, unpadded,
    /// ungrouped conv with at most [`DIRECT_POINTWISE_MAX_C_IN`] input channels.
    pub fn direct_pointwise(&self) -> bool {
        self.k == 1
            && self.stride == 1
            && self.pad == 0
            && self.groups == 1
            && self.c_in <= DIRECT_POINTWISE_MAX_C_IN
    }

    /// The kernel geometry on an `n × c_in × h × w` input.
    pub fn geometry(&self, n: usize, h: usize, w: usize) -> Conv2dGeometry {
        Conv2dGeometry {
            n,
            c_in: self.c_in,
            h,
            w,
            c_out: self.c_out,
            kh: self.k,
            kw: self.k,
            stride: (self.stride, self.stride),
            padding: [self.pad; 4],
            dilation: (1, 1),
            groups: self.groups,
        }
    }
}

/// Pointwise convs with at most this many input channels run on the direct kernel
/// ([`pointwise_forward_into`]), the others on the packed GEMM. Measured on the 2-core AVX-512
/// development machine (2 threads, under load, 2026-12-14): direct vs GEMM 0.42 vs 1.36 ms for
/// 32→64 at 112², 0.38 vs 0.68 ms for 64→128 at 56², 0.79 vs 0.88 ms for 128→128 at 56², but
/// 0.73 vs 0.79 ms for 256→256 at 28² (GEMM ahead single-threaded) and 0.98 vs 0.59 ms for
/// 512→512 at 14².
pub const DIRECT_POINTWISE_MAX_C_IN: usize = 128;

/// Where a step reads or writes.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Slot {
    /// The caller's input tensor.
    Input,
    /// One of the plan's buffers.
    Buf(usize),
}

const A: Slot = Slot::Buf(0);
const B: Slot = Slot::Buf(1);
/// The buffers holding the skips `x1`, `x2`, `x3` …
const SKIP: [Slot; 3] = [Slot::Buf(2), Slot::Buf(3), Slot::Buf(4)];
/// … which are the outputs of these encoder blocks (0-based: `conv1`, `conv3`, `conv5`).
const SKIP_BLOCKS: [usize; 3] = [0, 2, 4];
const OUT_BUF: usize = 5;
const OUT: Slot = Slot::Buf(OUT_BUF);
const NBUF: usize = 6;

/// What a step computes.
#[derive(Clone, Debug)]
enum Op {
    /// Folded conv `layer` with this geometry.
    Conv { layer: usize, geo: Conv2dGeometry },
    /// Nearest ×2 upsample of `n × c × h × w`, plus the skip (`n × c × 2h × 2w`) if any.
    UpAdd {
        n: usize,
        c: usize,
        h: usize,
        w: usize,
        skip: Option<Slot>,
    },
}

#[derive(Clone, Debug)]
struct Step {
    name: String,
    op: Op,
    src: Slot,
    dst: Slot,
}

impl Step {
    fn output_len(&self) -> usize {
        match &self.op {
            Op::Conv { geo, .. } => geo.output_len(),
            Op::UpAdd { n, c, h, w, .. } => n * c * 4 * h * w,
        }
    }
}

/// The steps and buffers for one input shape.
struct Plan {
    shape: [usize; 4],
    steps: Vec<Step>,
    bufs: Vec<Vec<f32>>,
}

/// FastDepth compiled for inference (see the module documentation).
pub struct FastDepthInfer {
    layers: Vec<FoldedConv>,
    algo: ConvAlgo,
    plan: Option<Plan>,
}

/// `n × c × h × w` → `n × c × 2h × 2w` nearest-neighbour, plus `skip` when given.
fn upsample2_add(
    n: usize,
    c: usize,
    h: usize,
    w: usize,
    x: &[f32],
    skip: Option<&[f32]>,
    y: &mut [f32],
) {
    let (hw, ohw, ow) = (h * w, 4 * h * w, 2 * w);
    y[..n * c * ohw]
        .par_chunks_mut(ohw)
        .enumerate()
        .for_each(|(p, yp)| {
            let xp = &x[p * hw..][..hw];
            let sp = skip.map(|s| &s[p * ohw..][..ohw]);
            for i in 0..h {
                let xr = &xp[i * w..][..w];
                for a in 0..2 {
                    let o = (2 * i + a) * ow;
                    let yr = &mut yp[o..][..ow];
                    match sp {
                        Some(s) => {
                            let sr = &s[o..][..ow];
                            for ((d, s2), &v) in
                                yr.chunks_exact_mut(2).zip(sr.chunks_exact(2)).zip(xr)
                            {
                                d[0] = v + s2[0];
                                d[1] = v + s2[1];
                            }
                        }
                        None => {
                            for (d, &v) in yr.chunks_exact_mut(2).zip(xr) {
                                d[0] = v;
                                d[1] = v;
                            }
                        }
                    }
                }
            }
        });
}

impl FastDepthInfer {
    /// Compiles `model` (its current weights and BatchNorm running statistics; evaluation
    /// semantics whatever the model's mode) with the default algorithm choice
    /// ([`ConvAlgo::from_env`]).
    pub fn new(model: &FastDepth) -> Result<Self> {
        Self::with_algo(model, ConvAlgo::from_env())
    }

    /// [`FastDepthInfer::new`] with an explicit algorithm for the convs that could run either on
    /// im2col or on Winograd (none of FastDepth's layers qualify at present; kept for symmetry
    /// with the kernels).
    pub fn with_algo(model: &FastDepth, algo: ConvAlgo) -> Result<Self> {
        let layers = model
            .units()
            .into_iter()
            .map(|(name, u)| FoldedConv::fold(&name, u))
            .collect::<Result<Vec<_>>>()?;
        Ok(FastDepthInfer {
            layers,
            algo,
            plan: None,
        })
    }

    /// The folded layers in execution order.
    pub fn layers(&self) -> &[FoldedConv] {
        &self.layers
    }

    /// The steps for an `n × 3 × h × w` input.
    fn build_steps(&self, shape: [usize; 4]) -> Vec<Step> {
        let [n, _, mut h, mut w] = shape;
        let other = |s: Slot| if s == A { B } else { A };
        let mut steps = vec![];
        let conv = |steps: &mut Vec<Step>,
                    li: usize,
                    src: Slot,
                    dst: Slot,
                    h: &mut usize,
                    w: &mut usize| {
            let l = &self.layers[li];
            let geo = l.geometry(n, *h, *w);
            let (ho, wo) = geo.out_hw();
            steps.push(Step {
                name: l.name.clone(),
                op: Op::Conv { layer: li, geo },
                src,
                dst,
            });
            (*h, *w) = (ho, wo);
        };
        conv(&mut steps, 0, Slot::Input, A, &mut h, &mut w);
        let mut cur = A;
        let mut li = 1;
        for bi in 0..13 {
            let d = other(cur);
            conv(&mut steps, li, cur, d, &mut h, &mut w);
            let skip = SKIP_BLOCKS.iter().position(|&s| s == bi);
            let p = skip.map_or(other(d), |k| SKIP[k]);
            conv(&mut steps, li + 1, d, p, &mut h, &mut w);
            cur = p;
            li += 2;
        }
        for si in 0..5 {
            let d = other(cur);
            conv(&mut steps, li, cur, d, &mut h, &mut w);
            let p = other(d);
            conv(&mut steps, li + 1, d, p, &mut h, &mut w);
            let skip = decoder_skip(si).map(|b| {
                SKIP[SKIP_BLOCKS
                    .iter()
                    .position(|&s| s == b)
                    .expect("a skip block")]
            });
            let (mut src, mut c) = (p, self.layers[li + 1].c_out);
            let last = si == 4;
            if last {
                // The head is a per-pixel op (1×1 conv + bias + ReLU) and the last upsample adds
                // no skip, so the head runs at half resolution and its 1-channel output is
                // upsampled: bit-identical, 4× fewer head FLOPs, no full-resolution 32-channel map.
                debug_assert!(skip.is_none());
                let d = other(p);
                conv(&mut steps, li + 2, p, d, &mut h, &mut w);
                (src, c) = (d, self.layers[li + 2].c_out);
            }
            let u = if last { OUT } else { other(src) };
            steps.push(Step {
                name: format!("decode_conv{}.up", si + 1),
                op: Op::UpAdd { n, c, h, w, skip },
                src,
                dst: u,
            });
            (h, w) = (2 * h, 2 * w);
            cur = u;
            li += 2;
        }
        debug_assert_eq!(li + 1, self.layers.len());
        let _ = cur; // the last stage wrote OUT
        steps
    }

    /// Builds the plan (steps and buffers) for an `n × 3 × h × w` input.
    fn build_plan(&self, shape: [usize; 4]) -> Plan {
        let steps = self.build_steps(shape);
        let mut lens = [0usize; NBUF];
        for s in &steps {
            if let Slot::Buf(b) = s.dst {
                lens[b] = lens[b].max(s.output_len());
            }
        }
        Plan {
            shape,
            steps,
            bufs: lens.iter().map(|&l| vec![0.0f32; l]).collect(),
        }
    }

    /// Makes sure the plan matches `shape`.
    fn prepare(&mut self, shape: &[usize]) -> Result<()> {
        check_input(shape)?;
        let shape = [shape[0], shape[1], shape[2], shape[3]];
        if self.plan.as_ref().map(|p| p.shape) != Some(shape) {
            self.plan = Some(self.build_plan(shape));
        }
        Ok(())
    }

    /// Runs step `i` of the current plan on `input`.
    fn run_step(&mut self, i: usize, input: &[f32]) -> Result<()> {
        let plan = self.plan.as_mut().expect("prepared");
        let step = &plan.steps[i];
        let Slot::Buf(di) = step.dst else {
            unreachable!("no step writes the input")
        };
        let len = step.output_len();
        let mut out = std::mem::take(&mut plan.bufs[di]);
        let bufs = &plan.bufs;
        let get = |s: Slot| -> &[f32] {
            match s {
                Slot::Input => input,
                Slot::Buf(b) => &bufs[b],
            }
        };
        let r = match &step.op {
            Op::Conv { layer, geo } => {
                let l = &self.layers[*layer];
                let x = &get(step.src)[..geo.input_len()];
                let y = &mut out[..len];
                if l.direct_pointwise() {
                    let hw = geo.h * geo.w;
                    pointwise_forward_into(
                        geo.n,
                        l.c_in,
                        l.c_out,
                        hw,
                        x,
                        &l.weight,
                        Some(&l.bias),
                        l.act,
                        y,
                    )
                } else {
                    conv2d_forward_into(geo, x, &l.weight, Some(&l.bias), l.act, self.algo, y)
                }
            }
            Op::UpAdd { n, c, h, w, skip } => {
                let x = &get(step.src)[..n * c * h * w];
                let s = skip.map(|s| &get(s)[..len]);
                upsample2_add(*n, *c, *h, *w, x, s, &mut out[..len]);
                Ok(())
            }
        };
        plan.bufs[di] = out;
        r
    }

    fn output(&self) -> Result<Tensor<f32>> {
        let plan = self.plan.as_ref().expect("prepared");
        let [n, _, h, w] = plan.shape;
        Tensor::from_slice(&plan.bufs[OUT_BUF][..n * h * w], &[n, 1, h, w])
    }

    /// Depth for an `N × 3 × H × W` RGB batch (H, W multiples of 32): `N × 1 × H × W`, equal (up to
    /// float rounding) to the model's evaluation-mode forward.
    pub fn infer(&mut self, rgb: &Tensor<f32>) -> Result<Tensor<f32>> {
        self.prepare(rgb.shape())?;
        let steps = self.plan.as_ref().expect("prepared").steps.len();
        for i in 0..steps {
            self.run_step(i, rgb.data())?;
        }
        self.output()
    }

    /// Per-layer timing: runs the whole network `runs` times (after one untimed warm-up run),
    /// timing every step on its own, and returns `(layer name, median milliseconds)` in execution
    /// order. Names are the folded layers' (`conv0`, `conv1.dw`, `conv1.pw`, …, `decode_conv6`)
    /// plus `decode_convI.up` for the fused upsample + skip after decoder stage I; the last two
    /// steps are `decode_conv6` (at half resolution) and `decode_conv5.up` (of its 1-channel
    /// output), see the module documentation.
    pub fn profile(&mut self, rgb: &Tensor<f32>, runs: usize) -> Result<Vec<(String, f64)>> {
        self.infer(rgb)?;
        let steps = self.plan.as_ref().expect("prepared").steps.len();
        let mut times = vec![Vec::with_capacity(runs); steps];
        for _ in 0..runs.max(1) {
            for (i, t) in times.iter_mut().enumerate() {
                let t0 = Instant::now();
                self.run_step(i, rgb.data())?;
                t.push(t0.elapsed().as_secs_f64() * 1e3);
            }
        }
        let plan = self.plan.as_ref().expect("prepared");
        Ok(plan
            .steps
            .iter()
            .zip(times)
            .map(|(s, mut t)| {
                t.sort_by(|a, b| a.total_cmp(b));
                (s.name.clone(), t[t.len() / 2])
            })
            .collect())
    }

    /// Forward floating-point operations of the convs for an `n × 3 × h × w` input (the
    /// upsample/add passes are not counted).
    pub fn flops(&self, n: usize, h: usize, w: usize) -> Result<f64> {
        check_input(&[n, 3, h, w])?;
        Ok(self
            .build_steps([n, 3, h, w])
            .iter()
            .map(|s| match &s.op {
                Op::Conv { geo, .. } => geo.flops(),
                Op::UpAdd { .. } => 0.0,
            })
            .sum())
    }
}
