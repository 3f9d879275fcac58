#!/usr/bin/env python3
"""PyTorch (and ONNX Runtime) side of the model-zoo benchmark (reference numbers; not a dependency).

For one model of fathom's zoo, as re-implemented in tools/fixtures/ with the original modules:
- training step: forward in train mode + L1 loss on the depth output (+ 0.2 · the MAE-KD term
  against a frozen teacher for a distilling KD student variant, --variant) + backward + Adam
  (lr 1e-5), batch --batch, median of --runs steps after 2 warm-up steps;
- batch-1 inference in eval mode under torch.inference_mode(), median of --runs;
- with --onnx: the same eval network exported to ONNX (opset 17) and run by onnxruntime's CPU
  provider with --threads intra-op threads, one inter-op thread and spinning off;
- peak resident memory (VmHWM) of the process and its RSS before the first training step.
Prints one JSON object (the same keys as `fathom bench --json`).

    python tools/bench/bench_models_torch.py fastdepth --height 224 --width 224 [--onnx]

tools/bench/bench_zoo.sh alternates this script with `fathom bench` and prints the table.
"""

import argparse
import json
import math
import os
import statistics
import sys
import tempfile
import time
import warnings

import torch
import torch.nn.functional as F

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, os.path.join(HERE, "..", "fixtures"))
from kd_nets import GuideDepth, KdStudent, UwDepth  # noqa: E402
from make_fastdepth_fixtures import MobileNetSkipAdd  # noqa: E402
from make_gan_fixtures import (NLayerDiscriminator, ResnetGenerator, UnetGenerator,  # noqa: E402
                               norm_layer)
from seed002_nets import MultiScaleFineStage, StyleTransferStage  # noqa: E402


class UwDepthDepth(torch.nn.Module):
    """UwDepth with its prior as a second input and only the depth output (for L1 and ONNX)."""

    def __init__(self):
        super().__init__()
        self.net = UwDepth(80)

    def forward(self, rgb, prior):
        return self.net(rgb, prior)[0]


class KdStudentWithTeacher(torch.nn.Module):
    """The KD student; a distilling variant's training forward also runs the frozen UwDepth
    teacher (eval mode, no graph, the all-zero prior) and returns the MAE-KD term of eq. 3 on
    max-pooled features, as `fathom bench kd-student` does. Eval mode: the prediction only."""

    def __init__(self, variant):
        super().__init__()
        self.student = KdStudent(variant)
        self.teacher = UwDepth(80) if variant != "baseline" else None
        if self.teacher is not None:
            self.teacher.requires_grad_(False)

    def train(self, mode=True):
        super().train(mode)
        if self.teacher is not None:
            self.teacher.eval()
        return self

    def forward(self, rgb):
        y, fs = self.student(rgb)
        if not self.training or self.teacher is None:
            return y
        n, _, h, w = rgb.shape
        with torch.no_grad():
            ft = self.teacher(rgb, torch.zeros(n, 2, h // 2, w // 2))[2]
        k = ft.shape[2] // (fs.shape[2] // 2)
        return y, (F.max_pool2d(ft, k) - F.max_pool2d(fs, 2)).abs().mean()


def unet(arch, h, w):
    """The thesis's learner network (src/experiment/unet_task.rs) built by fastai itself."""
    from fastai.layers import NormType
    from fastai.vision.learner import create_unet_model
    from torchvision.models import resnet34, resnet50
    return create_unet_model({"resnet34": resnet34, "resnet50": resnet50}[arch], 1, (h, w),
                             pretrained=False, blur=True, norm_type=NormType.Weight,
                             self_attention=True, y_range=(0.0, 10.0))


def gan_init(net):
    """The original's `init_weights(net, 'normal', 0.02)` on the convolutions."""
    for m in net.modules():
        if isinstance(m, (torch.nn.Conv2d, torch.nn.ConvTranspose2d)):
            torch.nn.init.normal_(m.weight, 0.0, 0.02)
            if m.bias is not None:
                torch.nn.init.zeros_(m.bias)


class Pix2Pix(torch.nn.Module):
    """The original's pix2pix defaults: unet_256 (as many levels as the input allows, as
    fathom's task) with dropout, the 6-channel PatchGAN, both with batch norm. `forward` is the
    generator (inference); `train_step` is `optimize_parameters` (D, then G with D frozen)."""

    def __init__(self, h, w):
        super().__init__()
        levels = min(8, min(h, w).bit_length() - 1)
        self.netG = UnetGenerator(3, 3, levels, 64, norm_layer("batch"), use_dropout=True)
        self.netD = NLayerDiscriminator(6, 64, 3, norm_layer("batch"))
        gan_init(self)
        betas = (0.5, 0.999)
        self.opt_g = torch.optim.Adam(self.netG.parameters(), lr=2e-4, betas=betas)
        self.opt_d = torch.optim.Adam(self.netD.parameters(), lr=2e-4, betas=betas)

    def forward(self, a):
        return self.netG(a)

    def train_step(self, a, b):
        bce = torch.nn.functional.binary_cross_entropy_with_logits
        fake = self.netG(a)
        for p in self.netD.parameters():
            p.requires_grad_(True)
        self.opt_d.zero_grad(set_to_none=True)
        pf = self.netD(torch.cat([a, fake.detach()], 1))
        pr = self.netD(torch.cat([a, b], 1))
        (0.5 * (bce(pf, torch.zeros_like(pf)) + bce(pr, torch.ones_like(pr)))).backward()
        self.opt_d.step()
        for p in self.netD.parameters():
            p.requires_grad_(False)
        self.opt_g.zero_grad(set_to_none=True)
        pf = self.netD(torch.cat([a, fake], 1))
        (bce(pf, torch.ones_like(pf)) + 100.0 * (fake - b).abs().mean()).backward()
        self.opt_g.step()


class CycleGan(torch.nn.Module):
    """The original's CycleGAN defaults: two resnet_9blocks generators, two instance-norm
    PatchGANs, 50-image pools. `forward` is G_A (inference); `train_step` is
    `optimize_parameters` (G_A and G_B with the discriminators frozen, then D_A and D_B)."""

    def __init__(self):
        super().__init__()
        inorm = norm_layer("instance")
        self.netG_A = ResnetGenerator(3, 3, 64, inorm, n_blocks=9)
        self.netG_B = ResnetGenerator(3, 3, 64, inorm, n_blocks=9)
        self.netD_A = NLayerDiscriminator(3, 64, 3, inorm)
        self.netD_B = NLayerDiscriminator(3, 64, 3, inorm)
        gan_init(self)
        betas = (0.5, 0.999)
        g = list(self.netG_A.parameters()) + list(self.netG_B.parameters())
        d = list(self.netD_A.parameters()) + list(self.netD_B.parameters())
        self.opt_g = torch.optim.Adam(g, lr=2e-4, betas=betas)
        self.opt_d = torch.optim.Adam(d, lr=2e-4, betas=betas)
        self.pools = ([], [])

    def forward(self, a):
        return self.netG_A(a)

    def pool(self, i, fake):
        out = []
        for img in fake.detach().split(1):
            p = self.pools[i]
            if len(p) < 50:
                p.append(img)
                out.append(img)
            elif torch.rand(1).item() > 0.5:
                j = int(torch.randint(0, 50, (1,)).item())
                out.append(p[j])
                p[j] = img
            else:
                out.append(img)
        return torch.cat(out)

    def train_step(self, a, b):
        mse = torch.nn.functional.mse_loss
        l1 = torch.nn.functional.l1_loss
        fake_b = self.netG_A(a)
        rec_a = self.netG_B(fake_b)
        fake_a = self.netG_B(b)
        rec_b = self.netG_A(fake_a)
        ds = list(self.netD_A.parameters()) + list(self.netD_B.parameters())
        for p in ds:
            p.requires_grad_(False)
        self.opt_g.zero_grad(set_to_none=True)
        pa, pb = self.netD_A(fake_b), self.netD_B(fake_a)
        loss = (mse(pa, torch.ones_like(pa)) + mse(pb, torch.ones_like(pb))
                + 10 * l1(rec_a, a) + 10 * l1(rec_b, b)
                + 5 * l1(self.netG_A(b), b) + 5 * l1(self.netG_B(a), a))
        loss.backward()
        self.opt_g.step()
        for p in ds:
            p.requires_grad_(True)
        self.opt_d.zero_grad(set_to_none=True)
        for d, real, fake in ((self.netD_A, b, self.pool(1, fake_b)),
                              (self.netD_B, a, self.pool(0, fake_a))):
            pr, pf = d(real), d(fake)
            (0.5 * (mse(pr, torch.ones_like(pr)) + mse(pf, torch.zeros_like(pf)))).backward()
        self.opt_d.step()


def build(name, variant="", h=224, w=224):
    if name == "pix2pix":
        return Pix2Pix(h, w)
    if name == "cyclegan":
        return CycleGan()
    if name == "multiscale":
        return MultiScaleFineStage(h, w)
    if name == "style-transfer":
        return StyleTransferStage()
    if name in ("unet-resnet34", "unet-resnet50"):
        return unet(name[len("unet-"):], h, w)
    if name == "kd-student":
        return KdStudentWithTeacher(variant or "kd-gtm-glfm")
    if name == "fastdepth":
        return MobileNetSkipAdd()
    if name == "guidedepth":
        return GuideDepth()
    if name == "guidedepth-s":
        return GuideDepth((32, 8, 4), (32, 8, 4))
    if name == "uwdepth":
        return UwDepthDepth()
    if name == "midas-small":
        # MiDaS's module tree on timm's tf_efficientnet_lite3 (needs `pip install timm`). Its
        # step here is L1 on the output; `fathom bench midas-small` times MiDaS's SSI loss.
        from make_midas_fixtures import MidasSmall
        return MidasSmall()
    if name == "dfnet":
        # TransCG's DFNet on cat(RGB, normalised raw depth). Its step here is L1 on the output;
        # `fathom bench dfnet` times TransCG's preparation and loss too (TransCG prepares samples
        # in its data loader's workers).
        from make_dfnet_fixtures import DFNet
        return DFNet()
    if name == "srnet-trans":
        # The transliteration of fathom's SRNet-Trans, returning the fused depth. Its step here
        # is L1 on it; `fathom bench srnet-trans` times its own loss (SI + SSIM + smoothness on
        # both masks, both stages) and TransCG's preparation too.
        from srnet_trans_net import SrnetTrans

        class Fused(SrnetTrans):
            """Pads as fathom's task does (bottom and right to multiples of 32: RGB by its edge,
            the sparse depth with holes; `rays` come at the padded size) and crops back."""

            def forward(self, rgb, sparse, rays):
                (h, w), (ph, pw) = rgb.shape[-2:], rays.shape[-2:]
                rgb = F.pad(rgb, (0, pw - w, 0, ph - h), mode="replicate")
                sparse = F.pad(sparse, (0, pw - w, 0, ph - h))
                return super().forward(rgb, sparse, rays)[2][..., :h, :w]
        return Fused()
    raise SystemExit(f"unknown model {name!r} (fastdepth, guidedepth, guidedepth-s, uwdepth, "
                     "kd-student, unet-resnet34, unet-resnet50, pix2pix, cyclegan, multiscale, "
                     "style-transfer, midas-small, dfnet, srnet-trans)")


def inputs(name, n, h, w):
    g = torch.Generator().manual_seed(0)
    rgb = torch.rand(n, 3, h, w, generator=g)
    if name == "uwdepth":
        # The all-zero "no priors" map, as `fathom bench` feeds a batch without sparse depth.
        return (rgb, torch.zeros(n, 2, h // 2, w // 2))
    if name == "dfnet":
        return (torch.cat((rgb, torch.rand(n, 1, h, w, generator=g)), 1),)
    if name == "srnet-trans":
        # As `fathom bench`: depth in 0.4–0.9 m missing on a fifth of the pixels, a 60° camera.
        depth = 0.4 + 0.5 * torch.rand(n, 1, h, w, generator=g)
        holes = torch.rand(n, 1, h, w, generator=g) < 0.2
        ph, pw = -(-h // 32) * 32, -(-w // 32) * 32
        f = w / (2 * math.tan(math.radians(30)))
        u = (torch.arange(pw, dtype=torch.float32) - (w - 1) / 2) / f
        v = (torch.arange(ph, dtype=torch.float32) - (h - 1) / 2) / f
        rays = torch.stack((u.expand(ph, pw), v[:, None].expand(ph, pw))).expand(n, 2, ph, pw)
        return (rgb, torch.where(holes, torch.zeros_like(depth), depth), rays.contiguous())
    return (rgb,)


def rss_kib(field):
    with open("/proc/self/status") as f:
        for line in f:
            if line.startswith(field + ":"):
                return int(line.split()[1])
    return 0


def median_ms(f, runs, warmup):
    for _ in range(warmup):
        f()
    times = []
    for _ in range(runs):
        t = time.perf_counter()
        f()
        times.append((time.perf_counter() - t) * 1e3)
    return statistics.median(times)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("model")
    ap.add_argument("--variant", default="", help="the KD student's variant (as fathom bench)")
    ap.add_argument("--height", type=int, default=224)
    ap.add_argument("--width", type=int, default=224)
    ap.add_argument("--batch", type=int, default=8)
    ap.add_argument("--runs", type=int, default=10)
    ap.add_argument("--train-runs", type=int, default=5)
    ap.add_argument("--threads", type=int,
                    default=int(os.environ.get("RAYON_NUM_THREADS", os.cpu_count() or 1)))
    ap.add_argument("--onnx", action="store_true")
    a = ap.parse_args()
    warnings.filterwarnings("ignore", category=DeprecationWarning)
    torch.set_num_threads(a.threads)
    torch.manual_seed(0)
    model = build(a.model, a.variant, a.height, a.width)
    out = {"framework": "pytorch", "version": torch.__version__, "model": a.model,
           "variant": a.variant, "height": a.height, "width": a.width, "batch": a.batch, "threads": a.threads}

    model.eval()
    one = inputs(a.model, 1, a.height, a.width)
    with torch.inference_mode():
        out["inference_ms"] = median_ms(lambda: model(*one), a.runs, 2)

    if a.onnx:
        import onnxruntime as ort
        with tempfile.TemporaryDirectory() as d:
            path = os.path.join(d, "m.onnx")
            names = (["rgb", "sparse", "rays"] if a.model == "srnet-trans"
                     else ["rgb", "prior"])[: len(one)]
            torch.onnx.export(model, one, path, opset_version=17, input_names=names,
                              dynamo=False)
            so = ort.SessionOptions()
            so.intra_op_num_threads = a.threads
            so.inter_op_num_threads = 1
            so.add_session_config_entry("session.intra_op.allow_spinning", "0")
            sess = ort.InferenceSession(path, so, providers=["CPUExecutionProvider"])
            feed = {n: t.numpy() for n, t in zip(names, one)}
            out["onnxruntime_version"] = ort.__version__
            out["onnxruntime_ms"] = median_ms(lambda: sess.run(None, feed), a.runs, 2)

    model.train()
    batch = inputs(a.model, a.batch, a.height, a.width)
    target = torch.full((a.batch, 1, a.height, a.width), 2.0)
    opt = torch.optim.Adam(model.parameters(), lr=1e-5)

    def step():
        if a.model in ("pix2pix", "cyclegan"):
            # A: the image in [-1, 1]; B: a depth image in three channels.
            model.train_step(batch[0] * 2 - 1, (target / 5 - 1).expand(-1, 3, -1, -1))
            return
        if a.model in ("multiscale", "style-transfer"):
            # Their own losses and optimizers (tools/fixtures/seed002_nets.py), as `fathom bench`
            # times each task's own loss.
            model.train_step(batch[0], target)
            return
        opt.zero_grad(set_to_none=True)
        y = model(*batch)
        kd = 0.0
        if isinstance(y, tuple):
            y, kd = y[0], 0.2 * y[1]
        if y.shape[-2:] != target.shape[-2:]:
            y = F.interpolate(y, size=target.shape[-2:], mode="bilinear", align_corners=False)
        (F.l1_loss(y, target) + kd).backward()
        opt.step()

    out["rss_before_train_mib"] = rss_kib("VmRSS") / 1024
    out["train_step_ms"] = median_ms(step, a.train_runs, 2)
    out["train_images_per_s"] = a.batch / out["train_step_ms"] * 1e3
    out["peak_rss_mib"] = rss_kib("VmHWM") / 1024
    print(json.dumps(out))


if __name__ == "__main__":
    main()
