"""Photometric error ``0.85 (1 - SSIM) / 2 + 0.15 |I - I'|`` (SSIM on 3x3 windows, reflection padding)."""

from __future__ import annotations

from dataclasses import dataclass

import torch
from torch import Tensor
from torch.nn import functional as F

C1, C2 = 0.01**2, 0.03**2


def _box3(x: Tensor) -> Tensor:
    """3x3 mean of a reflection-padded (.., H+2, W+2) tensor -> (.., H, W); separable slices
    (several times faster on CPU than avg_pool2d, forward and backward)."""
    rows = x[..., :-2, :] + x[..., 1:-1, :] + x[..., 2:, :]
    return (rows[..., :-2] + rows[..., 1:-1] + rows[..., 2:]) / 9.0


class _ReflectBox3(torch.autograd.Function):
    """3x3 mean with reflection padding, (.., H, W) -> (.., H, W), with a hand-written backward.

    Autograd's backward of the padded slices zero-fills and copies a full tensor per slice (a
    third of a step's loss time, torch.profiler); the adjoint of a box filter is a box filter of the
    zero-padded gradient, and the adjoint of reflection padding folds the border back in.
    """

    @staticmethod
    def forward(ctx, x: Tensor) -> Tensor:  # type: ignore[override]
        return _box3(F.pad(x, (1, 1, 1, 1), mode='reflect'))

    @staticmethod
    def backward(ctx, g: Tensor) -> Tensor:  # type: ignore[override]
        gp = _box3(F.pad(g, (2, 2, 2, 2)))  # gradient w.r.t. the padded input, (.., H + 2, W + 2)
        gx = gp[..., 1:-1, 1:-1].clone()
        # padded row 0 is input row 1, padded row H + 1 is input row H - 2 (likewise columns, corners)
        gx[..., 1, :] += gp[..., 0, 1:-1]
        gx[..., -2, :] += gp[..., -1, 1:-1]
        gx[..., :, 1] += gp[..., 1:-1, 0]
        gx[..., :, -2] += gp[..., 1:-1, -1]
        gx[..., 1, 1] += gp[..., 0, 0]
        gx[..., 1, -2] += gp[..., 0, -1]
        gx[..., -2, 1] += gp[..., -1, 0]
        gx[..., -2, -2] += gp[..., -1, -1]
        return gx


def _box3_padded(x: Tensor) -> Tensor:
    """3x3 mean with reflection padding at the border (same shape as ``x``)."""
    return _ReflectBox3.apply(x)


@dataclass
class TargetStats:
    """A target image's share of SSIM (its 3x3 mean and mean square), computed once for all the
    views compared with it; per pixel the same numbers as computing it with each view."""

    image: Tensor
    mean: Tensor
    mean_sq: Tensor

    def select(self, index: Tensor) -> TargetStats:
        """The stats of batch rows ``index`` (a target repeated for several source views)."""
        return TargetStats(self.image[index], self.mean[index], self.mean_sq[index])


def target_stats(y: Tensor) -> TargetStats:
    mean, mean_sq = _box3_padded(torch.cat([y, y * y], 1)).split(y.shape[1], 1)
    return TargetStats(y, mean, mean_sq)


def ssim(x: Tensor, y: Tensor | TargetStats) -> Tensor:
    """Per-pixel SSIM dissimilarity ``(1 - SSIM) / 2`` clamped to [0, 1]."""
    t = y if isinstance(y, TargetStats) else target_stats(y)
    C = x.shape[1]
    mu_x, xx, xy = _box3_padded(torch.cat([x, x * x, x * t.image], 1)).split(C, 1)
    mu_y, yy = t.mean, t.mean_sq
    sigma_x, sigma_y, sigma_xy = xx - mu_x**2, yy - mu_y**2, xy - mu_x * mu_y
    n = (2 * mu_x * mu_y + C1) * (2 * sigma_xy + C2)
    d = (mu_x**2 + mu_y**2 + C1) * (sigma_x + sigma_y + C2)
    return ((1 - n / d) / 2).clamp(0, 1)


def photometric_error(pred: Tensor, target: Tensor | TargetStats) -> Tensor:
    """(B, C, H, W) images -> (B, 1, H, W) error; ``target`` may carry its precomputed stats."""
    image = target.image if isinstance(target, TargetStats) else target
    l1 = (pred - image).abs().mean(1, keepdim=True)
    return 0.85 * ssim(pred, target).mean(1, keepdim=True) + 0.15 * l1
