"""Converts a PyTorch checkpoint (.pth / .pt) to safetensors for fathom's strict loader
(`fathom_nn::checkpoint::load`), e.g. GuidedDecoding's GuideDepth / GuideDepth-S weights or
uw_depth's UDFNet checkpoints (e22, e11 "with_infguidance", e24 null-prior).

Accepted layouts: a plain state_dict; a dict holding it under 'model', 'state_dict',
'model_state_dict' or 'net' (searched in that order, nested dicts too); with --unsafe, a pickled
nn.Module. A leading 'module.' (DataParallel / DDP) is stripped from every key. Floating tensors
are written as float32 (or --dtype f16 / bf16 / keep); integer tensors (BatchNorm's
num_batches_tracked) stay int64.

Usage:
  python tools/convert_pth.py IN.pth OUT.safetensors [--dtype f32|f16|bf16|keep]
                              [--prefix PREFIX] [--drop REGEX] [--unsafe]
  --prefix  prepends PREFIX to every key (e.g. 'guidedepth.' to load GuideDepth weights into
            the KD student, whose GuideDepth lives under that prefix);
  --drop    removes keys matching REGEX (e.g. '^encoder\\.original_model\\.classifier\\.'
            if a model without the classifier is wanted; fathom's UwDepth keeps it).
Needs torch and safetensors (e.g. /root/torchenv/bin/python).
"""
import argparse
import re
import sys
from collections import OrderedDict

import torch
from safetensors.torch import save_file

CONTAINER_KEYS = ("model", "state_dict", "model_state_dict", "net")


def find_state_dict(obj):
    if isinstance(obj, torch.nn.Module):
        return obj.state_dict()
    if isinstance(obj, dict):
        if obj and all(isinstance(v, torch.Tensor) for v in obj.values()):
            return obj
        for k in CONTAINER_KEYS:
            if k in obj:
                found = find_state_dict(obj[k])
                if found is not None:
                    return found
    return None


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("input")
    ap.add_argument("output")
    ap.add_argument("--dtype", default="f32", choices=["f32", "f16", "bf16", "keep"])
    ap.add_argument("--prefix", default="")
    ap.add_argument("--drop", default=None)
    ap.add_argument("--unsafe", action="store_true", help="allow pickled objects (weights_only=False); only for trusted files")
    args = ap.parse_args()

    obj = torch.load(args.input, map_location="cpu", weights_only=not args.unsafe)
    sd = find_state_dict(obj)
    if sd is None:
        keys = list(obj.keys()) if isinstance(obj, dict) else type(obj).__name__
        sys.exit(f"no state_dict found in {args.input} (top level: {keys})")

    target = {"f32": torch.float32, "f16": torch.float16, "bf16": torch.bfloat16, "keep": None}[args.dtype]
    drop = re.compile(args.drop) if args.drop else None
    out = OrderedDict()
    for k, v in sd.items():
        if not isinstance(v, torch.Tensor):
            continue
        while k.startswith("module."):
            k = k[len("module."):]
        if drop and drop.search(k):
            continue
        k = args.prefix + k
        if k in out:
            sys.exit(f"duplicate key after stripping 'module.': {k}")
        if v.is_floating_point() and target is not None:
            v = v.to(target)
        out[k] = v.detach().clone().contiguous()

    save_file(out, args.output, metadata={"source": args.input})
    n_params = sum(v.numel() for k, v in out.items() if v.is_floating_point() and not k.endswith(("running_mean", "running_var")))
    print(f"wrote {args.output}: {len(out)} tensors, {n_params:,} float elements outside BN statistics")


if __name__ == "__main__":
    main()
