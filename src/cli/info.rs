//! `fathom info` (a model's layer table) and `fathom bench` (training-step and inference timings).

use std::time::Instant;

use fathom::autograd::no_grad;
use fathom::autograd::profile::{profile, region, Profile};
use fathom::data::{Batch, Intrinsics};
use fathom::experiment::zoo::COMPLETION_MODELS;
use fathom::experiment::{task_for_benchmark, ModelConfig};
use fathom::nn::optim::{Adam, AdamConfig, Optimizer};
use fathom::nn::{named_parameters, parameter_count};
use fathom::tensor::{Result, Rng, Tensor};

use super::common::{model_names, rgb_batch, task_for};

/// Arguments of `fathom info`.
#[derive(clap::Args, Debug)]
pub struct Args {
    /// Model name (without one, lists the models).
    #[arg(value_parser = model_names())]
    model: Option<String>,
    /// Input height.
    #[arg(long, default_value_t = 224)]
    height: usize,
    /// Input width.
    #[arg(long, default_value_t = 224)]
    width: usize,
    /// Print one JSON object (modules, ops, totals; or the model list) instead of tables.
    #[arg(long)]
    json: bool,
}

/// Runs `fathom info`.
pub fn run(a: Args) -> Result<()> {
    let Some(name) = a.model else {
        if a.json {
            let models: Vec<_> = fathom::experiment::MODELS
                .iter()
                .map(|(n, d)| serde_json::json!({"name": n, "description": d}))
                .collect();
            println!("{}", serde_json::json!({ "models": models }));
            return Ok(());
        }
        println!("models:");
        for (n, d) in fathom::experiment::MODELS {
            println!("  {n:<14} {d}");
        }
        return Ok(());
    };
    let task = task_for(&name, None, a.height, a.width, 0.0)?;
    // Parameters grouped by their module (the name up to the last dot).
    let mut rows: Vec<(String, usize, Vec<usize>)> = vec![];
    for (n, p) in named_parameters(task.module()) {
        let module = n
            .rsplit_once('.')
            .map(|(m, _)| m.to_string())
            .unwrap_or_default();
        match rows.last_mut() {
            Some((m, c, _)) if *m == module => *c += p.numel(),
            _ => rows.push((module, p.numel(), p.shape())),
        }
    }
    task.module().set_training(false);
    let x = Tensor::<f32>::zeros(&[1, 3, a.height, a.width]);
    let mut batch = rgb_batch(x, None)?;
    if COMPLETION_MODELS.contains(&name.as_str()) {
        with_completion_inputs(&mut batch, &mut Rng::seed(0))?;
    }
    let t = Instant::now();
    fathom::tensor::flops::reset();
    let (y, ops) = fathom::autograd::trace::trace(|| no_grad(|| task.predict(&batch)));
    let y = y?;
    let forward_ms = t.elapsed().as_secs_f64() * 1e3;
    let flops = fathom::tensor::flops::read() as f64;
    let parameters = parameter_count(task.module());
    if a.json {
        let v = serde_json::json!({
            "model": name,
            "input": [1, 3, a.height, a.width],
            "parameters": parameters,
            "modules": rows.iter().map(|(m, c, s)| serde_json::json!({
                "module": m, "parameters": c, "first_weight_shape": s,
            })).collect::<Vec<_>>(),
            "ops": ops.iter().map(|e| serde_json::json!({
                "op": e.op, "shape": e.shape, "flops": e.flops,
            })).collect::<Vec<_>>(),
            "output": y.shape(),
            "flops": flops,
            "forward_ms": forward_ms,
        });
        println!("{v}");
        return Ok(());
    }
    println!("{name} at 1×3×{}×{}", a.height, a.width);
    println!("{:<40} {:>12}   first weight shape", "module", "parameters");
    for (m, c, s) in &rows {
        println!("{m:<40} {c:>12}   {s:?}");
    }
    println!("\nforward, op by op (output shape, MFLOP of convolutions and matrix products):");
    println!("{:>4}  {:<18} {:<22} {:>10}", "#", "op", "output", "MFLOP");
    for (i, e) in ops.iter().enumerate() {
        let shape = format!("{:?}", e.shape);
        let mf = if e.flops > 0 {
            format!("{:.2}", e.flops as f64 / 1e6)
        } else {
            String::new()
        };
        println!("{i:>4}  {:<18} {shape:<22} {mf:>10}", e.op);
    }
    println!();
    println!(
        "total parameters: {parameters}\noutput: {:?}\nforward: {:.3} GFLOP in convolutions and matrix products ({:.3} GMAC), one forward {forward_ms:.1} ms",
        y.shape(),
        flops / 1e9,
        flops / 2e9,
    );
    Ok(())
}

/// Arguments of `fathom bench`.
#[derive(clap::Args, Debug)]
pub struct BenchArgs {
    /// Model name.
    #[arg(value_parser = model_names())]
    model: String,
    /// Model variant (`model.variant`: the KD student's `baseline`, `kd`, `kd-gtm`,
    /// `kd-gtm-glfm`, `kd-gtm-paper`, `kd-gtm-glfm-paper`); a distilling variant's training step
    /// runs a randomly initialised UwDepth teacher.
    #[arg(long, default_value = "")]
    variant: String,
    /// Input height.
    #[arg(long, default_value_t = 224)]
    height: usize,
    /// Input width.
    #[arg(long, default_value_t = 224)]
    width: usize,
    /// Batch size of the training step.
    #[arg(long, default_value_t = 8)]
    batch: usize,
    /// Timed runs (the median is reported).
    #[arg(long, default_value_t = 10)]
    runs: usize,
    /// Timed training steps (default: the smaller of `--runs` and 5).
    #[arg(long)]
    train_runs: Option<usize>,
    /// Also print a per-op profile (calls, time, allocations; forward and backward) of one
    /// training step and of one inference.
    #[arg(long)]
    profile: bool,
    /// Print one JSON object instead of text.
    #[arg(long)]
    json: bool,
    /// Run the reference path: no BatchNorm folded into its conv, no activation fused into a
    /// BatchNorm (`nn::layers::unfused`), to measure what the fusions buy
    #[arg(long)]
    unfused: bool,
    /// Instead of the timings: every distinct forward convolution of one inference and one
    /// training forward, timed on im2col + GEMM and on Winograd, with the automatic rule's pick
    #[arg(long, conflicts_with_all = ["profile", "unfused"])]
    convs: bool,
}

fn median_ms(mut v: Vec<f64>) -> f64 {
    v.sort_by(|a, b| a.total_cmp(b));
    v[v.len() / 2] * 1e3
}

/// A memory figure of this process from `/proc/self/status` (`VmRSS`, `VmHWM`), in MiB; `None`
/// where the file does not exist (not Linux).
fn proc_status_mib(field: &str) -> Option<f64> {
    let status = std::fs::read_to_string("/proc/self/status").ok()?;
    let line = status.lines().find(|l| l.starts_with(field))?;
    let kib: f64 = line.split_whitespace().nth(1)?.parse().ok()?;
    Some(kib / 1024.0)
}

/// A profile as JSON rows (times in ms, sizes in bytes).
fn profile_json(p: &Profile) -> serde_json::Value {
    let phase = |s: &fathom::autograd::profile::PhaseStats| {
        serde_json::json!({
            "calls": s.calls,
            "ms": s.seconds * 1e3,
            "allocations": s.alloc.allocations,
            "bytes": s.alloc.bytes,
        })
    };
    serde_json::json!({
        "total_ms": p.total_seconds * 1e3,
        "allocations": p.total_alloc.allocations,
        "bytes": p.total_alloc.bytes,
        "ops": p.ops.iter().map(|r| serde_json::json!({
            "op": r.op,
            "forward": phase(&r.forward),
            "backward": phase(&r.backward),
        })).collect::<Vec<_>>(),
    })
}

/// Runs `fathom bench`.
pub fn bench(a: BenchArgs) -> Result<()> {
    if a.unfused {
        fathom::nn::layers::unfused(|| bench_timed(a))
    } else {
        bench_timed(a)
    }
}

/// The benchmark's training batch: random RGB, a constant 2 m depth, every pixel valid; for a
/// depth-completion model the inputs of [`with_completion_inputs`].
fn training_batch(a: &BenchArgs, rng: &mut Rng) -> Result<Batch> {
    let mut batch = rgb_batch(
        Tensor::rand_uniform(&[a.batch, 3, a.height, a.width], 0.0, 1.0, rng),
        None,
    )?;
    batch.depth = Tensor::full(&[a.batch, 1, a.height, a.width], 2.0);
    batch.mask = Tensor::ones(&[a.batch, 1, a.height, a.width]);
    if COMPLETION_MODELS.contains(&a.model.as_str()) {
        with_completion_inputs(&mut batch, rng)?;
    }
    Ok(batch)
}

/// A tabletop-like completion problem on `batch`: ground truth uniform in 0.4–0.9 m, the raw
/// depth equal to it but missing on a fifth of the pixels, the left third of the image an
/// object, and intrinsics of a 60° horizontal field of view.
fn with_completion_inputs(batch: &mut Batch, rng: &mut Rng) -> Result<()> {
    let shape = batch.depth.shape().to_vec();
    let (h, w) = (shape[2], shape[3]);
    batch.depth = Tensor::rand_uniform(&shape, 0.4, 0.9, rng);
    let holes = Tensor::<f32>::rand_uniform(&shape, 0.0, 1.0, rng);
    let raw = batch.depth.data().iter().zip(holes.data());
    let raw = raw.map(|(&d, &u)| if u < 0.2 { 0.0 } else { d }).collect();
    batch.raw_depth = Some(Tensor::from_vec(raw, &shape)?);
    let objects = (0..shape.iter().product::<usize>()).map(|i| ((i % w) < w / 3) as u8 as f32);
    batch.object_mask = Some(Tensor::from_vec(objects.collect(), &shape)?);
    let f = w as f64 / (2.0 * (30f64).to_radians().tan());
    let k = Intrinsics {
        fx: f,
        fy: f,
        cx: (w as f64 - 1.0) / 2.0,
        cy: (h as f64 - 1.0) / 2.0,
    };
    batch.intrinsics = vec![Some(k); shape[0]];
    Ok(())
}

/// The timings and profiles of `fathom bench`.
fn bench_timed(a: BenchArgs) -> Result<()> {
    let model = ModelConfig {
        name: a.model.clone(),
        variant: a.variant.clone(),
        ..ModelConfig::default()
    };
    let mut task = task_for_benchmark(&model, a.height, a.width)?;
    let mut rng = Rng::seed(0);
    let runs = a.runs.max(1);
    task.module().set_training(false);
    let mut one = rgb_batch(
        Tensor::rand_uniform(&[1, 3, a.height, a.width], 0.0, 1.0, &mut rng),
        None,
    )?;
    if COMPLETION_MODELS.contains(&a.model.as_str()) {
        with_completion_inputs(&mut one, &mut rng)?;
    }
    if a.convs {
        let batch = training_batch(&a, &mut rng)?;
        let task = std::cell::RefCell::new(task);
        return super::bench_convs::run(
            || no_grad(|| task.borrow_mut().predict(&one)).map(|_| ()),
            || {
                let mut t = task.borrow_mut();
                t.module().set_training(true);
                t.loss(&batch).map(|_| ())
            },
            runs,
            a.json,
        );
    }
    let mut inf = vec![];
    for i in 0..runs + 2 {
        let t = Instant::now();
        no_grad(|| task.predict(&one))?;
        if i >= 2 {
            inf.push(t.elapsed().as_secs_f64());
        }
    }
    let inf_profile = a
        .profile
        .then(|| profile(|| no_grad(|| task.predict(&one))))
        .map(|(r, p)| r.map(|_| p))
        .transpose()?;
    task.module().set_training(true);
    // Blocks cached for the batch-1 inference fit no training buffer: hand them back, so that the
    // training step's peak memory is its own.
    fathom::tensor::memory::release_cache();
    let batch = training_batch(&a, &mut rng)?;
    let params: Vec<_> = named_parameters(task.module())
        .into_iter()
        .map(|(_, p)| p)
        .collect();
    let mut opt = Adam::new(params, AdamConfig::adam(1e-5));
    // A task with its own step (a GAN: both networks' updates) is timed through it.
    let mut step = || -> Result<()> {
        if let Some(outcome) = task.custom_step(&batch, 0, 1.0) {
            return outcome.map(|_| ());
        }
        let out = task.loss(&batch)?;
        let g = out.loss.backward()?;
        region("adam step", || opt.step(&g))
    };
    let rss_before_train = proc_status_mib("VmRSS");
    let live_before_train = mib(fathom::tensor::memory::live_bytes());
    fathom::tensor::memory::reset_peak_live();
    let mut train = vec![];
    for i in 0..a.train_runs.unwrap_or(runs.min(5)).max(1) + 1 {
        let t = Instant::now();
        step()?;
        if i >= 1 {
            train.push(t.elapsed().as_secs_f64());
        }
    }
    let train_profile = a
        .profile
        .then(|| profile(&mut step))
        .map(|(r, p)| r.map(|_| p))
        .transpose()?;
    let peak_live_train = mib(fathom::tensor::memory::peak_live_bytes());
    let threads = rayon::current_num_threads();
    let simd = format!("{:?}", fathom::tensor::kernels::simd::level()).to_lowercase();
    let (im, tm) = (median_ms(inf), median_ms(train));
    if a.json {
        let mut j = serde_json::json!({
            "model": a.model,
            "variant": a.variant,
            "height": a.height,
            "width": a.width,
            "batch": a.batch,
            "threads": threads,
            "simd": simd,
            "unfused": a.unfused,
            "inference_ms": im,
            "train_step_ms": tm,
            "train_images_per_s": a.batch as f64 / tm * 1e3,
            "rss_before_train_mib": rss_before_train,
            "peak_rss_mib": proc_status_mib("VmHWM"),
        });
        if fathom::tensor::memory::is_counting() {
            j["live_before_train_mib"] = live_before_train.into();
            j["peak_live_train_mib"] = peak_live_train.into();
        }
        if let (Some(ip), Some(tp)) = (&inf_profile, &train_profile) {
            j["inference_profile"] = profile_json(ip);
            j["train_profile"] = profile_json(tp);
        }
        println!("{j}");
        return Ok(());
    }
    println!(
        "{} at {}×{} on {threads} threads, {simd} kernels (medians)",
        task.name(),
        a.height,
        a.width
    );
    println!("  inference, batch 1, eval mode (graph-free): {im:.2} ms");
    println!(
        "  training step, batch {} (forward + backward + Adam): {tm:.1} ms ({:.1} images/s)",
        a.batch,
        a.batch as f64 / tm * 1e3
    );
    if let (Some(before), Some(peak)) = (rss_before_train, proc_status_mib("VmHWM")) {
        println!("  resident memory: {before:.0} MiB before training, peak {peak:.0} MiB");
    }
    if fathom::tensor::memory::is_counting() {
        println!(
            "  live (allocated, not yet freed) memory: {live_before_train:.0} MiB before training, \
             peak {peak_live_train:.0} MiB during it"
        );
    }
    if let (Some(ip), Some(tp)) = (&inf_profile, &train_profile) {
        if !fathom::tensor::memory::is_counting() {
            println!("  (allocation counts need the counting allocator of the fathom binary)");
        }
        println!("\nprofile of one training step, batch {}:\n{tp}", a.batch);
        println!("\nprofile of one inference, batch 1:\n{ip}");
    }
    Ok(())
}

/// Bytes in MiB.
fn mib(bytes: usize) -> f64 {
    bytes as f64 / (1 << 20) as f64
}
