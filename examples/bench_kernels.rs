//! Kernel benchmark: forward and forward+backward timings of the engine's hot kernels.
//!
//! ```text
//! cargo run --release --example bench_kernels -- [--json FILE] [--runs N] [--warmup N] [--cases a,b] [--quick]
//! ```
//! Each case runs at batch 8 in f32 (the shapes are fixed; see `cases()`), `--warmup` untimed runs
//! then `--runs` timed ones; the table shows medians. Threads: `RAYON_NUM_THREADS` (default: all
//! cores). `--json` writes the schema `tools/bench/compare.py` reads, to set beside PyTorch's
//! numbers from `tools/bench/bench_torch.py` (`tools/bench/run_all.sh` runs both).
//! `--quick` runs every case once at batch 1 — a smoke test, not a measurement.

use std::hint::black_box;
use std::time::Instant;

use fathom::tensor::kernels::batch_norm;
use fathom::tensor::kernels::conv::{self, Conv2dGeometry, ConvTranspose2dGeometry};
use fathom::tensor::kernels::interp::{self, InterpGeometry};
use fathom::tensor::kernels::pool::{self, Pool2dGeometry};
use fathom::tensor::{Float, MatLayout, Rng, Tensor};

/// Keeps freed tensor buffers for reuse (see `fathom::tensor::memory`).
#[global_allocator]
static ALLOC: fathom::tensor::memory::CachingAllocator = fathom::tensor::memory::CachingAllocator;

/// What one case does.
enum Kind {
    Conv(Conv2dGeometry),
    ConvT(ConvTranspose2dGeometry),
    MaxPool(Pool2dGeometry),
    Bilinear(InterpGeometry),
    Matmul(usize),
    /// Training-mode BatchNorm + ReLU6 over `(n, c, h·w)`.
    BnRelu6(usize, usize, usize),
    /// `Tensor::exp` of a tensor of this shape; its backward is `dy · y`.
    Exp([usize; 4]),
}

struct Case {
    name: &'static str,
    kind: Kind,
}

#[allow(clippy::too_many_arguments)]
fn conv(
    n: usize,
    c_in: usize,
    hw: usize,
    c_out: usize,
    k: usize,
    s: usize,
    p: usize,
    groups: usize,
) -> Kind {
    Kind::Conv(Conv2dGeometry {
        n,
        c_in,
        h: hw,
        w: hw,
        c_out,
        kh: k,
        kw: k,
        stride: (s, s),
        padding: [p; 4],
        dilation: (1, 1),
        groups,
    })
}

fn cases(n: usize, quick: bool) -> Vec<Case> {
    let mm = |s: usize| if quick { s / 8 } else { s };
    vec![
        Case {
            name: "stem",
            kind: conv(n, 3, 224, 64, 7, 2, 3, 1),
        },
        Case {
            name: "conv3x3_64",
            kind: conv(n, 64, 56, 64, 3, 1, 1, 1),
        },
        Case {
            name: "conv3x3_128",
            kind: conv(n, 128, 28, 128, 3, 1, 1, 1),
        },
        Case {
            name: "dw3x3_256",
            kind: conv(n, 256, 28, 256, 3, 1, 1, 256),
        },
        Case {
            name: "pw_256",
            kind: conv(n, 256, 28, 256, 1, 1, 0, 1),
        },
        Case {
            name: "dw5x5_512",
            kind: conv(n, 512, 14, 512, 5, 1, 2, 512),
        },
        Case {
            name: "convT_256",
            kind: Kind::ConvT(ConvTranspose2dGeometry {
                n,
                c_in: 256,
                h: 16,
                w: 16,
                c_out: 128,
                kh: 4,
                kw: 4,
                stride: (2, 2),
                padding: [1, 1, 1, 1],
                output_padding: (0, 0),
                dilation: (1, 1),
                groups: 1,
            }),
        },
        Case {
            name: "maxpool",
            kind: Kind::MaxPool(Pool2dGeometry {
                n,
                c: 64,
                h: 112,
                w: 112,
                kh: 3,
                kw: 3,
                stride: (2, 2),
                padding: [1, 1, 1, 1],
                dilation: (1, 1),
                ceil_mode: false,
            }),
        },
        Case {
            name: "bilinear2x",
            kind: Kind::Bilinear(InterpGeometry::with_scale(n, 64, 56, 56, 2.0, 2.0).unwrap()),
        },
        Case {
            name: "bn_relu6_32 (112²)",
            kind: Kind::BnRelu6(n, 32, 112 * 112),
        },
        Case {
            name: "exp (80×112×128)",
            kind: Kind::Exp([n, 80, 112, 128]),
        },
        Case {
            name: "matmul_1024",
            kind: Kind::Matmul(mm(1024)),
        },
        Case {
            name: "matmul_2048",
            kind: Kind::Matmul(mm(2048)),
        },
    ]
}

fn rand(n: usize, seed: u64) -> Vec<f32> {
    Rng::seed(seed).uniform_vec(n, -1.0, 1.0)
}

/// Median of `runs` timings (ms) of `f` after `warmup` untimed calls.
fn time(warmup: usize, runs: usize, mut f: impl FnMut()) -> f64 {
    for _ in 0..warmup {
        f();
    }
    let mut t: Vec<f64> = (0..runs)
        .map(|_| {
            let s = Instant::now();
            f();
            s.elapsed().as_secs_f64() * 1e3
        })
        .collect();
    t.sort_by(|a, b| a.partial_cmp(b).unwrap());
    t[t.len() / 2]
}

/// (forward ms, forward+backward ms, forward GFLOP or None).
fn run(case: &Case, warmup: usize, runs: usize) -> (f64, f64, Option<f64>) {
    match &case.kind {
        Kind::Conv(g) => {
            let (x, w) = (rand(g.input_len(), 1), rand(g.weight_len(), 2));
            let dy = rand(g.output_len(), 3);
            let f = time(warmup, runs, || {
                black_box(conv::conv2d_forward(g, &x, &w, None).unwrap());
            });
            let fb = time(warmup, runs, || {
                black_box(conv::conv2d_forward(g, &x, &w, None).unwrap());
                black_box(conv::conv2d_backward_input(g, &dy, &w).unwrap());
                black_box(conv::conv2d_backward_weight(g, &x, &dy).unwrap());
            });
            (f, fb, Some(g.flops() / 1e9))
        }
        Kind::ConvT(g) => {
            let (x, w) = (rand(g.input_len(), 1), rand(g.weight_len(), 2));
            let dy = rand(g.output_len(), 3);
            let f = time(warmup, runs, || {
                black_box(conv::conv_transpose2d_forward(g, &x, &w, None).unwrap());
            });
            let fb = time(warmup, runs, || {
                black_box(conv::conv_transpose2d_forward(g, &x, &w, None).unwrap());
                black_box(conv::conv_transpose2d_backward_input(g, &dy, &w).unwrap());
                black_box(conv::conv_transpose2d_backward_weight(g, &x, &dy).unwrap());
            });
            (f, fb, Some(g.flops() / 1e9))
        }
        Kind::MaxPool(g) => {
            let x = rand(g.input_len(), 1);
            let dy = rand(g.output_len(), 3);
            let f = time(warmup, runs, || {
                black_box(pool::max_pool2d_forward(g, &x).unwrap());
            });
            let fb = time(warmup, runs, || {
                let (y, idx) = pool::max_pool2d_forward(g, &x).unwrap();
                black_box(y);
                black_box(pool::max_pool2d_backward(g, &dy, &idx).unwrap());
            });
            (f, fb, None)
        }
        Kind::Bilinear(g) => {
            let x = rand(g.input_len(), 1);
            let dy = rand(g.output_len(), 3);
            let f = time(warmup, runs, || {
                black_box(interp::upsample_bilinear2d_forward(g, &x, false).unwrap());
            });
            let fb = time(warmup, runs, || {
                black_box(interp::upsample_bilinear2d_forward(g, &x, false).unwrap());
                black_box(interp::upsample_bilinear2d_backward(g, &dy, false).unwrap());
            });
            (f, fb, None)
        }
        Kind::Exp(shape) => {
            let len = shape.iter().product();
            let x = Tensor::from_vec(rand(len, 1), shape).unwrap();
            let dy = Tensor::from_vec(rand(len, 3), shape).unwrap();
            let f = time(warmup, runs, || {
                black_box(x.exp());
            });
            let fb = time(warmup, runs, || {
                let y = x.exp();
                black_box(dy.mul(&y).unwrap());
            });
            (f, fb, None)
        }
        Kind::BnRelu6(n, c, hw) => {
            let (n, c, hw) = (*n, *c, *hw);
            let (x, dy) = (rand(n * c * hw, 1), rand(n * c * hw, 3));
            let (g, b) = (vec![1.0f32; c], vec![0.1f32; c]);
            let act = conv::Activation::Relu6;
            let fwd = || {
                let (m, v) = batch_norm::channel_mean_var(&x, n, c, hw).unwrap();
                let y = batch_norm::batch_norm_forward_act(
                    &x,
                    n,
                    c,
                    hw,
                    &m,
                    &v,
                    Some(&g),
                    Some(&b),
                    1e-5,
                    act,
                )
                .unwrap();
                (y, m, v)
            };
            let f = time(warmup, runs, || {
                black_box(fwd());
            });
            let fb = time(warmup, runs, || {
                let (y, m, v) = fwd();
                black_box(
                    batch_norm::batch_norm_act_backward_training(
                        &x,
                        &y,
                        &dy,
                        n,
                        c,
                        hw,
                        &m,
                        &v,
                        Some(&g),
                        1e-5,
                        act,
                    )
                    .unwrap(),
                );
            });
            (f, fb, None)
        }
        Kind::Matmul(n) => {
            let n = *n;
            let (a, b, dy) = (rand(n * n, 1), rand(n * n, 2), rand(n * n, 3));
            let l = MatLayout::row_major(n, n);
            let mut c = vec![0f32; n * n];
            let (mut da, mut db) = (vec![0f32; n * n], vec![0f32; n * n]);
            let f = time(warmup, runs, || {
                f32::gemm(&mut c, l, &a, l, &b, l, 1.0, false, true);
                black_box(&c);
            });
            let fb = time(warmup, runs, || {
                f32::gemm(&mut c, l, &a, l, &b, l, 1.0, false, true);
                f32::gemm(&mut da, l, &dy, l, &b, l.t(), 1.0, false, true);
                f32::gemm(&mut db, l, &a, l.t(), &dy, l, 1.0, false, true);
                black_box((&c, &da, &db));
            });
            (f, fb, Some(2.0 * (n as f64).powi(3) / 1e9))
        }
    }
}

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

fn main() {
    fathom::tensor::threads::init();
    let args: Vec<String> = std::env::args().skip(1).collect();
    let mut json = None;
    let (mut runs, mut warmup, mut quick, mut only) = (15usize, 3usize, false, None::<Vec<String>>);
    let mut i = 0;
    while i < args.len() {
        let val = |i: usize| {
            args.get(i + 1)
                .cloned()
                .unwrap_or_else(|| panic!("{} needs a value", args[i]))
        };
        match args[i].as_str() {
            "--json" => {
                json = Some(val(i));
                i += 1;
            }
            "--runs" => {
                runs = val(i).parse().expect("--runs takes a number");
                i += 1;
            }
            "--warmup" => {
                warmup = val(i).parse().expect("--warmup takes a number");
                i += 1;
            }
            "--cases" => {
                only = Some(val(i).split(',').map(String::from).collect());
                i += 1;
            }
            "--quick" => quick = true,
            "-h" | "--help" => {
                println!("usage: bench_kernels [--json FILE] [--runs N] [--warmup N] [--cases a,b] [--quick]");
                return;
            }
            other => {
                eprintln!("bench_kernels: unknown argument {other:?} (try --help)");
                std::process::exit(2);
            }
        }
        i += 1;
    }
    if quick {
        runs = 1;
        warmup = 0;
    }
    let threads = rayon::current_num_threads();
    let batch = if quick { 1 } else { 8 };
    println!("fathom bench_kernels: {} threads, batch {batch}, f32, median of {runs} runs after {warmup} warm-up", threads);
    println!("cpu: {}", cpu_model());
    println!(
        "{:<13} {:>10} {:>13} {:>11} {:>14}",
        "case", "fwd ms", "fwd+bwd ms", "fwd GFLOP/s", "f+b GFLOP/s"
    );
    let mut rows = vec![];
    for case in cases(batch, quick) {
        if let Some(o) = &only {
            if !o.iter().any(|n| n == case.name) {
                continue;
            }
        }
        let (f, fb, gflop) = run(&case, warmup, runs);
        let rate = |ms: f64, mult: f64| {
            gflop.map_or("-".to_string(), |g| format!("{:.1}", g * mult / (ms / 1e3)))
        };
        println!(
            "{:<13} {:>10.3} {:>13.3} {:>11} {:>14}",
            case.name,
            f,
            fb,
            rate(f, 1.0),
            rate(fb, 3.0)
        );
        rows.push(format!(
            "{{\"name\":\"{}\",\"fwd_ms\":{f:.4},\"fwdbwd_ms\":{fb:.4},\"gflop\":{}}}",
            case.name,
            gflop.map_or("null".to_string(), |g| format!("{g:.6}"))
        ));
    }
    if let Some(path) = json {
        let body = format!(
            "{{\"framework\":\"fathom\",\"version\":\"{}\",\"threads\":{threads},\"cpu\":\"{}\",\"cases\":[{}]}}\n",
            env!("CARGO_PKG_VERSION"),
            cpu_model().replace('"', "'"),
            rows.join(",")
        );
        std::fs::write(&path, body).unwrap_or_else(|e| panic!("cannot write {path}: {e}"));
        println!("wrote {path}");
    }
}
