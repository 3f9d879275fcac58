#!/usr/bin/env bash
# Run fathom's kernel benchmark and PyTorch's (tools/bench/bench_torch.py) with the same
# thread count, then print a markdown comparison (tools/bench/compare.py).
#
# Setup of the PyTorch venv (once, outside the repo; PyTorch is only a reference):
#   python3 -m venv ~/fathom-torch && ~/fathom-torch/bin/pip install torch safetensors numpy
#
# Usage (from anywhere inside the repo):
#   tools/bench/run_all.sh [--repeat K] [extra args passed to bench_torch.py, e.g. --runs 10]
# Environment:
#   FATHOM_TORCH_PY     python of the torch venv      (default ~/fathom-torch/bin/python)
#   RAYON_NUM_THREADS   threads for both frameworks   (default: nproc)
#   FATHOM_BENCH_PKG    cargo package of the example  (default: the crate holding
#                       examples/bench_kernels.rs, found automatically)
# With --repeat K the two benchmarks alternate K times (fathom, torch, fathom, torch...)
# so both see similar machine noise; compare.py keeps the best time per case.
set -euo pipefail

repeat=1
extra=()
while [[ $# -gt 0 ]]; do
  case "$1" in
    --repeat) repeat="$2"; shift 2 ;;
    --repeat=*) repeat="${1#*=}"; shift ;;
    *) extra+=("$1"); shift ;;
  esac
done

root="$(cd "$(dirname "${BASH_SOURCE[0]}")/../.." && pwd)"
py="${FATHOM_TORCH_PY:-$HOME/fathom-torch/bin/python}"
threads="${RAYON_NUM_THREADS:-$(nproc)}"
pkg="${FATHOM_BENCH_PKG:-}"
export RAYON_NUM_THREADS="$threads"

if [[ ! -x "$py" ]]; then
  echo "PyTorch python not found at $py (set FATHOM_TORCH_PY)" >&2
  exit 1
fi

cd "$root"
if [[ -z "$pkg" ]]; then
  ex="$(ls examples/bench_kernels.rs */examples/bench_kernels.rs 2>/dev/null | head -n1 || true)"
  if [[ -z "$ex" ]]; then
    echo "examples/bench_kernels.rs not found in any crate (set FATHOM_BENCH_PKG)" >&2
    exit 1
  fi
  pkg="$(sed -n 's/^name *= *"\(.*\)"/\1/p' "$(dirname "$(dirname "$ex")")/Cargo.toml" | head -n1)"
fi
echo "== building bench_kernels (release)" >&2
cargo build --release -p "$pkg" --example bench_kernels >&2

files=()
for ((i = 1; i <= repeat; i++)); do
  if [[ "$repeat" -gt 1 ]]; then suf="_$i"; else suf=""; fi
  fj="/tmp/fathom_bench${suf}.json"
  tj="/tmp/torch_bench${suf}.json"
  echo "== [$i/$repeat] fathom ($threads threads) -> $fj" >&2
  cargo run --release -p "$pkg" --example bench_kernels -- --json "$fj" >&2
  echo "== [$i/$repeat] pytorch ($threads threads) -> $tj" >&2
  "$py" tools/bench/bench_torch.py --threads "$threads" --json "$tj" ${extra[@]+"${extra[@]}"} >&2
  files+=("$fj" "$tj")
done

python3 tools/bench/compare.py "${files[@]}"
