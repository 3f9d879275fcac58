#!/usr/bin/env python3
"""Summarise alternating fathom / PyTorch benchmark runs pair by pair (stdlib only).

Usage:
    python3 tools/bench/pairs.py FATHOM_1 TORCH_1 [FATHOM_2 TORCH_2 ...]

Each argument is a JSON file in the schema of tools/bench/compare.py; the files are taken in
pairs (a fathom run and the PyTorch run made right after it). On a noisy machine the speed of
both drifts between runs, so the ratio within a pair is the fairer number. Printed per case:
each framework's median over the runs, every pair's ratio torch/fathom (> 1: fathom faster),
the median ratio, and each framework's fastest single run (the JSON "min_ms").
"""

import json
import statistics
import sys


def main():
    paths = sys.argv[1:]
    if not paths or len(paths) % 2:
        sys.exit(__doc__)
    runs = [json.load(open(p)) for p in paths]
    pairs = []
    for i in range(0, len(runs), 2):
        a, b = runs[i], runs[i + 1]
        if a.get("framework") == "pytorch":
            a, b = b, a
        if a.get("framework") != "fathom" or b.get("framework") != "pytorch":
            sys.exit(f"{paths[i]}, {paths[i + 1]}: not a fathom/pytorch pair")
        pairs.append((a, b))
    names = [c["name"] for c in pairs[0][0]["cases"]]
    print(f"{len(pairs)} pairs, {pairs[0][0].get('threads')} fathom threads, "
          f"{pairs[0][1].get('threads')} torch threads, PyTorch {pairs[0][1].get('version')}\n")
    print("| case | fathom ms, median | torch ms, median | torch/fathom per pair | median ratio | fastest run fathom / torch |")
    print("|---|---:|---:|---|---:|---|")
    for n in names:
        f = [next(c for c in a["cases"] if c["name"] == n) for a, _ in pairs]
        t = [next(c for c in b["cases"] if c["name"] == n) for _, b in pairs]
        ratios = [tc["fwd_ms"] / fc["fwd_ms"] for fc, tc in zip(f, t)]
        fmin = min(c.get("min_ms", c["fwd_ms"]) for c in f)
        tmin = min(c.get("min_ms", c["fwd_ms"]) for c in t)
        print(f"| {n} | {statistics.median(c['fwd_ms'] for c in f):.1f} "
              f"| {statistics.median(c['fwd_ms'] for c in t):.1f} "
              f"| {' '.join(f'{r:.2f}' for r in ratios)} | {statistics.median(ratios):.2f} "
              f"| {fmin:.1f} / {tmin:.1f} |")
    print("\nratios > 1: fathom is faster")


if __name__ == "__main__":
    main()
