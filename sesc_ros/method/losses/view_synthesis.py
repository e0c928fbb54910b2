"""View-synthesis losses: temporal (per camera, auto-masked) and spatial / spatio-temporal (FSM)."""

from __future__ import annotations

import torch
from torch import Tensor

from ..geometry import warp
from .photometric import photometric_error

INVALID = 1e3  # loss assigned to pixels that fall outside a source view before the minimum


def _warp_masked(src: Tensor, depth: Tensor, K_t: Tensor, K_s: Tensor, T: Tensor,
                 src_mask: Tensor | None) -> tuple[Tensor, Tensor]:
    """warp(); with ``src_mask`` (B, 1, H, W) pixels that land on masked source pixels are invalid
    too (the mask travels as a fourth channel through the same sampling)."""
    if src_mask is None:
        return warp(src, depth, K_t, K_s, T)
    warped, valid = warp(torch.cat([src, src_mask], 1), depth, K_t, K_s, T)
    return warped[:, :-1], valid * (warped[:, -1:] > 0.999).to(valid.dtype)


def temporal_loss(target: Tensor, contexts: list[Tensor], depth: Tensor, K: Tensor,
                  poses: list[Tensor], mask: Tensor | None = None) -> Tensor:
    """Per-pixel minimum over contexts with monodepth2 auto-masking.

    target (B, 3, H, W); contexts[k] (B, 3, H, W) with ``poses[k] = T_{cam@k <- cam@0}`` (B, 4, 4).
    ``mask`` (B, 1, H, W): usable pixels of this camera (target and, warped, its other frames).
    """
    reproj, identity = [], []
    for ctx, T in zip(contexts, poses, strict=True):
        warped, valid = _warp_masked(ctx, depth, K, K, T, mask)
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
                 mask: Tensor | None = None, source_masks: list[Tensor | None] | None = None) -> Tensor:
    """Minimum over neighbour views (any time) of the photometric error, invalid pixels excluded.

    ``transforms[j] = T_{source_j <- target}`` (B, 4, 4); rows outside ``crop`` (top, bottom) are ignored;
    ``mask`` / ``source_masks[j]`` (B, 1, H, W) mark the usable pixels of the target / the sources.
    """
    if not sources:
        return target.new_zeros(())
    errs = []
    for j, (src, Ks, T) in enumerate(zip(sources, K_s, transforms, strict=True)):
        warped, valid = _warp_masked(src, depth, K_t, Ks, T, source_masks[j] if source_masks else None)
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
