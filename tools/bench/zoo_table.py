#!/usr/bin/env python3
"""Reads the JSON lines of tools/bench/bench_zoo.sh and prints the markdown table of BENCHMARKS.md:
per model the median over repeats of each framework's own median time, and the ratios
torch/fathom and onnxruntime/fathom as the median of the per-repeat ratios (each repeat runs the
two frameworks back to back, so a ratio compares runs that saw the same machine state; > 1: fathom
is faster or uses less memory). "Step memory" is the peak resident set minus the resident set just
before the first training step: what the step itself costs, without PyTorch's runtime."""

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
        model = r["model"] + (f" ({r['variant']})" if r.get("variant") else "")
        key = (model, r["height"], r["width"])
        if key not in order:
            order.append(key)
        fw = r["framework"]
        for k in ("train_step_ms", "inference_ms", "peak_rss_mib", "onnxruntime_ms"):
            if r.get(k) is not None:
                rows[key][f"{fw}.{k}"].append(r[k])
        if r.get("peak_rss_mib") is not None and r.get("rss_before_train_mib") is not None:
            rows[key][f"{fw}.step_mib"].append(r["peak_rss_mib"] - r["rss_before_train_mib"])
        if fw == "pytorch":
            # Pair this run with the fathom run just before it (bench_zoo.sh alternates them).
            f = rows[key]
            i = len(f["pytorch.train_step_ms"]) - 1
            for k, fk in (("train", "train_step_ms"), ("inf", "inference_ms"),
                          ("ort", "onnxruntime_ms"), ("mem", "peak_rss_mib")):
                tk = "pytorch." + fk if k != "ort" else "pytorch.onnxruntime_ms"
                base = "fathom." + (fk if k != "ort" else "inference_ms")
                if i < len(f.get(base, [])) and i < len(f.get(tk, [])):
                    f["ratio." + k].append(f[tk][i] / f[base][i])
        if fw == "fathom":
            rows[key]["simd"] = [r.get("simd", "?")]

    def med(key, k):
        v = rows[key].get(k)
        return statistics.median(v) if v else None

    def ratio(key, k):
        v = rows[key].get("ratio." + k)
        return f"{statistics.median(v):.2f}" if v else "–"

    print("| model | train step fathom ms | torch ms | torch/fathom | inference fathom ms | torch ms "
          "| torch/fathom | onnxruntime ms | ort/fathom | peak RSS fathom MiB | torch MiB "
          "| step memory fathom MiB | torch MiB | n |")
    print("|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|")
    for key in order:
        m, h, w = key
        ft, tt = med(key, "fathom.train_step_ms"), med(key, "pytorch.train_step_ms")
        fi, ti = med(key, "fathom.inference_ms"), med(key, "pytorch.inference_ms")
        oi = med(key, "pytorch.onnxruntime_ms")
        fm, tm = med(key, "fathom.peak_rss_mib"), med(key, "pytorch.peak_rss_mib")
        fs, ts = med(key, "fathom.step_mib"), med(key, "pytorch.step_mib")
        n = len(rows[key].get("fathom.train_step_ms", []))
        fmt = lambda v, d=1: f"{v:.{d}f}" if v is not None else "–"
        print(f"| {m} {h}×{w} | {fmt(ft, 0)} | {fmt(tt, 0)} | **{ratio(key, 'train')}** | {fmt(fi)} | "
              f"{fmt(ti)} | **{ratio(key, 'inf')}** | {fmt(oi)} | **{ratio(key, 'ort')}** | "
              f"{fmt(fm, 0)} | {fmt(tm, 0)} | {fmt(fs, 0)} | {fmt(ts, 0)} | {n} |")


if __name__ == "__main__":
    main()
