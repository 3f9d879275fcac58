//! Channels-last against NCHW for the convolutions of a depthwise-separable network at batch 1.
//!
//! ```text
//! cargo run --release --example bench_channels_last -- [--runs N]
//! ```
//! For each case, the NCHW inference conv (`Tensor::conv2d_fused` on an NCHW input) and the
//! channels-last one (`Tensor::conv2d_inference` on a channels-last input, under
//! `with_channels_last(true)`) are called alternately, `--runs` times each (300 unless given),
//! with a ReLU epilogue; the table shows the minimum and the median in µs. Threads:
//! `RAYON_NUM_THREADS` (default: all cores). The figures in `docs/conv_algorithms.md`,
//! "Channels-last inference", come from it.

use std::hint::black_box;
use std::time::Instant;

use fathom::tensor::kernels::conv::{with_channels_last, Activation};
use fathom::tensor::ops::nn::Conv2dOptions;
use fathom::tensor::{Rng, Tensor};

/// Keeps freed tensor buffers for reuse (see `fathom::tensor::memory`).
#[global_allocator]
static ALLOC: fathom::tensor::memory::CachingAllocator = fathom::tensor::memory::CachingAllocator;

/// One conv: input channels, output channels (equal for a depthwise one), kernel size, stride,
/// input side, depthwise or 1×1.
struct Case {
    c_in: usize,
    c_out: usize,
    k: usize,
    stride: usize,
    side: usize,
    depthwise: bool,
}

/// FastDepth's shapes: its encoder's and decoder's depthwise convs and some of its 1×1 convs.
fn cases() -> Vec<Case> {
    let dw = |c, k, stride, side| Case {
        c_in: c,
        c_out: c,
        k,
        stride,
        side,
        depthwise: true,
    };
    let pw = |c_in, c_out, side| Case {
        c_in,
        c_out,
        k: 1,
        stride: 1,
        side,
        depthwise: false,
    };
    vec![
        dw(1024, 5, 1, 7),
        dw(512, 3, 1, 14),
        dw(64, 3, 2, 112),
        dw(32, 3, 1, 112),
        dw(64, 5, 1, 112),
        dw(128, 5, 1, 56),
        pw(1024, 1024, 7),
        pw(512, 512, 14),
        pw(32, 64, 112),
        pw(64, 128, 56),
    ]
}

/// Minimum and median of `samples` (µs).
fn min_median(mut samples: Vec<f64>) -> (f64, f64) {
    samples.sort_by(f64::total_cmp);
    (samples[0], samples[samples.len() / 2])
}

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let runs = args
        .iter()
        .position(|a| a == "--runs")
        .and_then(|i| args.get(i + 1))
        .map_or(300, |v| v.parse().expect("--runs takes a number"));
    println!(
        "batch 1, {} threads, ReLU epilogue, µs (min / median of {runs} alternated calls)",
        rayon::current_num_threads()
    );
    println!("| conv | NCHW | channels-last |\n|---|---:|---:|");
    let mut rng = Rng::seed(1);
    for c in cases() {
        let (s, groups) = (c.side, if c.depthwise { c.c_in } else { 1 });
        let x = Tensor::<f32>::randn(&[1, c.c_in, s, s], 0.0, 1.0, &mut rng);
        let w = Tensor::<f32>::randn(&[c.c_out, c.c_in / groups, c.k, c.k], 0.0, 0.1, &mut rng);
        let b = Tensor::<f32>::randn(&[c.c_out], 0.0, 0.1, &mut rng);
        let o = Conv2dOptions {
            stride: (c.stride, c.stride),
            padding: [c.k / 2; 4],
            dilation: (1, 1),
            groups,
        };
        let x_cl = x.to_channels_last().expect("a 4-D input");
        let (mut nchw, mut cl) = (Vec::new(), Vec::new());
        with_channels_last(true, || {
            for i in 0..runs + 5 {
                let t = Instant::now();
                black_box(x.conv2d_fused(&w, Some(&b), &o, Activation::Relu).unwrap());
                let a = t.elapsed().as_secs_f64() * 1e6;
                let t = Instant::now();
                black_box(
                    x_cl.conv2d_inference(&w, Some(&b), &o, Activation::Relu)
                        .unwrap(),
                );
                let d = t.elapsed().as_secs_f64() * 1e6;
                if i >= 5 {
                    nchw.push(a);
                    cl.push(d);
                }
            }
        });
        let ((a0, a1), (d0, d1)) = (min_median(nchw), min_median(cl));
        let what = if c.depthwise {
            let st = if c.stride > 1 { " stride 2" } else { "" };
            format!("depthwise {}, {k}×{k}{st}, {s}×{s}", c.c_in, k = c.k)
        } else {
            format!("1×1 {}→{}, {s}×{s}", c.c_in, c.c_out)
        };
        println!("| {what} | {a0:.0} / {a1:.0} | {d0:.0} / {d1:.0} |");
    }
}
