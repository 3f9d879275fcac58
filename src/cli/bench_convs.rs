//! `fathom bench --convs`: every distinct forward convolution of a model, timed on each algorithm.
//!
//! The geometries come from one batch-1 inference and one training forward
//! ([`record_geometries`]); each distinct non-depthwise one is run on random data with tiled
//! im2col + GEMM and, where they apply, Winograd F(2×2, 3×3) and F(4×4, 3×3), and the table shows which one the
//! automatic rule ([`ConvAlgo::Auto`]) picks. This is the measurement behind that rule
//! (`docs/conv_algorithms.md`).

use std::time::Instant;

use fathom::tensor::kernels::conv::{
    conv2d_forward_with_algo, record_geometries, Activation, Conv2dGeometry, ConvAlgo, ConvKernel,
};
use fathom::tensor::{Result, Rng};

/// The distinct geometries of `all` with their counts, in order of first appearance.
fn distinct(all: &[Conv2dGeometry]) -> Vec<(Conv2dGeometry, usize)> {
    let mut out: Vec<(Conv2dGeometry, usize)> = vec![];
    for g in all {
        match out.iter_mut().find(|(h, _)| h == g) {
            Some((_, n)) => *n += 1,
            None => out.push((*g, 1)),
        }
    }
    out
}

/// Median milliseconds of `runs` forward passes of `g` on `algo` (after one untimed pass).
fn time_algo(g: &Conv2dGeometry, algo: ConvAlgo, runs: usize) -> Result<f64> {
    let mut rng = Rng::seed(7);
    let x = rng.uniform_vec::<f32>(g.input_len(), -1.0, 1.0);
    let w = rng.uniform_vec::<f32>(g.weight_len(), -1.0, 1.0);
    let b = vec![0.1f32; g.c_out];
    let mut t = Vec::with_capacity(runs);
    for i in 0..=runs {
        let t0 = Instant::now();
        std::hint::black_box(conv2d_forward_with_algo(
            g,
            &x,
            &w,
            Some(&b),
            Activation::Relu,
            algo,
        )?);
        if i > 0 {
            t.push(t0.elapsed().as_secs_f64() * 1e3);
        }
    }
    t.sort_by(|a, b| a.total_cmp(b));
    Ok(t[t.len() / 2])
}

/// One row of the table.
struct Row {
    phase: &'static str,
    g: Conv2dGeometry,
    count: usize,
    im2col_ms: f64,
    winograd_ms: Option<f64>,
    winograd4_ms: Option<f64>,
    auto: ConvKernel,
}

impl Row {
    fn auto_ms(&self) -> f64 {
        match (self.auto, self.winograd_ms, self.winograd4_ms) {
            (ConvKernel::WinogradF2, Some(w), _) => w,
            (ConvKernel::WinogradF4, _, Some(w)) => w,
            _ => self.im2col_ms,
        }
    }
    fn best_ms(&self) -> f64 {
        [self.winograd_ms, self.winograd4_ms]
            .into_iter()
            .flatten()
            .fold(self.im2col_ms, f64::min)
    }
}

/// The name of a kernel in the table and the JSON rows: the value of `FATHOM_CONV_ALGO` that
/// forces it.
fn kernel_name(k: ConvKernel) -> &'static str {
    match k {
        ConvKernel::Im2col => "im2col",
        ConvKernel::WinogradF2 => "winograd",
        ConvKernel::WinogradF4 => "winograd4",
    }
}

/// Records the convolutions of `inference` and `train_forward`, times each distinct one and
/// prints the table (or JSON rows).
pub fn run(
    inference: impl FnOnce() -> Result<()>,
    train_forward: impl FnOnce() -> Result<()>,
    runs: usize,
    json: bool,
) -> Result<()> {
    let (r, inf) = record_geometries(inference);
    r?;
    let (r, train) = record_geometries(train_forward);
    r?;
    let mut rows = vec![];
    for (phase, all) in [("inference", &inf), ("train forward", &train)] {
        for (g, count) in distinct(all) {
            if g.is_depthwise() {
                continue;
            }
            let (winograd_ms, winograd4_ms) = if g.uses_winograd(ConvAlgo::Winograd) {
                (
                    Some(time_algo(&g, ConvAlgo::Winograd, runs)?),
                    Some(time_algo(&g, ConvAlgo::Winograd4, runs)?),
                )
            } else {
                (None, None)
            };
            rows.push(Row {
                phase,
                g,
                count,
                im2col_ms: time_algo(&g, ConvAlgo::Im2col, runs)?,
                winograd_ms,
                winograd4_ms,
                auto: g.forward_kernel(ConvAlgo::Auto),
            });
        }
    }
    if json {
        let j: Vec<_> = rows
            .iter()
            .map(|r| {
                serde_json::json!({
                    "phase": r.phase, "count": r.count, "geometry": r.g.describe(),
                    "gflop": r.g.flops() / 1e9, "im2col_ms": r.im2col_ms,
                    "winograd_ms": r.winograd_ms, "winograd4_ms": r.winograd4_ms,
                    "auto": kernel_name(r.auto),
                })
            })
            .collect();
        println!("{}", serde_json::Value::Array(j));
        return Ok(());
    }
    println!(
        "{:<14} {:>5}  {:<44} {:>10} {:>8} {:>12} {:>12}  {:<9}",
        "phase",
        "calls",
        "conv (N, C_in→C_out, k, stride, H×W)",
        "im2col ms",
        "GFLOP/s",
        "winograd ms",
        "winograd4 ms",
        "auto"
    );
    for r in &rows {
        let g = &r.g;
        let shape = format!(
            "{}, {}→{}, {}×{}, s{}, {}×{}{}",
            g.n,
            g.c_in,
            g.c_out,
            g.kh,
            g.kw,
            g.stride.0,
            g.h,
            g.w,
            if g.groups > 1 {
                format!(", groups {}", g.groups)
            } else {
                String::new()
            }
        );
        println!(
            "{:<14} {:>5}  {:<44} {:>10.3} {:>8.1} {:>12} {:>12}  {:<9}",
            r.phase,
            r.count,
            shape,
            r.im2col_ms,
            g.flops() / r.im2col_ms / 1e6,
            r.winograd_ms.map_or("-".into(), |w| format!("{w:.3}")),
            r.winograd4_ms.map_or("-".into(), |w| format!("{w:.3}")),
            kernel_name(r.auto)
        );
    }
    for phase in ["inference", "train forward"] {
        let sum = |f: &dyn Fn(&Row) -> f64| -> f64 {
            rows.iter()
                .filter(|r| r.phase == phase)
                .map(|r| f(r) * r.count as f64)
                .sum()
        };
        println!(
            "{phase}: {:.2} ms on the automatic choice, {:.2} ms on the fastest kernel per conv",
            sum(&|r| r.auto_ms()),
            sum(&|r| r.best_ms())
        );
    }
    Ok(())
}
