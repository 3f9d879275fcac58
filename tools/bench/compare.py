#!/usr/bin/env python3
"""Compare fathom's and PyTorch's kernel-benchmark JSON files as a markdown table.

Usage (stdlib only; any python3):
    python3 tools/bench/compare.py FATHOM_JSON TORCH_JSON [FATHOM_JSON TORCH_JSON ...]

Both files use the schema written by tools/bench/bench_torch.py and by fathom's
`bench_kernels` example:
  {"framework":"fathom"|"pytorch","version":...,"threads":N,"cpu":...,
   "cases":[{"name","fwd_ms","fwdbwd_ms","gflop"}]}
The two files may be given in either order (told apart by "framework"). When several
pairs are given (repeated runs), each case uses the minimum time over the runs.
Ratios are torch_ms / fathom_ms: > 1 means fathom is faster.
The FastDepth latency benchmark (examples/bench_fastdepth.rs and
tools/bench/bench_fastdepth_torch.py) writes the same schema with "fwdbwd_ms": null; when
no case of either file has a fwd+bwd time, only the forward columns are printed.
"""

import json
import sys


def load(paths):
    runs = {"fathom": [], "pytorch": []}
    for p in paths:
        with open(p) as f:
            d = json.load(f)
        fw = d.get("framework")
        if fw not in runs:
            sys.exit(f"{p}: unknown framework {fw!r}")
        runs[fw].append(d)
    for fw, r in runs.items():
        if not r:
            sys.exit(f"no {fw} results given")
    return runs


def merge(runs):
    """name -> {fwd_ms, fwdbwd_ms, gflop}, min over runs; plus case order of first run."""
    out, order = {}, []
    for d in runs:
        for c in d["cases"]:
            n = c["name"]
            if n not in out:
                out[n] = dict(c)
                order.append(n)
            else:
                for k in ("fwd_ms", "fwdbwd_ms"):
                    v = c.get(k)
                    if v is not None and (out[n].get(k) is None or v < out[n][k]):
                        out[n][k] = v
    return out, order


def fmt(v):
    return "-" if v is None else f"{v:.3f}"


def ratio(t, f):
    return "-" if not t or not f else f"{t / f:.2f}"


def main():
    if len(sys.argv) < 3:
        sys.exit(__doc__)
    runs = load(sys.argv[1:])
    fa, order_f = merge(runs["fathom"])
    to, order_t = merge(runs["pytorch"])
    order = order_f + [n for n in order_t if n not in fa]
    f0, t0 = runs["fathom"][0], runs["pytorch"][0]
    print(f"fathom {f0.get('version', '?')} ({f0.get('threads', '?')} threads) vs "
          f"PyTorch {t0.get('version', '?')} ({t0.get('threads', '?')} threads) on {t0.get('cpu', '?')}")
    if f0.get("threads") != t0.get("threads"):
        print("\n**warning: thread counts differ**")
    if len(runs["fathom"]) > 1 or len(runs["pytorch"]) > 1:
        print(f"\nbest of {len(runs['fathom'])} fathom / {len(runs['pytorch'])} torch runs")
    print()
    has_bwd = any(c.get("fwdbwd_ms") is not None for c in list(fa.values()) + list(to.values()))
    if not has_bwd:
        print("| case | fathom fwd ms | torch fwd ms | torch/fathom fwd |")
        print("|---|---:|---:|---:|")
        for n in order:
            f = fa.get(n, {})
            t = to.get(n, {})
            print(f"| {n} | {fmt(f.get('fwd_ms'))} | {fmt(t.get('fwd_ms'))} | {ratio(t.get('fwd_ms'), f.get('fwd_ms'))} |")
        print("\nratios > 1: fathom is faster")
        return
    print("| case | fathom fwd ms | torch fwd ms | torch/fathom fwd | fathom fwd+bwd ms | torch fwd+bwd ms | torch/fathom fwd+bwd |")
    print("|---|---:|---:|---:|---:|---:|---:|")
    for n in order:
        f = fa.get(n, {})
        t = to.get(n, {})
        print(f"| {n} | {fmt(f.get('fwd_ms'))} | {fmt(t.get('fwd_ms'))} | {ratio(t.get('fwd_ms'), f.get('fwd_ms'))} "
              f"| {fmt(f.get('fwdbwd_ms'))} | {fmt(t.get('fwdbwd_ms'))} | {ratio(t.get('fwdbwd_ms'), f.get('fwdbwd_ms'))} |")
    print("\nratios > 1: fathom is faster")


if __name__ == "__main__":
    main()
