#!/usr/bin/env python3
"""PyTorch side of the FastDepth latency benchmark (reference numbers; not a dependency).

Run (PyTorch venv, e.g. /root/torchenv/bin/python):
    python tools/bench/bench_fastdepth_torch.py [--threads N] [--runs 50] [--warmup 5]
        [--sizes 224x224,192x640,375x1242] [--json FILE]
then compare with fathom's `cargo run --release --example bench_fastdepth -- --json F`:
    python3 tools/bench/compare.py F torch.json      (ratios torch/fathom; > 1: fathom faster)

The model is FastDepth (dwofk/fast-depth MobileNetSkipAdd) as re-implemented in
tools/fixtures/make_fastdepth_fixtures.py (same modules and state_dict names), PyTorch eager
on CPU, model.eval(), under torch.inference_mode(), batch 1, f32, torch.set_num_threads(N)
(default: RAYON_NUM_THREADS or all cores, so both frameworks use the same count). No BN
folding or fusion on the PyTorch side (eager mode as a user runs it). Sizes not divisible by
32 are zero-padded bottom/right to the next multiple of 32 (375x1242 -> 384x1248), exactly as
fathom's benchmark does, and the padded input is what is timed. Reported: median (and min)
over --runs runs after --warmup untimed runs.

Noise: on a machine whose cores are busy (cargo builds), OpenMP barriers make multi-threaded
PyTorch much slower than it is; measure on an idle machine.
"""

import argparse
import json
import os
import statistics
import sys
import time

import torch
import torch.nn.functional as F

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "fixtures"))
from make_fastdepth_fixtures import MobileNetSkipAdd  # noqa: E402


def cpu_model():
    try:
        with open("/proc/cpuinfo") as f:
            for line in f:
                if line.startswith("model name"):
                    return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return "unknown"


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--threads", type=int,
                    default=int(os.environ.get("RAYON_NUM_THREADS", os.cpu_count() or 1)))
    ap.add_argument("--runs", type=int, default=50)
    ap.add_argument("--warmup", type=int, default=5)
    ap.add_argument("--sizes", default="224x224,192x640,375x1242")
    ap.add_argument("--json")
    a = ap.parse_args()
    torch.set_num_threads(a.threads)
    torch.manual_seed(0)
    model = MobileNetSkipAdd().eval()
    print(f"pytorch {torch.__version__} FastDepth eager: {a.threads} threads, batch 1, f32, "
          f"median of {a.runs} runs after {a.warmup} warm-up")
    print(f"cpu: {cpu_model()}")
    print(f"{'image':<10} {'timed as':<10} {'median ms':>10} {'min ms':>10}")
    cases = []
    for s in a.sizes.split(","):
        h, w = (int(v) for v in s.split("x"))
        ph, pw = -(-h // 32) * 32, -(-w // 32) * 32
        g = torch.Generator().manual_seed(42)
        x = F.pad(torch.rand(1, 3, h, w, generator=g), (0, pw - w, 0, ph - h))
        times = []
        with torch.inference_mode():
            for _ in range(a.warmup):
                model(x)
            for _ in range(a.runs):
                t0 = time.perf_counter()
                model(x)
                times.append((time.perf_counter() - t0) * 1e3)
        med, mn = statistics.median(times), min(times)
        print(f"{f'{h}x{w}':<10} {f'{ph}x{pw}':<10} {med:>10.3f} {mn:>10.3f}")
        cases.append({"name": f"{ph}x{pw}", "image": f"{h}x{w}", "fwd_ms": med, "min_ms": mn,
                      "fwdbwd_ms": None, "gflop": None})
    if a.json:
        with open(a.json, "w") as f:
            json.dump({"framework": "pytorch", "bench": "fastdepth", "version": torch.__version__,
                       "threads": a.threads, "cpu": cpu_model(), "cases": cases}, f)
        print(f"wrote {a.json}")


if __name__ == "__main__":
    main()
