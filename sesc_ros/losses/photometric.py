"""Photometric error ``0.85 (1 - SSIM) / 2 + 0.15 |I - I'|`` (SSIM on 3x3 windows, reflection padding)."""

from __future__ import annotations

from torch import Tensor
from torch.nn import functional as F

C1, C2 = 0.01**2, 0.03**2


def ssim(x: Tensor, y: Tensor) -> Tensor:
    """Per-pixel SSIM dissimilarity ``(1 - SSIM) / 2`` clamped to [0, 1]."""
    x, y = F.pad(x, (1, 1, 1, 1), mode='reflect'), F.pad(y, (1, 1, 1, 1), mode='reflect')
    mu_x, mu_y = F.avg_pool2d(x, 3, 1), F.avg_pool2d(y, 3, 1)
    sigma_x = F.avg_pool2d(x * x, 3, 1) - mu_x**2
    sigma_y = F.avg_pool2d(y * y, 3, 1) - mu_y**2
    sigma_xy = F.avg_pool2d(x * y, 3, 1) - mu_x * mu_y
    n = (2 * mu_x * mu_y + C1) * (2 * sigma_xy + C2)
    d = (mu_x**2 + mu_y**2 + C1) * (sigma_x + sigma_y + C2)
    return ((1 - n / d) / 2).clamp(0, 1)


def photometric_error(pred: Tensor, target: Tensor) -> Tensor:
    """(B, C, H, W) images -> (B, 1, H, W) error."""
    l1 = (pred - target).abs().mean(1, keepdim=True)
    return 0.85 * ssim(pred, target).mean(1, keepdim=True) + 0.15 * l1
