"""Peak memory of one forward+backward pass of the ResNet-34-sized graph of
examples/memory_resnet34.rs, in PyTorch (eager, CPU, f32), for the comparison in BENCHMARKS.md.

Setup (once, outside the repo): python3 -m venv ~/fathom-torch && ~/fathom-torch/bin/pip install torch
Run: ~/fathom-torch/bin/python tools/bench/memory_resnet34.py [--threads N]
"""
import argparse
import os
import time

import torch
import torch.nn.functional as F


def status_kb(key):
    with open("/proc/self/status") as f:
        for line in f:
            if line.startswith(key):
                return int(line.split()[1])
    return 0


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--threads", type=int, default=int(os.environ.get("RAYON_NUM_THREADS", os.cpu_count())))
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    torch.manual_seed(0)
    before = status_kb("VmRSS:")
    params = []

    def conv(c_out, c_in, k):
        w = (torch.randn(c_out, c_in, k, k) * (2.0 / (c_in * k * k)) ** 0.5).requires_grad_()
        params.append(w)
        return w

    def bn(c):
        g, b = torch.ones(c, requires_grad=True), torch.zeros(c, requires_grad=True)
        params.extend([g, b])
        return g, b

    def conv_bn(x, c_out, k, stride, relu):
        w = conv(c_out, x.shape[1], k)
        g, b = bn(c_out)
        y = F.conv2d(x, w, stride=stride, padding=k // 2)
        y = F.batch_norm(y, None, None, g, b, training=True, eps=1e-5)
        return F.relu(y) if relu else y

    def block(x, c_out, stride):
        h = conv_bn(x, c_out, 3, stride, True)
        h = conv_bn(h, c_out, 3, 1, False)
        skip = conv_bn(x, c_out, 1, stride, False) if stride != 1 or x.shape[1] != c_out else x
        return F.relu(h + skip)

    x = torch.rand(8, 3, 224, 224)
    t = time.time()
    h = conv_bn(x, 64, 7, 2, True)
    h = F.max_pool2d(h, 3, 2, 1)
    for c, n, s in [(64, 3, 1), (128, 4, 2), (256, 6, 2), (512, 3, 2)]:
        for i in range(n):
            h = block(h, c, s if i == 0 else 1)
    feat = F.adaptive_avg_pool2d(h, 1).reshape(8, 512)
    fc = (torch.randn(512, 1000) * 0.01).requires_grad_()
    params.append(fc)
    loss = (feat @ fc).square().mean()
    fwd = time.time() - t
    loss.backward()
    total = time.time() - t
    n_params = sum(p.numel() for p in params)
    print(f"pytorch {torch.__version__} resnet34-sized fwd+bwd, batch 8, 224x224, f32: {n_params} parameters, {args.threads} threads")
    print(f"rss before: {before / 1024:.0f} MiB")
    print(f"peak rss (VmHWM): {status_kb('VmHWM:') / 1024:.0f} MiB")
    print(f"forward {fwd:.2f} s, forward+backward {total:.2f} s, loss {loss.item():.5f}")


if __name__ == "__main__":
    main()
