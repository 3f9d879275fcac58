//! FastDepth batch-1 inference latency on fathom's inference path (evaluation mode under `no_grad`:
//! each BatchNorm folded into its conv, ReLU/ReLU6 in the conv epilogue, buffers reused by the
//! caching allocator), with a per-op profile.
//!
//! ```text
//! cargo run --release --example bench_fastdepth -- [--json FILE] [--runs N] [--warmup N]
//!     [--sizes 224x224,192x640,384x1248] [--profile-runs N] [--plain N] [--quick]
//! ```
//! Sizes: 224×224 (NYU), 192×640 (KITTI validation crop of the seed document) and 375×1242
//! (full KITTI frame). FastDepth needs multiples of 32, so 375×1242 is **zero-padded
//! (bottom/right) to 384×1248** and that padded input is what is timed — the same as
//! `tools/bench/bench_fastdepth_torch.py` does. Each size: `--warmup` untimed runs (default 5),
//! then `--runs` timed ones (default 50); the table shows the median and the minimum, in ms, of
//! the forward alone (input already in memory, the output tensor included). `--plain N` also
//! times the unfused evaluation-mode forward (`nn::layers::unfused`: conv, BatchNorm and
//! activation one by one) N times per size for reference. After the table the per-op profile at
//! 224×224 (`autograd::profile`, summed over `--profile-runs` runs, default 50, shown per run).
//! Threads: `RAYON_NUM_THREADS` (default: all cores). Weights are a fresh random
//! initialisation (latency does not depend on their values).
//!
//! `--json FILE` writes the schema of `tools/bench/compare.py` (`fwd_ms` = median latency,
//! `fwdbwd_ms` = null) plus the profile, so `python3 tools/bench/compare.py fathom.json
//! torch.json` prints the torch/fathom ratios.

use std::hint::black_box;
use std::time::Instant;

use fathom::autograd::profile::profile;
use fathom::autograd::{no_grad, Var};
use fathom::models::FastDepth;
use fathom::nn::layers::unfused;
use fathom::nn::{Forward, Module};
use fathom::tensor::{Rng, Tensor};

/// Keeps freed tensor buffers for reuse (see `fathom::tensor::memory`).
#[global_allocator]
static ALLOC: fathom::tensor::memory::CachingAllocator = fathom::tensor::memory::CachingAllocator;

fn cpu_model() -> String {
    std::fs::read_to_string("/proc/cpuinfo")
        .ok()
        .and_then(|s| {
            s.lines()
                .find(|l| l.starts_with("model name"))
                .map(|l| l.split(':').nth(1).unwrap_or("").trim().to_string())
        })
        .unwrap_or_else(|| "unknown".into())
}

/// Median and minimum of `runs` timings of `f` (ms) after `warmup` untimed calls.
fn time(warmup: usize, runs: usize, mut f: impl FnMut()) -> (f64, f64) {
    for _ in 0..warmup {
        f();
    }
    let mut t: Vec<f64> = (0..runs.max(1))
        .map(|_| {
            let t0 = Instant::now();
            f();
            t0.elapsed().as_secs_f64() * 1e3
        })
        .collect();
    t.sort_by(|a, b| a.total_cmp(b));
    (t[t.len() / 2], t[0])
}

/// The image size rounded up to the next multiples of 32 (what is timed).
fn padded(h: usize, w: usize) -> (usize, usize) {
    (h.div_ceil(32) * 32, w.div_ceil(32) * 32)
}

/// `1 × 3 × h × w` random RGB in [0, 1), zero-padded to `ph × pw`.
fn input(h: usize, w: usize, ph: usize, pw: usize) -> Tensor<f32> {
    let mut rng = Rng::seed(42);
    let img = rng.uniform_vec::<f32>(3 * h * w, 0.0, 1.0);
    let mut x = vec![0.0f32; 3 * ph * pw];
    for c in 0..3 {
        for r in 0..h {
            x[(c * ph + r) * pw..][..w].copy_from_slice(&img[(c * h + r) * w..][..w]);
        }
    }
    Tensor::from_vec(x, &[1, 3, ph, pw]).unwrap()
}

fn main() {
    fathom::tensor::threads::init();
    let args: Vec<String> = std::env::args().skip(1).collect();
    let mut json = None;
    let (mut runs, mut warmup, mut profile_runs, mut plain) = (50usize, 5usize, 50usize, 0usize);
    let mut sizes: Vec<(usize, usize)> = vec![(224, 224), (192, 640), (375, 1242)];
    let mut i = 0;
    while i < args.len() {
        let val = |i: usize| {
            args.get(i + 1)
                .cloned()
                .unwrap_or_else(|| panic!("{} needs a value", args[i]))
        };
        let num = |i: usize| -> usize {
            val(i)
                .parse()
                .unwrap_or_else(|_| panic!("{} takes a number", args[i]))
        };
        match args[i].as_str() {
            "--json" => {
                json = Some(val(i));
                i += 1;
            }
            "--runs" => {
                runs = num(i);
                i += 1;
            }
            "--warmup" => {
                warmup = num(i);
                i += 1;
            }
            "--profile-runs" => {
                profile_runs = num(i);
                i += 1;
            }
            "--plain" => {
                plain = num(i);
                i += 1;
            }
            "--sizes" => {
                sizes = val(i)
                    .split(',')
                    .map(|s| {
                        let (h, w) = s.split_once('x').expect("--sizes takes HxW,HxW,...");
                        (h.parse().expect("height"), w.parse().expect("width"))
                    })
                    .collect();
                i += 1;
            }
            "--quick" => {
                runs = 2;
                warmup = 1;
                profile_runs = 2;
            }
            "-h" | "--help" => {
                println!("usage: bench_fastdepth [--json FILE] [--runs N] [--warmup N] [--sizes HxW,...] [--profile-runs N] [--plain N] [--quick]");
                return;
            }
            other => {
                eprintln!("bench_fastdepth: unknown argument {other:?} (try --help)");
                std::process::exit(2);
            }
        }
        i += 1;
    }
    let threads = rayon::current_num_threads();
    let model = FastDepth::new(&mut Rng::seed(0)).expect("model");
    model.set_training(false);
    let infer = |x: &Tensor<f32>| {
        no_grad(|| model.forward(&Var::constant(x.clone())))
            .expect("forward")
            .value()
            .clone()
    };
    println!(
        "fathom bench_fastdepth: {threads} threads, batch 1, f32, median of {runs} runs after {warmup} warm-up"
    );
    println!("cpu: {}", cpu_model());
    println!(
        "{:<10} {:<10} {:>10} {:>10} {:>8} {:>9} {:>13}",
        "image", "timed as", "median ms", "min ms", "GFLOP", "GFLOP/s", "plain fwd ms"
    );
    let mut rows = vec![];
    for &(h, w) in &sizes {
        let (ph, pw) = padded(h, w);
        let x = input(h, w, ph, pw);
        fathom::tensor::flops::reset();
        infer(&x);
        let gflop = fathom::tensor::flops::read() as f64 / 1e9;
        let (med, min) = time(warmup, runs, || {
            black_box(infer(&x));
        });
        let plain_ms =
            (plain > 0).then(|| time(1, plain, || drop(black_box(unfused(|| infer(&x))))).0);
        println!(
            "{:<10} {:<10} {:>10.3} {:>10.3} {:>8.3} {:>9.1} {:>13}",
            format!("{h}x{w}"),
            format!("{ph}x{pw}"),
            med,
            min,
            gflop,
            gflop / (med / 1e3),
            plain_ms.map_or("-".to_string(), |p| format!("{p:.3}"))
        );
        rows.push(format!(
            "{{\"name\":\"{ph}x{pw}\",\"image\":\"{h}x{w}\",\"fwd_ms\":{med:.4},\"min_ms\":{min:.4},\"fwdbwd_ms\":null,\"gflop\":{gflop:.6},\"plain_fwd_ms\":{}}}",
            plain_ms.map_or("null".to_string(), |p| format!("{p:.4}"))
        ));
    }
    let x = input(224, 224, 224, 224);
    let profile_runs = profile_runs.max(1);
    let ((), p) = profile(|| {
        for _ in 0..profile_runs {
            black_box(infer(&x));
        }
    });
    let prof: Vec<(&str, usize, f64)> = p
        .ops
        .iter()
        .map(|r| {
            let calls = r.forward.calls as usize / profile_runs;
            (r.op, calls, r.forward.seconds * 1e3 / profile_runs as f64)
        })
        .collect();
    let total: f64 = prof.iter().map(|(_, _, t)| t).sum();
    println!("\nper-op profile at 224x224 (mean of {profile_runs} runs; sum {total:.3} ms)");
    println!("{:<22} {:>6} {:>9} {:>7}", "op", "calls", "ms", "share");
    for (name, calls, t) in &prof {
        println!(
            "{:<22} {:>6} {:>9.4} {:>6.1}%",
            name,
            calls,
            t,
            100.0 * t / total
        );
    }
    if let Some(path) = json {
        let prof_json: Vec<String> = prof
            .iter()
            .map(|(n, c, t)| format!("{{\"op\":\"{n}\",\"calls\":{c},\"ms\":{t:.5}}}"))
            .collect();
        let body = format!(
            "{{\"framework\":\"fathom\",\"bench\":\"fastdepth\",\"version\":\"{}\",\"threads\":{threads},\"cpu\":\"{}\",\"cases\":[{}],\"profile_224\":[{}]}}\n",
            env!("CARGO_PKG_VERSION"),
            cpu_model().replace('"', "'"),
            rows.join(","),
            prof_json.join(",")
        );
        std::fs::write(&path, body).unwrap_or_else(|e| panic!("cannot write {path}: {e}"));
        println!("wrote {path}");
    }
}
