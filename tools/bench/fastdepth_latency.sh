#!/usr/bin/env bash
# FastDepth batch-1 latency, fathom against PyTorch eager, in alternating runs on one machine.
#
#   tools/bench/fastdepth_latency.sh [PAIRS] [THREADS] [OUT_DIR]
#
# PAIRS (default 6) fathom runs and PyTorch runs alternate (fathom, torch, fathom, torch, ...),
# each with THREADS (default 2) threads, 50 timed runs after 5 warm-ups per size; then
# tools/bench/pairs.py prints the per-pair ratios. PYTHON names the interpreter with torch
# (default /root/torchenv/bin/python, else python3). Run it on an otherwise idle machine.
set -euo pipefail
cd "$(dirname "$0")/../.."
PAIRS=${1:-6}
THREADS=${2:-2}
OUT=${3:-/tmp/fastdepth_latency}
PYTHON=${PYTHON:-$( [ -x /root/torchenv/bin/python ] && echo /root/torchenv/bin/python || echo python3 )}
mkdir -p "$OUT"
cargo build --release --example bench_fastdepth
files=()
for i in $(seq 1 "$PAIRS"); do
  RAYON_NUM_THREADS=$THREADS ./target/release/examples/bench_fastdepth --plain 5 --json "$OUT/fathom_run$i.json" >/dev/null
  "$PYTHON" tools/bench/bench_fastdepth_torch.py --threads "$THREADS" --json "$OUT/torch_run$i.json" >/dev/null
  files+=("$OUT/fathom_run$i.json" "$OUT/torch_run$i.json")
  echo "pair $i of $PAIRS done" >&2
done
python3 tools/bench/pairs.py "${files[@]}"
