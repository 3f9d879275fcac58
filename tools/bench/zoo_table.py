#!/usr/bin/env python3
"""Reads the JSON lines of tools/bench/bench_zoo.sh and prints the markdown table of BENCHMARKS.md:
per model the median over repeats of each framework's own median, and the ratios
torch/fathom and onnxruntime/fathom (> 1: fathom is faster or uses less memory)."""

import json
import statistics
import sys
from collections import defaultdict


def main():
    rows = defaultdict(lambda: defaultdict(list))
    order = []
    for line in open(sys.argv[1]):
        line = line.strip()
        if not line.startswith("{"):
            continue
        r = json.loads(line)
        key = (r["model"], r["height"], r["width"])
        if key not in order:
            order.append(key)
        fw = r["framework"]
        for k in ("train_step_ms", "inference_ms", "peak_rss_mib", "onnxruntime_ms"):
            if r.get(k) is not None:
                rows[key][f"{fw}.{k}"].append(r[k])
        if fw == "fathom":
            rows[key]["simd"] = [r.get("simd", "?")]

    def med(key, k):
        v = rows[key].get(k)
        return statistics.median(v) if v else None

    def ratio(a, b):
        return f"{a / b:.2f}" if a and b else "–"

    print("| model | train step fathom ms | torch ms | torch/fathom | inference fathom ms | torch ms "
          "| torch/fathom | onnxruntime ms | ort/fathom | peak RSS fathom MiB | torch MiB | n |")
    print("|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|")
    for key in order:
        m, h, w = key
        ft, tt = med(key, "fathom.train_step_ms"), med(key, "pytorch.train_step_ms")
        fi, ti = med(key, "fathom.inference_ms"), med(key, "pytorch.inference_ms")
        oi = med(key, "pytorch.onnxruntime_ms")
        fm, tm = med(key, "fathom.peak_rss_mib"), med(key, "pytorch.peak_rss_mib")
        n = len(rows[key].get("fathom.train_step_ms", []))
        fmt = lambda v, d=1: f"{v:.{d}f}" if v is not None else "–"
        print(f"| {m} {h}×{w} | {fmt(ft, 0)} | {fmt(tt, 0)} | **{ratio(tt, ft)}** | {fmt(fi)} | "
              f"{fmt(ti)} | **{ratio(ti, fi)}** | {fmt(oi)} | **{ratio(oi, fi)}** | {fmt(fm, 0)} | "
              f"{fmt(tm, 0)} | {n} |")


if __name__ == "__main__":
    main()
