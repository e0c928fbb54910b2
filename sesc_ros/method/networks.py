"""Depth and pose networks (monodepth2-style), sized by ModelConfig, trainable from scratch."""

from __future__ import annotations

import math

import torch
from torch import Tensor, nn
from torch.nn import functional as F

from ..config import ModelConfig

_MEAN = torch.tensor([0.45, 0.45, 0.45]).view(1, 3, 1, 1)
_STD = torch.tensor([0.225, 0.225, 0.225]).view(1, 3, 1, 1)


class BasicBlock(nn.Module):
    def __init__(self, cin: int, cout: int, stride: int) -> None:
        super().__init__()
        self.conv1 = nn.Conv2d(cin, cout, 3, stride, 1, bias=False)
        self.bn1 = nn.BatchNorm2d(cout)
        self.conv2 = nn.Conv2d(cout, cout, 3, 1, 1, bias=False)
        self.bn2 = nn.BatchNorm2d(cout)
        self.down = None
        if stride != 1 or cin != cout:
            self.down = nn.Sequential(nn.Conv2d(cin, cout, 1, stride, bias=False), nn.BatchNorm2d(cout))

    def forward(self, x: Tensor) -> Tensor:
        out = F.relu(self.bn1(self.conv1(x)))
        out = self.bn2(self.conv2(out))
        return F.relu(out + (x if self.down is None else self.down(x)))


class ResNetEncoder(nn.Module):
    """ResNet with configurable widths: a stride-2 stem (+ max-pool) and 4 stages (ResNet18 =
    channels 64,64,128,256,512 and blocks 2,2,2,2). Features at strides 2, 4, 8, 16, 32."""

    def __init__(self, channels: list[int], blocks: list[int], in_channels: int = 3) -> None:
        super().__init__()
        self.channels = list(channels)
        self.stem = nn.Sequential(nn.Conv2d(in_channels, channels[0], 7, 2, 3, bias=False),
                                  nn.BatchNorm2d(channels[0]), nn.ReLU(inplace=True))
        self.pool = nn.MaxPool2d(3, 2, 1)
        stages, cin = [], channels[0]
        for i, (cout, n) in enumerate(zip(channels[1:], blocks, strict=True)):
            layers = [BasicBlock(cin, cout, 1 if i == 0 else 2)]
            layers += [BasicBlock(cout, cout, 1) for _ in range(n - 1)]
            stages.append(nn.Sequential(*layers))
            cin = cout
        self.stages = nn.ModuleList(stages)
        for m in self.modules():
            if isinstance(m, nn.Conv2d):
                nn.init.kaiming_normal_(m.weight, mode='fan_out', nonlinearity='relu')

    def forward(self, x: Tensor) -> list[Tensor]:
        feats = [self.stem(x)]
        x = self.pool(feats[0])
        for stage in self.stages:
            x = stage(x)
            feats.append(x)
        return feats


class ConvELU(nn.Module):
    def __init__(self, cin: int, cout: int) -> None:
        super().__init__()
        self.conv = nn.Conv2d(cin, cout, 3)

    def forward(self, x: Tensor) -> Tensor:
        return F.elu(self.conv(F.pad(x, (1, 1, 1, 1), mode='reflect')))


class DepthNet(nn.Module):
    """Encoder + U-Net decoder -> metric depth at ``scales`` resolutions (full resolution first).

    Depth = 1 / (sigmoid-mapped inverse depth) scaled by ``fx / focal_ref``; the output bias
    starts every pixel near ``init_depth`` so that early warps land inside the images.
    """

    def __init__(self, cfg: ModelConfig) -> None:
        super().__init__()
        self.cfg = cfg
        self.encoder = ResNetEncoder(cfg.encoder_channels, cfg.encoder_blocks)
        enc, dec = cfg.encoder_channels, cfg.decoder_channels
        self.up_a, self.up_b, self.heads = nn.ModuleList(), nn.ModuleList(), nn.ModuleDict()
        for i in range(4, -1, -1):
            cin = enc[-1] if i == 4 else dec[i + 1]
            self.up_a.append(ConvELU(cin, dec[i]))
            skip = enc[i - 1] if i > 0 else 0
            self.up_b.append(ConvELU(dec[i] + skip, dec[i]))
        self.min_disp, self.max_disp = 1.0 / cfg.max_depth, 1.0 / cfg.min_depth
        p = (1.0 / cfg.init_depth - self.min_disp) / (self.max_disp - self.min_disp)
        for s in range(cfg.scales):
            head = nn.Conv2d(dec[s], 1, 3)
            nn.init.normal_(head.weight, std=1e-3)
            nn.init.constant_(head.bias, math.log(p / (1 - p)))
            self.heads[str(s)] = head

    def forward(self, image: Tensor, fx: Tensor) -> list[Tensor]:
        """``image`` (B, 3, H, W) in [0, 1], ``fx`` (B,) -> list of (B, 1, H/2^s, W/2^s) depth."""
        feats = self.encoder((image - _MEAN.to(image)) / _STD.to(image))
        x = feats[-1]
        out: dict[int, Tensor] = {}
        for j, i in enumerate(range(4, -1, -1)):
            x = self.up_a[j](x)
            x = F.interpolate(x, scale_factor=2.0, mode='nearest')
            if i > 0:
                skip = feats[i - 1]
                x = x[..., :skip.shape[-2], :skip.shape[-1]]
                x = torch.cat([x, skip], 1)
            x = self.up_b[j](x)
            if str(i) in self.heads:
                sig = torch.sigmoid(self.heads[str(i)](F.pad(x, (1, 1, 1, 1), mode='reflect')))
                disp = self.min_disp + (self.max_disp - self.min_disp) * sig
                out[i] = (1.0 / disp) * (fx / self.cfg.focal_ref).view(-1, 1, 1, 1)
        return [out[s] for s in range(self.cfg.scales)]


class PoseNet(nn.Module):
    """Two frames stacked (earlier first) -> ``T_{later <- earlier}`` as axis-angle + translation.

    Two pixel-coordinate channels are appended to the input (CoordConv): after global pooling a
    CNN cannot otherwise tell expanding flow (camera moving forward) from contracting flow
    (moving backward), which matters on rigs whose cameras face every direction.
    """

    def __init__(self, cfg: ModelConfig) -> None:
        super().__init__()
        self.encoder = ResNetEncoder(cfg.encoder_channels, cfg.encoder_blocks, in_channels=8)
        c = cfg.encoder_channels[-1]
        self.decoder = nn.Sequential(nn.Conv2d(c, c, 1), nn.ReLU(), nn.Conv2d(c, c, 3, 1, 1), nn.ReLU(),
                                     nn.Conv2d(c, c, 3, 1, 1), nn.ReLU(), nn.Conv2d(c, 6, 1))

    def forward(self, earlier: Tensor, later: Tensor) -> tuple[Tensor, Tensor]:
        B, _, H, W = earlier.shape
        ys = torch.linspace(-1.0, 1.0, H, device=earlier.device, dtype=earlier.dtype)
        xs = torch.linspace(-1.0, 1.0, W, device=earlier.device, dtype=earlier.dtype)
        coords = torch.stack(torch.meshgrid(ys, xs, indexing='ij')[::-1]).expand(B, 2, H, W)
        x = torch.cat([(torch.cat([earlier, later], 1) - 0.45) / 0.225, coords], 1)
        out = 0.01 * self.decoder(self.encoder(x)[-1]).mean((2, 3))
        return out[:, :3], out[:, 3:]


def use_channels_last(device: torch.device, *nets: nn.Module) -> None:
    """On CPU, store the networks' convolution weights channels-last (NHWC): every convolution's output
    follows them, and oneDNN runs NHWC convolutions and max-pools faster than NCHW ones
    (docs/benchmarks.md "Session 28"). The arithmetic is the same up to float rounding."""
    if device.type == 'cpu':
        for net in nets:
            net.to(memory_format=torch.channels_last)


def select_device(spec: str = 'auto') -> torch.device:
    if spec == 'auto':
        return torch.device('cuda' if torch.cuda.is_available() else 'cpu')
    return torch.device(spec)
