"""View-synthesis losses: temporal (per camera, auto-masked) and spatial / spatio-temporal (FSM).

Both take every camera of a rig in one batch (``groups`` contiguous chunks of the batch, one per
camera, each its own masked mean) so that a step runs a few large warps and SSIMs instead of one
per camera and context; the per-pixel arithmetic is the same as one call per camera. The spatial
term warps and compares only the band of target columns that a neighbour can see (``overlap_columns``).
"""

from __future__ import annotations

import torch
from torch import Tensor

from ..geometry import source_visibility, to_source_grid, warp
from ..kernels import visibility as visibility_kernel
from .photometric import TargetStats, photometric_error, target_stats

INVALID = 1e3  # loss assigned to pixels that fall outside a source view before the minimum
BAND_STEP = 8  # overlap bands' widths rounded up to a multiple of this (fewer distinct shapes)
BAND_MAX_SHARE = 0.75  # a band wider than this share of the image is not worth its gathers


def _warp_masked(src: Tensor, depth: Tensor, K_t: Tensor, K_s: Tensor, T: Tensor,
                 src_mask: Tensor | None, row0: int = 0, src_depth: Tensor | None = None,
                 occlusion_margin: float = 0.0) -> tuple[Tensor, Tensor]:
    """warp(); with ``src_mask`` (B, 1, H, W) pixels that land on masked source pixels are invalid
    too (the mask travels as a fourth channel through the same sampling). With ``src_depth``
    (B, 1, H, W, the source view's own depth) a pixel is invalid where the source sees something
    nearer than the pixel's point by more than ``occlusion_margin`` of its depth: the source
    cannot show an occluded point, and comparing it there pulls the extrinsics."""
    if src_mask is None and src_depth is None:
        return warp(src, depth, K_t, K_s, T, row0)
    c = src.shape[1]
    extra = [m.to(src.dtype) for m in (src_mask, src_depth) if m is not None]
    warped, valid, *z = warp(torch.cat([src, *extra], 1), depth, K_t, K_s, T, row0, src_depth is not None)
    if src_mask is not None:
        valid = valid * (warped[:, c:c + 1] > 0.999).to(valid.dtype)
    if src_depth is not None:
        seen = warped[:, -1:].detach()
        valid = valid * (z[0].detach() <= seen * (1.0 + occlusion_margin)).to(valid.dtype)
    return warped[:, :c], valid


def seen_columns(depth_target: Tensor, K_target: Tensor, K_source: Tensor, T_source_target: Tensor,
                 source_hw: tuple[int, int], row0: int = 0, eps: float = 1e-6) -> Tensor:
    """(B, W) bool: the target columns in which the source view sees a pixel (``source_visibility`` reduced
    over the rows), through the compiled kernel on the CPU (kernels/visibility.c)."""
    if visibility_kernel.applies(depth_target):
        A, b = to_source_grid(K_target, K_source, T_source_target, source_hw)
        return visibility_kernel.seen_columns(depth_target, A, b, row0, eps)
    return source_visibility(depth_target, K_target, K_source, T_source_target, source_hw, row0, eps).any(2)[:, 0]


def overlap_columns(depth: Tensor, K_t: Tensor, K_s: Tensor, transforms: Tensor, source_hw: tuple[int, int],
                    row0: int = 0) -> Tensor | None:
    """(rows, width) target columns per pair row: every column in which the source view sees a pixel,
    plus one either side (SSIM's 3x3 window), one width for all rows; None when that band is most
    of the image. On a surround rig a neighbour sees a fifth of the image or less, and the columns
    it cannot see never enter the loss: warping and comparing only the band is the same loss."""
    with torch.no_grad():
        W = depth.shape[-1]
        seen = seen_columns(depth, K_t, K_s, transforms, source_hw, row0)  # (rows, W)
        hit = seen.any(1)
        first = torch.where(hit, seen.to(torch.uint8).argmax(1), 0)  # argmax: the first maximum
        last = torch.where(hit, W - 1 - seen.flip(1).to(torch.uint8).argmax(1), 0)
        width = min(W, -(-(int((last - first).max()) + 3) // BAND_STEP) * BAND_STEP)
        if width > BAND_MAX_SHARE * W:
            return None
        start = (first - 1).clamp(0, W - width)
        return start[:, None] + torch.arange(width, device=depth.device)


def _pair_errors(sources: Tensor, depth: Tensor, K_t: Tensor, K_s: Tensor, transforms: Tensor,
                 source_masks: Tensor | None, stats: TargetStats, rows_of_pair: Tensor, row0: int,
                 source_depths: Tensor | None = None, occlusion_margin: float = 0.0) -> Tensor:
    """(pair rows, 1, H, W) photometric error of each pair's warped source, INVALID where the source
    does not see the pixel; only the overlap's columns are warped and compared where that pays."""
    cols = overlap_columns(depth, K_t, K_s, transforms, sources.shape[-2:], row0)
    if cols is None:
        warped, valid = _warp_masked(sources, depth, K_t, K_s, transforms, source_masks, row0, source_depths,
                                     occlusion_margin)
        return torch.where(valid > 0, photometric_error(warped, stats, rows_of_pair), INVALID)
    index = cols[:, None, None, :].expand(*depth.shape[:3], cols.shape[1])
    K_band = K_t.clone()
    K_band[:, 0, 2] -= cols[:, 0].to(K_t.dtype)  # column j of the band is image column cols[r, 0] + j
    warped, valid = _warp_masked(sources, depth.gather(-1, index), K_band, K_s, transforms, source_masks, row0,
                                 source_depths, occlusion_margin)
    err = torch.where(valid > 0, photometric_error(warped, stats, rows_of_pair, cols[:, 0]), INVALID)
    return err.new_full(depth.shape, INVALID).scatter(-1, index, err)


def _group_mean_sum(best: Tensor, keep: Tensor, groups: int) -> Tensor:
    """Sum over ``groups`` contiguous chunks of the batch of each chunk's mean of ``best`` over ``keep``."""
    num = (best * keep).reshape(groups, -1).sum(1)
    return (num / keep.reshape(groups, -1).sum(1).clamp_min(1.0)).sum()


def identity_error(target: Tensor, contexts: list[Tensor], stats: TargetStats | None = None) -> Tensor:
    """The identity reprojection's error: each context frame unwarped against the target, rows
    (context, row). It depends on the images alone, so a trainer may compute it once per sample."""
    stats = stats or target_stats(target)
    rows = torch.arange(target.shape[0], device=target.device).repeat(len(contexts))
    return photometric_error(torch.cat(contexts), stats, rows)


def temporal_loss(target: Tensor, contexts: list[Tensor], depth: Tensor, K: Tensor,
                  poses: list[Tensor], mask: Tensor | None = None, groups: int = 1,
                  identity: Tensor | None = None, automask: bool = True) -> Tensor:
    """Per-pixel minimum over contexts with monodepth2 auto-masking (``automask`` False: without it, every
    pixel's reprojection counts, also where the frames hardly differ).

    target (B, 3, H, W); contexts[k] (B, 3, H, W) with ``poses[k] = T_{cam@k <- cam@0}`` (B, 4, 4).
    ``mask`` (B, 1, H, W): usable pixels of this camera (target and, warped, its other frames).
    With ``groups`` > 1 the batch holds that many cameras (contiguous chunks): the result is the
    sum of their masked means. ``depth`` may hold S depth maps per target row, stacked (S B, 1, H, W)
    (one per decoder scale): each is its own group set, and the images' shares are computed once.
    ``identity``: ``identity_error(target, contexts)`` when the caller has it already.
    """
    n, B = len(contexts), target.shape[0]
    S = depth.shape[0] // B

    def rep(x: Tensor) -> Tensor:  # rows (scale, row) from rows (row)
        return x.repeat(S, *([1] * (x.dim() - 1)))

    stats = target_stats(target)
    tiled = torch.arange(B, device=target.device).repeat(n * S)  # the target row of each (context, scale, row)
    K_rows = rep(K).repeat(n, 1, 1)
    mask_rows = None if mask is None else rep(mask).repeat(n, 1, 1, 1)
    warped, valid = _warp_masked(torch.cat([rep(c) for c in contexts]), depth.repeat(n, 1, 1, 1), K_rows, K_rows,
                                 torch.cat([rep(p) for p in poses]), mask_rows)
    err = photometric_error(warped, stats, tiled)
    combined = torch.cat(torch.where(valid > 0, err, INVALID).chunk(n), 1)  # (rows, context, H, W)
    if automask:
        # the identity reprojection does not depend on depth or pose: once per context, shared by the scales
        if identity is None:
            identity = identity_error(target, contexts, stats)
        ident = rep(torch.cat(identity.chunk(n), 1))
        # the tie-breaking noise drawn per camera, in camera order (the same numbers as one call per camera)
        ident = ident + torch.cat([torch.randn_like(x) for x in ident.chunk(groups * S)]) * 1e-5
        combined = torch.cat([ident, combined], 1)
    best, _ = combined.min(1, keepdim=True)
    keep = (best < INVALID).float()
    if mask is not None:
        keep = keep * rep(mask)
    return _group_mean_sum(best, keep, groups * S)


def spatial_loss(target: Tensor, sources: Tensor, depth: Tensor, K_t: Tensor, K_s: Tensor, transforms: Tensor,
                 slots: Tensor, n_slots: int, crop: tuple[float, float] = (0.15, 0.25),
                 mask: Tensor | None = None, source_masks: Tensor | None = None,
                 source_depths: Tensor | None = None, occlusion_margin: float = 0.0) -> Tensor:
    """Minimum over neighbour views (any time) of the photometric error, invalid pixels excluded.

    ``target`` / ``mask``: one entry per target camera, B rows each. Everything else has one entry
    per (target camera, source view) pair, B rows each: ``depth`` / ``K_t`` the target camera's,
    ``sources`` / ``K_s`` / ``source_masks`` the source view's, ``transforms = T_{source <- target}``.
    ``slots`` (pairs,) gives each pair's place in a (target cameras x ``n_slots``) table (its target
    camera is ``slot // n_slots``): pairs of one target camera take the minimum together.
    Rows outside ``crop`` (top, bottom) are ignored. ``source_depths`` (per pair, the source view's
    own depth; very large where unknown): pixels the source view sees occluded are left out
    (``_warp_masked``). Returns the sum of the target cameras' masked means.
    """
    pairs = slots.numel()
    if pairs == 0:
        return target.new_zeros(())
    # Only the rows inside the crop count: warp and compare those, plus one row either side so that
    # SSIM's 3x3 window sees the same neighbours as on the whole image (the margin rows are dropped).
    H = target.shape[-2]
    r0, r1 = int(crop[0] * H), H - int(crop[1] * H)
    b0, b1 = max(r0 - 1, 0), min(r1 + 1, H)
    target, depth = target[..., b0:b1, :], depth[..., b0:b1, :]
    mask = mask[..., b0:b1, :] if mask is not None else None
    B = depth.shape[0] // pairs
    n_targets = target.shape[0] // B
    # the target's SSIM share once per target camera, then one copy per pair
    owner = slots // n_slots
    rows_of_pair = (owner[:, None] * B + torch.arange(B, device=slots.device)).flatten()
    err = _pair_errors(sources, depth, K_t, K_s, transforms, source_masks, target_stats(target), rows_of_pair, b0,
                       source_depths, occlusion_margin)
    table = err.new_full((n_targets * n_slots, B, *err.shape[1:]), INVALID)
    table.index_copy_(0, slots, err.reshape(pairs, B, *err.shape[1:]))  # (slots are distinct) 1.7x table[slots] = ..
    best, _ = table.reshape(n_targets, n_slots, B, *err.shape[1:]).min(1)  # (targets, B, 1, H, W)
    best = best.flatten(0, 1)
    rows = torch.zeros_like(best)
    rows[..., r0 - b0:r1 - b0, :] = 1.0
    keep = (best < INVALID).float() * rows
    if mask is not None:
        keep = keep * mask
    return _group_mean_sum(best, keep, n_targets)
