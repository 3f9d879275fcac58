"""Checks `fathom predict --model unet-resnet34|unet-resnet50` against fastai on the same weights.

Builds the thesis's learner network with fastai 2.8.12 (`create_unet_model(arch, 1, (H, W),
pretrained=False, blur=True, norm_type=NormType.Weight, self_attention=True, y_range=(0, D))`,
the options of src/experiment/unet_task.rs), gives it non-trivial state (a few training-mode
forwards under no_grad move the BatchNorm statistics and the spectral norm's u, v; γ of the
self-attention is set to 0.5), writes its state_dict as safetensors, runs fathom's CLI on an
RGB tensor in [0, 1] and compares `depth` with fastai's eval-mode output for the same image
normalised with the ImageNet statistics (`normalize(imagenet_stats)`).

Nothing here is a dependency: run it in the reference virtualenv (torch, torchvision, fastai,
safetensors) from the repo root after `cargo build --release --bin fathom`:
  ~/fathom-torch/bin/python tools/check_unet_predict.py [--arch resnet34|resnet50]
      [--height 224 --width 224] [--max-depth 80]
Prints the largest relative difference (max |Δ| / max |fastai|) and exits 1 above 1e-4.
"""
import argparse
import os
import subprocess
import sys
import tempfile
import warnings

import torch
from fastai.layers import NormType
from fastai.vision.learner import create_unet_model
from safetensors.torch import load_file, save_file
from torchvision.models import resnet34, resnet50

MEAN = torch.tensor([0.485, 0.456, 0.406])[None, :, None, None]
STD = torch.tensor([0.229, 0.224, 0.225])[None, :, None, None]


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--arch", default="resnet34", choices=["resnet34", "resnet50"])
    ap.add_argument("--height", type=int, default=224)
    ap.add_argument("--width", type=int, default=224)
    ap.add_argument("--max-depth", type=float, default=80.0)
    ap.add_argument("--fathom", default="target/release/fathom")
    a = ap.parse_args()
    warnings.filterwarnings("ignore")
    torch.manual_seed(0)
    arch = {"resnet34": resnet34, "resnet50": resnet50}[a.arch]
    m = create_unet_model(arch, 1, (a.height, a.width), pretrained=False, blur=True,
                          norm_type=NormType.Weight, self_attention=True,
                          y_range=(0.0, a.max_depth))
    m.layers[5].conv2[2].gamma.data.fill_(0.5)
    m.train()
    with torch.no_grad():
        for _ in range(3):
            m(torch.rand(2, 3, a.height, a.width) * 2 - 1)
    m.eval()
    rgb = torch.rand(1, 3, a.height, a.width, generator=torch.Generator().manual_seed(1))
    with torch.no_grad():
        want = m((rgb - MEAN) / STD)
    with tempfile.TemporaryDirectory() as d:
        weights, inp, out = (os.path.join(d, f) for f in ("w.safetensors", "x.safetensors",
                                                          "y.safetensors"))
        save_file({k: v.contiguous() for k, v in m.state_dict().items()}, weights)
        save_file({"rgb": rgb.contiguous()}, inp)
        cmd = [a.fathom, "predict", "--model", f"unet-{a.arch}", "--weights", weights,
               "--input", inp, "--output", out, "--max-depth", str(a.max_depth)]
        subprocess.run(cmd, check=True)
        got = load_file(out)["depth"]
    err = float((got - want).abs().max() / want.abs().max())
    print(f"unet-{a.arch} {a.height}x{a.width}: fathom vs fastai max |Δ| / max |y| = {err:.2e} "
          f"(output {float(want.min()):.3f}–{float(want.max()):.3f} m)")
    sys.exit(0 if err <= 1e-4 else 1)


if __name__ == "__main__":
    main()
