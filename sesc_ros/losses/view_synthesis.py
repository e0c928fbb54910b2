"""View-synthesis losses: temporal (per camera, auto-masked) and spatial / spatio-temporal (FSM)."""

from __future__ import annotations

import torch
from torch import Tensor

from ..geometry import warp
from .photometric import photometric_error

INVALID = 1e3  # loss assigned to pixels that fall outside a source view before the minimum


def temporal_loss(target: Tensor, contexts: list[Tensor], depth: Tensor, K: Tensor,
                  poses: list[Tensor], mask: Tensor | None = None) -> Tensor:
    """Per-pixel minimum over contexts with monodepth2 auto-masking.

    target (B, 3, H, W); contexts[k] (B, 3, H, W) with ``poses[k] = T_{cam@k <- cam@0}`` (B, 4, 4).
    """
    reproj, identity = [], []
    for ctx, T in zip(contexts, poses, strict=True):
        warped, valid = warp(ctx, depth, K, K, T)
        err = photometric_error(warped, target)
        reproj.append(torch.where(valid > 0, err, torch.full_like(err, INVALID)))
        identity.append(photometric_error(ctx, target))
    ident = torch.cat(identity, 1)
    ident = ident + torch.randn_like(ident) * 1e-5
    combined = torch.cat([ident, torch.cat(reproj, 1)], 1)
    best, _ = combined.min(1, keepdim=True)
    keep = (best < INVALID).float()
    if mask is not None:
        keep = keep * mask
    return (best * keep).sum() / keep.sum().clamp_min(1.0)


def spatial_loss(target: Tensor, sources: list[Tensor], depth: Tensor, K_t: Tensor, K_s: list[Tensor],
                 transforms: list[Tensor], crop: tuple[float, float] = (0.15, 0.25),
                 mask: Tensor | None = None) -> Tensor:
    """Minimum over neighbour views (any time) of the photometric error, invalid pixels excluded.

    ``transforms[j] = T_{source_j <- target}`` (B, 4, 4); rows outside ``crop`` (top, bottom) are ignored.
    """
    if not sources:
        return target.new_zeros(())
    errs = []
    for src, Ks, T in zip(sources, K_s, transforms, strict=True):
        warped, valid = warp(src, depth, K_t, Ks, T)
        err = photometric_error(warped, target)
        errs.append(torch.where(valid > 0, err, torch.full_like(err, INVALID)))
    best, _ = torch.cat(errs, 1).min(1, keepdim=True)
    H = target.shape[-2]
    rows = torch.zeros_like(best)
    rows[..., int(crop[0] * H):H - int(crop[1] * H), :] = 1.0
    keep = (best < INVALID).float() * rows
    if mask is not None:
        keep = keep * mask
    return (best * keep).sum() / keep.sum().clamp_min(1.0)
