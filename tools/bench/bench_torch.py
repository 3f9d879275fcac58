#!/usr/bin/env python3
"""PyTorch side of fathom's kernel benchmark (reference numbers; not a dependency).

Setup (once, outside the repo):
    python3 -m venv ~/fathom-torch && ~/fathom-torch/bin/pip install torch safetensors numpy
Run:
    ~/fathom-torch/bin/python tools/bench/bench_torch.py [--threads N] [--runs 20] [--warmup 3] [--json FILE]
or use tools/bench/run_all.sh to run fathom's benchmark and this one and compare them.

Cases match fathom's `bench_kernels` example (batch 8, f32, CPU). For each case it times
  fwd:     the forward op alone, under torch.inference_mode();
  fwd+bwd: forward + y.backward(gy) with x (and weights) requiring grad; gy is created
           once, outside the timing; .grad is reset to None before each run (untimed).
Reported: median over --runs runs after --warmup untimed runs.
FLOPs (forward): conv 2*N*Cout*Ho*Wo*(Cin/g)*kh*kw; conv_transpose2d the same counted
on the input side, 2*N*Cin*H*W*(Cout/g)*kh*kw; matmul 2*n^3. GFLOP/s is reported for
the forward only (fwd+bwd is taken as 3x forward FLOPs, shown in the table as well);
pooling / interpolation have no FLOP count ('-' / null).

Noise: PyTorch's OpenMP parallel regions end in a barrier, so on a machine whose cores
are busy with other work (e.g. cargo builds) a multi-threaded run can be far slower
than a single-threaded one (seen: depthwise 3x3 2 ms at 1 thread vs 45 ms at 2 threads
with load average 6 on 2 cores). Benchmark on an idle machine, and alternate runs
(run_all.sh --repeat 2).

--json FILE writes
  {"framework":"pytorch","version":...,"threads":N,"cpu":"<model name>",
   "cases":[{"name":...,"fwd_ms":...,"fwdbwd_ms":...,"gflop":<forward GFLOP or null>}]}
"""

import argparse
import json
import os
import statistics
import time

import torch
import torch.nn.functional as F

N = 8


def conv_case(name, cin, cout, k, hw, stride=1, pad=0, groups=1, bias=True):
    def make():
        x = torch.randn(N, cin, hw, hw)
        w = torch.randn(cout, cin // groups, k, k) * (1.0 / (cin // groups * k * k)) ** 0.5
        b = torch.randn(cout) if bias else None
        params = [w] + ([b] if bias else [])
        fn = lambda x, w, b=None: F.conv2d(x, w, b, stride=stride, padding=pad, groups=groups)
        return x, params, fn
    ho = (hw + 2 * pad - k) // stride + 1
    flop = 2 * N * cout * ho * ho * (cin // groups) * k * k
    return name, make, flop


def convT_case(name, cin, cout, k, hw, stride, pad, bias=False):
    def make():
        x = torch.randn(N, cin, hw, hw)
        w = torch.randn(cin, cout, k, k) * (1.0 / (cin * k * k)) ** 0.5
        b = torch.randn(cout) if bias else None
        params = [w] + ([b] if bias else [])
        fn = lambda x, w, b=None: F.conv_transpose2d(x, w, b, stride=stride, padding=pad)
        return x, params, fn
    flop = 2 * N * cin * hw * hw * cout * k * k
    return name, make, flop


def simple_case(name, shape, fn):
    def make():
        return torch.randn(*shape), [], fn
    return name, make, None


def matmul_case(name, n):
    def make():
        a = torch.randn(n, n)
        b = torch.randn(n, n)
        return a, [b], lambda a, b: a @ b
    return name, make, 2 * n ** 3


CASES = [
    conv_case("stem", 3, 64, 7, 224, stride=2, pad=3, bias=False),
    conv_case("conv3x3_64", 64, 64, 3, 56, pad=1, bias=False),
    conv_case("conv3x3_128", 128, 128, 3, 28, pad=1),
    conv_case("dw3x3_256", 256, 256, 3, 28, pad=1, groups=256),
    conv_case("pw_256", 256, 256, 1, 28),
    conv_case("dw5x5_512", 512, 512, 5, 14, pad=2, groups=512),
    convT_case("convT_256", 256, 128, 4, 16, stride=2, pad=1, bias=False),
    simple_case("maxpool", (N, 64, 112, 112), lambda x: F.max_pool2d(x, 3, 2, 1)),
    simple_case("bilinear2x", (N, 64, 56, 56),
                lambda x: F.interpolate(x, scale_factor=2, mode="bilinear", align_corners=False)),
    simple_case("bn_relu6_32 (112²)", (N, 32, 112, 112),
                lambda x: F.relu6(F.batch_norm(x, None, None, torch.ones(32), torch.full((32,), 0.1),
                                               training=True))),
    simple_case("exp (80×112×128)", (N, 80, 112, 128), torch.exp),
    matmul_case("matmul_1024", 1024),
    matmul_case("matmul_2048", 2048),
]


def median_ms(f, warmup, runs, before=None):
    for _ in range(warmup):
        if before:
            before()
        f()
    ts = []
    for _ in range(runs):
        if before:
            before()
        t0 = time.perf_counter()
        f()
        ts.append((time.perf_counter() - t0) * 1e3)
    return statistics.median(ts)


def bench_case(make, warmup, runs):
    torch.manual_seed(0)
    x, params, fn = make()

    def fwd():
        with torch.inference_mode():
            fn(x, *params)

    fwd_ms = median_ms(fwd, warmup, runs)

    xg = x.clone().requires_grad_(True)
    pg = [p.clone().requires_grad_(True) for p in params]
    with torch.no_grad():
        gy = torch.randn_like(fn(x, *params))

    def reset():
        xg.grad = None
        for p in pg:
            p.grad = None

    def fwdbwd():
        y = fn(xg, *pg)
        y.backward(gy)

    fwdbwd_ms = median_ms(fwdbwd, warmup, runs, before=reset)
    return fwd_ms, fwdbwd_ms


def cpu_model():
    try:
        with open("/proc/cpuinfo") as f:
            for line in f:
                if line.startswith("model name"):
                    return line.split(":", 1)[1].strip()
    except OSError:
        pass
    import platform
    return platform.processor() or "unknown"


def main():
    ap = argparse.ArgumentParser(description="PyTorch reference kernel benchmark")
    ap.add_argument("--threads", type=int, default=os.cpu_count())
    ap.add_argument("--runs", type=int, default=20)
    ap.add_argument("--warmup", type=int, default=3)
    ap.add_argument("--json", metavar="FILE")
    ap.add_argument("--cases", help="comma-separated subset of case names")
    args = ap.parse_args()

    torch.set_num_threads(args.threads)
    cpu = cpu_model()
    par = torch.__config__.parallel_info().strip().splitlines()
    print(f"# pytorch {torch.__version__}, threads {torch.get_num_threads()}, cpu: {cpu}")
    print(f"# mkldnn (oneDNN) available: {torch.backends.mkldnn.is_available()}, "
          f"enabled: {torch.backends.mkldnn.enabled}")
    for line in par:
        line = line.strip()
        if line.startswith(("at::get_num_threads", "ATen parallel backend", "Intel(R)", "OpenMP")):
            print(f"# {line}")
    print(f"# median of {args.runs} runs after {args.warmup} warmup, batch {N}, f32")
    print()

    wanted = set(args.cases.split(",")) if args.cases else None
    hdr = f"| {'case':<12} | {'fwd ms':>9} | {'fwd+bwd ms':>10} | {'fwd GFLOP/s':>11} | {'fwd+bwd GFLOP/s':>15} |"
    print(hdr)
    print("|" + "|".join("-" * (len(c)) for c in hdr.split("|")[1:-1]) + "|")
    results = []
    for name, make, flop in CASES:
        if wanted and name not in wanted:
            continue
        fwd_ms, fb_ms = bench_case(make, args.warmup, args.runs)
        if flop:
            g1 = f"{flop / fwd_ms / 1e6:.1f}"
            g3 = f"{3 * flop / fb_ms / 1e6:.1f}"
        else:
            g1 = g3 = "-"
        print(f"| {name:<12} | {fwd_ms:9.3f} | {fb_ms:10.3f} | {g1:>11} | {g3:>15} |", flush=True)
        results.append({"name": name, "fwd_ms": fwd_ms, "fwdbwd_ms": fb_ms,
                        "gflop": flop / 1e9 if flop else None})

    if args.json:
        out = {"framework": "pytorch", "version": torch.__version__, "threads": torch.get_num_threads(),
               "cpu": cpu, "cases": results}
        with open(args.json, "w") as f:
            json.dump(out, f, indent=2)
            f.write("\n")
        print(f"\nwrote {args.json}")


if __name__ == "__main__":
    main()
