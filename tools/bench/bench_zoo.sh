#!/usr/bin/env bash
# The model-zoo benchmark: `fathom bench` and PyTorch (tools/bench/bench_models_torch.py, with
# ONNX Runtime for inference) alternated model by model, --repeat times, same thread count; then
# a markdown table of medians and torch/fathom ratios (tools/bench/zoo_table.py).
#
# Setup of the reference venv (once, outside the repo):
#   python3 -m venv ~/fathom-torch && ~/fathom-torch/bin/pip install torch safetensors numpy onnx onnxruntime
#   (and torchvision fastai for the U-Nets)
#
# Usage: tools/bench/bench_zoo.sh [--repeat K] [--batch B] [--out FILE.jsonl] [--models a,b | --kd | --unet | --gan | --midas | --transparent | --all]
#   (default: the four networks; --kd: the six KD student variants; --unet: the two U-Nets;
#   --gan: seed 002's Pix2Pix, CycleGAN (the step: every network's update), multi-scale
#   network (the fine stage) and style-transfer CNN (the transfer stage); --all: all of them;
#   --midas: seed 003's comparison, MiDaS v2.1 small at its 256×256, at the 64×256 its resize
#   gives a 375×1242 KITTI image and at the full 384×1248, FastDepth at its 224×224 and at
#   384×1248 (needs timm in the venv); --transparent: seed 004's SRNet-Trans and DFNet at TransCG's
#   240×320;
#   --batch: the training step's batch, 8 unless given — the GANs' originals train at 1)
# Environment: FATHOM_TORCH_PY (default ~/fathom-torch/bin/python), RAYON_NUM_THREADS (default
# nproc), FATHOM_SIMD=avx2|portable to force a lower instruction set for fathom.
set -euo pipefail

repeat=3
batch=8
out=/tmp/fathom_zoo.jsonl
models="fastdepth:224x224,guidedepth:224x224,guidedepth-s:224x224,uwdepth:224x256"
# The KD student's variants (model/variant:HxW), with --models "$kd_models" or appended to it.
kd_models="kd-student/baseline:224x224,kd-student/kd:224x224,kd-student/kd-gtm:224x224"
kd_models+=",kd-student/kd-gtm-glfm:224x224,kd-student/kd-gtm-paper:224x224"
kd_models+=",kd-student/kd-gtm-glfm-paper:224x224"
# fastai's Dynamic U-Nets (seed 001), at the thesis's 224×224.
unet_models="unet-resnet34:224x224,unet-resnet50:224x224"
# Seed 002's networks: the GANs at the original's 256×256, the multi-scale network at Eigen et
# al.'s 228×304, the style-transfer CNN at 256×256.
gan_models="pix2pix:256x256,cyclegan:256x256,multiscale:228x304,style-transfer:256x256"
# Seed 003's MiDaS v2.1 small (docs/models/midas_small.md, "Inference size").
midas_models="midas-small:256x256,midas-small:64x256,midas-small:384x1248,fastdepth:224x224,fastdepth:384x1248"
# Seed 004's transparent-object depth completion, at TransCG's training size.
transparent_models="dfnet:240x320,srnet-trans:240x320"
while [[ $# -gt 0 ]]; do
  case "$1" in
    --repeat) repeat="$2"; shift 2 ;;
    --batch) batch="$2"; shift 2 ;;
    --out) out="$2"; shift 2 ;;
    --models) models="$2"; shift 2 ;;
    --all) models="$models,$kd_models,$unet_models,$gan_models,$midas_models,$transparent_models"; shift ;;
    --transparent) models="$transparent_models"; shift ;;
    --midas) models="$midas_models"; shift ;;
    --gan) models="$gan_models"; shift ;;
    --kd) models="$kd_models"; shift ;;
    --unet) models="$unet_models"; shift ;;
    *) echo "unknown argument $1" >&2; exit 2 ;;
  esac
done

root="$(cd "$(dirname "${BASH_SOURCE[0]}")/../.." && pwd)"
py="${FATHOM_TORCH_PY:-$HOME/fathom-torch/bin/python}"
threads="${RAYON_NUM_THREADS:-$(nproc)}"
export RAYON_NUM_THREADS="$threads"
[[ -x "$py" ]] || { echo "PyTorch python not found at $py (set FATHOM_TORCH_PY)" >&2; exit 1; }

cd "$root"
cargo build --release --bin fathom >&2
: > "$out"
for ((i = 1; i <= repeat; i++)); do
  for spec in ${models//,/ }; do
    m="${spec%%:*}"; hw="${spec#*:}"; h="${hw%x*}"; w="${hw#*x}"
    v=""; [[ "$m" == */* ]] && { v="${m#*/}"; m="${m%%/*}"; }
    echo "== [$i/$repeat] $m ${v:+($v) }${h}x${w}" >&2
    ./target/release/fathom bench "$m" --variant "$v" --height "$h" --width "$w" --batch "$batch" \
      --runs 10 --json | sed 's/^{/{"framework":"fathom",/' >> "$out"
    "$py" tools/bench/bench_models_torch.py "$m" --variant "$v" --height "$h" --width "$w" \
      --batch "$batch" --runs 10 --threads "$threads" --onnx >> "$out"
  done
done
python3 tools/bench/zoo_table.py "$out"
