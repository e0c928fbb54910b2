"""Photometric error ``0.85 (1 - SSIM) / 2 + 0.15 |I - I'|`` (SSIM on 3x3 windows, reflection padding)."""

from __future__ import annotations

import torch
from torch import Tensor
from torch.nn import functional as F

C1, C2 = 0.01**2, 0.03**2


def _box3(x: Tensor) -> Tensor:
    """3x3 mean of a reflection-padded (.., H+2, W+2) tensor -> (.., H, W); separable slices
    (several times faster on CPU than avg_pool2d, forward and backward)."""
    rows = x[..., :-2, :] + x[..., 1:-1, :] + x[..., 2:, :]
    return (rows[..., :-2] + rows[..., 1:-1] + rows[..., 2:]) / 9.0


def ssim(x: Tensor, y: Tensor) -> Tensor:
    """Per-pixel SSIM dissimilarity ``(1 - SSIM) / 2`` clamped to [0, 1]."""
    C = x.shape[1]
    stacked = torch.cat([x, y, x * x, y * y, x * y], 1)
    mu_x, mu_y, xx, yy, xy = _box3(F.pad(stacked, (1, 1, 1, 1), mode='reflect')).split(C, 1)
    sigma_x, sigma_y, sigma_xy = xx - mu_x**2, yy - mu_y**2, xy - mu_x * mu_y
    n = (2 * mu_x * mu_y + C1) * (2 * sigma_xy + C2)
    d = (mu_x**2 + mu_y**2 + C1) * (sigma_x + sigma_y + C2)
    return ((1 - n / d) / 2).clamp(0, 1)


def photometric_error(pred: Tensor, target: Tensor) -> Tensor:
    """(B, C, H, W) images -> (B, 1, H, W) error."""
    l1 = (pred - target).abs().mean(1, keepdim=True)
    return 0.85 * ssim(pred, target).mean(1, keepdim=True) + 0.15 * l1
