//! Peak memory of one forward+backward pass of a ResNet-34-sized network (conv + batch norm +
//! ReLU + residual adds, 21.8 M parameters) at batch 8, 224×224, f32.
//!
//! ```text
//! cargo run --release --example memory_resnet34
//! ```
//! Prints the resident set before the pass, the peak during it (VmHWM) and the time taken.
//! `tools/bench/memory_resnet34.py` runs the same graph in PyTorch for the comparison.

use std::time::Instant;

use fathom::autograd::Var;
use fathom::tensor::ops::nn::{Conv2dOptions, Pool2dOptions};
use fathom::tensor::{Result, Rng, Tensor};

/// Keeps freed tensor buffers for reuse (see `fathom::tensor::memory`).
#[global_allocator]
static ALLOC: fathom::tensor::memory::CachingAllocator = fathom::tensor::memory::CachingAllocator;

fn status_kb(key: &str) -> u64 {
    let s = std::fs::read_to_string("/proc/self/status").unwrap_or_default();
    s.lines()
        .find(|l| l.starts_with(key))
        .and_then(|l| l.split_whitespace().nth(1))
        .and_then(|v| v.parse().ok())
        .unwrap_or(0)
}

/// Conv weights (He-normal), BN affine parameters: everything the pass differentiates.
struct Params {
    rng: Rng,
    all: Vec<Var<f32>>,
}

impl Params {
    fn conv(&mut self, c_out: usize, c_in: usize, k: usize) -> Var<f32> {
        let std = (2.0 / (c_in * k * k) as f64).sqrt();
        let v = Var::param(Tensor::randn(&[c_out, c_in, k, k], 0.0, std, &mut self.rng));
        self.all.push(v.clone());
        v
    }
    fn bn(&mut self, c: usize) -> (Var<f32>, Var<f32>) {
        let (g, b) = (
            Var::param(Tensor::ones(&[c])),
            Var::param(Tensor::zeros(&[c])),
        );
        self.all.extend([g.clone(), b.clone()]);
        (g, b)
    }
}

fn conv_bn(
    p: &mut Params,
    x: &Var<f32>,
    c_out: usize,
    k: usize,
    stride: usize,
    relu: bool,
) -> Result<Var<f32>> {
    let w = p.conv(c_out, x.shape()[1], k);
    let (g, b) = p.bn(c_out);
    let y = x.conv2d(
        &w,
        None,
        &Conv2dOptions::new().stride(stride).padding(k / 2),
    )?;
    let y = y.batch_norm_train(Some((&g, &b)), 1e-5)?.0;
    Ok(if relu { y.relu() } else { y })
}

/// A basic residual block (two 3×3 convs), with a 1×1 projection when the shape changes.
fn block(p: &mut Params, x: &Var<f32>, c_out: usize, stride: usize) -> Result<Var<f32>> {
    let h = conv_bn(p, x, c_out, 3, stride, true)?;
    let h = conv_bn(p, &h, c_out, 3, 1, false)?;
    let skip = if stride != 1 || x.shape()[1] != c_out {
        conv_bn(p, x, c_out, 1, stride, false)?
    } else {
        x.clone()
    };
    Ok(h.add(&skip)?.relu())
}

fn main() -> Result<()> {
    fathom::tensor::threads::init();
    let before = status_kb("VmRSS:");
    let mut p = Params {
        rng: Rng::seed(0),
        all: vec![],
    };
    let x = Var::constant(Tensor::rand_uniform(
        &[8, 3, 224, 224],
        0.0,
        1.0,
        &mut Rng::seed(1),
    ));
    let t = Instant::now();
    let mut h = conv_bn(&mut p, &x, 64, 7, 2, true)?;
    h = h.max_pool2d(&Pool2dOptions::new(3).stride(2).padding(1))?;
    for (c, n, s) in [(64, 3, 1), (128, 4, 2), (256, 6, 2), (512, 3, 2)] {
        for i in 0..n {
            h = block(&mut p, &h, c, if i == 0 { s } else { 1 })?;
        }
    }
    let feat = h.global_avg_pool2d()?.reshape(&[8, 512])?;
    let fc = Var::param(Tensor::randn(&[512, 1000], 0.0, 0.01, &mut p.rng));
    p.all.push(fc.clone());
    let loss = feat.matmul(&fc)?.square().mean_all();
    let fwd = t.elapsed().as_secs_f64();
    let grads = loss.backward()?;
    let total = t.elapsed().as_secs_f64();
    let n_params: usize = p.all.iter().map(|v| v.value().numel()).sum();
    assert_eq!(
        grads.len(),
        p.all.len(),
        "every parameter receives a gradient"
    );
    println!(
        "fathom resnet34-sized fwd+bwd, batch 8, 224x224, f32: {n_params} parameters, {} threads",
        rayon::current_num_threads()
    );
    println!("rss before: {:.0} MiB", before as f64 / 1024.0);
    println!(
        "peak rss (VmHWM): {:.0} MiB",
        status_kb("VmHWM:") as f64 / 1024.0
    );
    println!(
        "forward {fwd:.2} s, forward+backward {total:.2} s, loss {:.5}",
        loss.value().item()?
    );
    Ok(())
}
