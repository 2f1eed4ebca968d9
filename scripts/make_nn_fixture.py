#!/usr/bin/env python3
"""Make tests/fixtures/nn/: RoadSeg, RoadSeg-Cartesian with T-Net and SqueezeSegV2 (width
divisor 4) written independently in PyTorch, with random weights and BatchNorm statistics, run
once in eval mode on a fixed input. Each network gives NAME.safetensors (its state_dict, less
num_batches_tracked) and NAME_io.safetensors (`input` [2, C, 8, 72] and `logits` [2, 1, 8, 72]).
tests/nn_fixture.rs loads the weights into labeler's networks and requires the same logits.

Run once, with any torch >= 1.13 and safetensors (e.g. Debian's python3-torch and a venv with
--system-site-packages and `pip install safetensors`):  python scripts/make_nn_fixture.py
"""
import os
import sys

import torch
import torch.nn as nn
import torch.nn.functional as F
from safetensors.torch import save_file

DIV = 4
ROWS, COLS, BATCH = 8, 72, 2
VAR_FLOOR = 0.25


def c(n):
    return max(n // DIV, 1)


def wrap(x, p):
    """p columns added on each side from the other end (the azimuth closes on itself)."""
    return F.pad(x, (p, p, 0, 0), mode="circular") if p else x


def wrap_max_pool(x, k, stride_w):
    p = k // 2
    return F.max_pool2d(wrap(x, p), k, stride=(1, stride_w), padding=(p, 0))


class WrapConv(nn.Module):
    def __init__(self, cin, cout, k, stride_w=1):
        super().__init__()
        self.pad = k // 2
        self.conv = nn.Conv2d(cin, cout, k, stride=(1, stride_w), padding=(self.pad, 0))

    def forward(self, x):
        return self.conv(wrap(x, self.pad))


class ConvBnRelu(nn.Module):
    def __init__(self, cin, cout, k, stride_w=1):
        super().__init__()
        self.conv = WrapConv(cin, cout, k, stride_w)
        self.bn = nn.BatchNorm2d(cout)

    def forward(self, x):
        return F.relu(self.bn(self.conv(x)))


class Fire(nn.Module):
    def __init__(self, cin, s, e):
        super().__init__()
        self.squeeze = ConvBnRelu(cin, s, 1)
        self.expand1 = ConvBnRelu(s, e, 1)
        self.expand3 = ConvBnRelu(s, e, 3)

    def forward(self, x):
        s = self.squeeze(x)
        return torch.cat([self.expand1(s), self.expand3(s)], 1)


class FireDeconv(nn.Module):
    def __init__(self, cin, s, e):
        super().__init__()
        self.squeeze = ConvBnRelu(cin, s, 1)
        self.deconv = nn.ConvTranspose2d(s, s, (1, 4), stride=(1, 2))
        self.deconv_bn = nn.BatchNorm2d(s)
        self.expand1 = ConvBnRelu(s, e, 1)
        self.expand3 = ConvBnRelu(s, e, 3)

    def forward(self, x):
        s = self.squeeze(x)
        w = s.shape[3]
        # Transposed convolution over the circularly padded input: with PyTorch's padding=1
        # the columns cut at either edge are exactly those wrapped around here.
        up = self.deconv(wrap(s, 1))[..., 3 : 3 + 2 * w]
        up = F.relu(self.deconv_bn(up))
        return torch.cat([self.expand1(up), self.expand3(up)], 1)


class Cam(nn.Module):
    def __init__(self, ch):
        super().__init__()
        inner = max(ch // 16, 1)
        self.reduce = nn.Conv2d(ch, inner, 1)
        self.expand = nn.Conv2d(inner, ch, 1)

    def forward(self, x):
        gate = torch.sigmoid(self.expand(F.relu(self.reduce(wrap_max_pool(x, 7, 1)))))
        return x * gate


class Head(nn.Module):
    def __init__(self, ch):
        super().__init__()
        self.norm = nn.InstanceNorm2d(ch, affine=True)

    def forward(self, x):
        return self.norm(x).sum(1, keepdim=True)


class TNet(nn.Module):
    def __init__(self):
        super().__init__()
        self.conv1 = nn.Conv2d(3, c(32), 1)
        self.bn1 = nn.BatchNorm2d(c(32))
        self.conv2 = nn.Conv2d(c(32), c(64), 1)
        self.bn2 = nn.BatchNorm2d(c(64))
        self.conv3 = nn.Conv2d(c(64), c(512), 1)
        self.bn3 = nn.BatchNorm2d(c(512))
        self.fc1 = nn.Linear(c(512), c(256))
        self.bn4 = nn.BatchNorm1d(c(256))
        self.fc2 = nn.Linear(c(256), c(128))
        self.bn5 = nn.BatchNorm1d(c(128))
        self.fc3 = nn.Linear(c(128), 9)

    def forward(self, xyz):
        b, _, h, w = xyz.shape
        f = F.relu(self.bn1(self.conv1(xyz)))
        f = F.relu(self.bn2(self.conv2(f)))
        f = F.relu(self.bn3(self.conv3(f)))
        g = f.reshape(b, f.shape[1], h * w).max(2).values
        g = F.relu(self.bn4(self.fc1(g)))
        g = F.relu(self.bn5(self.fc2(g)))
        m = self.fc3(g).reshape(b, 3, 3) + torch.eye(3)
        return torch.bmm(m, xyz.reshape(b, 3, h * w)).reshape(b, 3, h, w)


class RoadSeg(nn.Module):
    def __init__(self, cin, tnet):
        super().__init__()
        self.input_bn = nn.BatchNorm2d(cin)
        self.tnet = TNet() if tnet else None
        self.conv1 = ConvBnRelu(cin, c(64), 3)
        self.fire2 = Fire(c(64), c(12), c(48))
        self.fire3 = Fire(c(96), c(16), c(64))
        self.fire4 = Fire(c(128), c(24), c(96))
        self.fire5 = Fire(c(192), c(32), c(128))
        for k in (6, 7, 8, 9):
            setattr(self, f"fire{k}", Fire(c(256), c(32), c(128)))
        self.fire10 = FireDeconv(c(256), c(64), c(128))
        self.fire11 = FireDeconv(c(256), c(32), c(64))
        self.fire12 = FireDeconv(c(128), c(16), c(32))
        self.head = Head(c(64))

    def forward(self, x):
        x = self.input_bn(x)
        if self.tnet is not None:
            x = torch.cat([self.tnet(x[:, :3]), x[:, 3:]], 1)
        c1 = self.conv1(x)
        f3 = self.fire3(self.fire2(wrap_max_pool(c1, 3, 2)))
        f5 = self.fire5(self.fire4(wrap_max_pool(f3, 3, 2)))
        f = wrap_max_pool(f5, 3, 2)
        for k in (6, 7, 8, 9):
            f = getattr(self, f"fire{k}")(f)
        u = self.fire10(f)[..., : f5.shape[3]] + f5
        u = self.fire11(u)[..., : f3.shape[3]] + f3
        u = self.fire12(u)[..., : c1.shape[3]] + c1
        return self.head(u)


class SqueezeSegV2(nn.Module):
    def __init__(self, cin):
        super().__init__()
        self.input_bn = nn.BatchNorm2d(cin)
        self.conv1 = ConvBnRelu(cin, c(64), 3, stride_w=2)
        self.cam1 = Cam(c(64))
        self.conv1_skip = ConvBnRelu(cin, c(64), 1)
        self.fire2 = Fire(c(64), c(16), c(64))
        self.fire3 = Fire(c(128), c(16), c(64))
        self.cam3 = Cam(c(128))
        self.fire4 = Fire(c(128), c(32), c(128))
        self.fire5 = Fire(c(256), c(32), c(128))
        self.cam5 = Cam(c(256))
        self.fire6 = Fire(c(256), c(48), c(192))
        self.fire7 = Fire(c(384), c(48), c(192))
        self.fire8 = Fire(c(384), c(64), c(256))
        self.fire9 = Fire(c(512), c(64), c(256))
        self.fire10 = FireDeconv(c(512), c(64), c(128))
        self.fire11 = FireDeconv(c(256), c(32), c(64))
        self.fire12 = FireDeconv(c(128), c(16), c(32))
        self.fire13 = FireDeconv(c(64), c(16), c(32))
        self.dropout = nn.Dropout(0.5)
        self.conv14 = WrapConv(c(64), 1, 3)

    def forward(self, x):
        x = self.input_bn(x)
        skip = self.conv1_skip(x)
        c1 = self.cam1(self.conv1(x))
        f3 = self.cam3(self.fire3(self.fire2(wrap_max_pool(c1, 3, 2))))
        f5 = self.cam5(self.fire5(self.fire4(wrap_max_pool(f3, 3, 2))))
        f = wrap_max_pool(f5, 3, 2)
        for m in (self.fire6, self.fire7, self.fire8, self.fire9):
            f = m(f)
        u = self.fire10(f)[..., : f5.shape[3]] + f5
        u = self.fire11(u)[..., : f3.shape[3]] + f3
        u = self.fire12(u)[..., : c1.shape[3]] + c1
        u = self.fire13(u)[..., : skip.shape[3]] + skip
        return self.conv14(self.dropout(u))


def scan_like_input(gen):
    """x, y, z, intensity, range, azimuth, elevation, valid; 10 % of the cells empty (all 0)."""
    x = torch.randn(BATCH, ROWS, COLS, generator=gen) * 15
    y = torch.randn(BATCH, ROWS, COLS, generator=gen) * 10
    z = torch.randn(BATCH, ROWS, COLS, generator=gen) * 0.5 - 1.5
    intensity = torch.rand(BATCH, ROWS, COLS, generator=gen) * 255
    rng = torch.sqrt(x * x + y * y + z * z)
    azimuth = torch.rand(BATCH, ROWS, COLS, generator=gen) * 360
    elevation = torch.linspace(15, -25, ROWS).reshape(1, ROWS, 1).expand(BATCH, ROWS, COLS)
    valid = (torch.rand(BATCH, ROWS, COLS, generator=gen) > 0.1).float()
    img = torch.stack([x, y, z, intensity, rng, azimuth, elevation, torch.ones_like(x)], 1)
    return img * valid.unsqueeze(1)


def randomise(model, x, gen):
    """Random affine norms, then BatchNorm statistics from one pass over x, so every
    activation is of unit scale and every statistic matters."""
    for m in model.modules():
        if isinstance(m, (nn.BatchNorm1d, nn.BatchNorm2d, nn.InstanceNorm2d)):
            m.weight.data = torch.rand(m.weight.shape, generator=gen) + 0.5
            m.bias.data = torch.randn(m.bias.shape, generator=gen) * 0.2
        if isinstance(m, (nn.BatchNorm1d, nn.BatchNorm2d)):
            m.momentum = 1.0
    model.train()
    with torch.no_grad():
        model(x)
    model.eval()
    # A nearly dead channel (variance ~0) would amplify rounding by 1/sqrt(eps): keep the
    # fixture well conditioned, so float32 rounding stays far below the tolerance.
    for m in model.modules():
        if isinstance(m, (nn.BatchNorm1d, nn.BatchNorm2d)):
            m.running_var.clamp_(min=VAR_FLOOR)


def make(name, model, x, out_dir):
    gen = torch.Generator().manual_seed(7)
    randomise(model, x, gen)
    with torch.no_grad():
        logits = model(x)
    state = {
        k: v.detach().contiguous()
        for k, v in model.state_dict().items()
        if not k.endswith("num_batches_tracked")
    }
    meta = {
        "torch": torch.__version__,
        "width_divisor": str(DIV),
        "rows": str(ROWS),
        "cols": str(COLS),
        "made_by": "scripts/make_nn_fixture.py",
    }
    save_file(state, os.path.join(out_dir, f"{name}.safetensors"), metadata=meta)
    save_file(
        {"input": x.contiguous(), "logits": logits.contiguous()},
        os.path.join(out_dir, f"{name}_io.safetensors"),
        metadata=meta,
    )
    n = sum(v.numel() for v in state.values())
    print(f"{name}: {n} numbers, logits {tuple(logits.shape)}, |logit| max {logits.abs().max():.3f}")


def main():
    out_dir = sys.argv[1] if len(sys.argv) > 1 else "tests/fixtures/nn"
    os.makedirs(out_dir, exist_ok=True)
    torch.manual_seed(2026)
    gen = torch.Generator().manual_seed(11)
    img = scan_like_input(gen)
    make("roadseg", RoadSeg(8, tnet=False), img, out_dir)
    make("roadseg_cartesian_tnet", RoadSeg(4, tnet=True), img[:, [0, 1, 2, 7]], out_dir)
    make("squeezesegv2", SqueezeSegV2(8), img, out_dir)


if __name__ == "__main__":
    main()
