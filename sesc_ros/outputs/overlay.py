"""A picture of the calibration: each overlapping camera pair, the neighbour's image warped into the
target camera with the current extrinsics and the target's predicted depth, shown as a checkerboard
of target and warped tiles. Where the extrinsics are right, edges run straight across the tile
borders; a misalignment shows as broken edges at a glance (rviz, Foxglove, or the results folder)."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import torch

from ..method.geometry import warp
from ..sample import Sample, collate
from .atomic import atomic_path

TILE = 16        # checkerboard cell, pixels at the training resolution
UPSCALE = 2      # the picture is this much larger than the training resolution (readable labels)


def overlay_pairs(names: list[str], neighbors: dict[str, list[str]]) -> list[tuple[str, str]]:
    """(target, source) camera pairs that overlap, each unordered pair once, in rig order."""
    out, seen = [], set()
    for c in names:
        for n in neighbors.get(c, []):
            if n in names and frozenset((c, n)) not in seen:
                seen.add(frozenset((c, n)))
                out.append((c, n))
    return out


def checkerboard(target: np.ndarray, warped: np.ndarray, valid: np.ndarray, tile: int = TILE) -> np.ndarray:
    """Alternate tiles of ``target`` and ``warped`` (H, W, 3 uint8); warped tiles with nothing to show
    (the point leaves the neighbour's view) are the target darkened."""
    h, w = target.shape[:2]
    yy, xx = np.mgrid[0:h, 0:w]
    cell = ((yy // tile + xx // tile) % 2).astype(bool)
    dark = (target.astype(np.float32) * 0.35).astype(np.uint8)
    shown = np.where(valid[..., None], warped, dark)
    return np.where(cell[..., None], shown, target)


def render_overlay(model, sample: Sample, extrinsics: dict[str, np.ndarray], names: list[str],
                   pairs: list[tuple[str, str]], device: torch.device) -> np.ndarray:
    """The picture (rows of pairs, RGB uint8) for ``sample`` at frame t with ``extrinsics``
    (name -> T_cam_from_ref). ``model`` is a SescModel (its depth network and intrinsics); its
    BatchNorm statistics are read, never updated (eval mode for the call)."""
    was_training = model.depth_net.training
    model.depth_net.eval()
    try:
        with torch.inference_mode():
            return _render(model, sample, extrinsics, names, pairs, device)
    finally:
        model.depth_net.train(was_training)


def _render(model, sample: Sample, extrinsics: dict[str, np.ndarray], names: list[str],
            pairs: list[tuple[str, str]], device: torch.device) -> np.ndarray:
    batch = collate([sample], device)
    imgs = batch.images[0, :, 1]                                   # (N, 3, H, W) frame t
    K = model.intrinsics(batch.K)[0]                                # (N, 3, 3)
    used = sorted({names.index(c) for c, _ in pairs})
    depth = model.depth_net(imgs[used], K[used, 0, 0])[0]         # (len(used), 1, H, W)
    return compose_overlay(imgs, {i: depth[j:j + 1] for j, i in enumerate(used)}, K, extrinsics, names, pairs)


def compose_overlay(imgs: torch.Tensor, depth: dict[int, torch.Tensor], K: torch.Tensor,
                    extrinsics: dict[str, np.ndarray], names: list[str], pairs: list[tuple[str, str]]) -> np.ndarray:
    """The picture from images (N, 3, H, W in [0, 1]), each target's depth (camera index ->
    (1, 1, H, W)) and intrinsics (N, 3, 3): one row per (target, source) pair."""
    index = {n: i for i, n in enumerate(names)}
    rows = []
    for c, n in pairs:
        ic, i_n = index[c], index[n]
        T_nc = torch.from_numpy(extrinsics[n] @ np.linalg.inv(extrinsics[c])).to(imgs)[None]
        warped, valid = warp(imgs[i_n:i_n + 1], depth[ic], K[ic:ic + 1], K[i_n:i_n + 1], T_nc)
        to_u8 = lambda x: (x[0].permute(1, 2, 0).clamp(0, 1).cpu().numpy() * 255).astype(np.uint8)  # noqa: E731
        tile = checkerboard(to_u8(imgs[ic:ic + 1]), to_u8(warped), valid[0, 0].cpu().numpy() > 0)
        tile = cv2.resize(tile, None, fx=UPSCALE, fy=UPSCALE, interpolation=cv2.INTER_NEAREST)
        label = f'{c} <- {n}'
        cv2.putText(tile, label, (5, 16), cv2.FONT_HERSHEY_SIMPLEX, 0.45, (0, 0, 0), 3, cv2.LINE_AA)
        cv2.putText(tile, label, (5, 16), cv2.FONT_HERSHEY_SIMPLEX, 0.45, (255, 255, 255), 1, cv2.LINE_AA)
        rows.append(tile)
    if not rows:
        return np.zeros((UPSCALE * 8, UPSCALE * 8, 3), np.uint8)
    width = max(r.shape[1] for r in rows)
    rows = [np.pad(r, ((0, 2), (0, width - r.shape[1]), (0, 0))) for r in rows]  # a dark line between pairs
    return np.concatenate(rows)[:-2]


def write_png(path, rgb: np.ndarray) -> None:
    """The picture as PNG, written atomically (a crash never leaves a half-written image)."""
    ok, data = cv2.imencode('.png', cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR))
    if not ok:
        raise ValueError('overlay: PNG encoding failed')
    with atomic_path(path) as tmp:
        tmp.write_bytes(data.tobytes())


def write_overlays(out_dir, model, sample: Sample, start: dict[str, np.ndarray], final: dict[str, np.ndarray],
                   cameras: list, device: torch.device) -> list[str]:
    """overlay_before.png (the run's first extrinsics) and overlay_after.png (its result) for one
    sample, both with the final depth network: the two pictures differ in the extrinsics only."""
    names = [c.name for c in cameras]
    pairs = overlay_pairs(names, {c.name: list(c.neighbors) for c in cameras})
    written = []
    for label, extrinsics in (('before', start), ('after', final)):
        path = Path(out_dir) / f'overlay_{label}.png'
        write_png(path, render_overlay(model, sample, extrinsics, names, pairs, device))
        written.append(str(path))
    return written
