"""A measurement, not part of the pipeline: can the spatial photometric term place a camera whose
translation the start does not know (issue 14)? Two modes after stages 1-2 from no prior:

    .venv/bin/python scripts/translation_search_probe.py BAG CONFIG STAGE2_CKPT landscape
    .venv/bin/python scripts/translation_search_probe.py BAG CONFIG STAGE2_CKPT search

``landscape``: the score along lines through each camera's true position (neighbours at the
truth), with stage 2's rotation and with the true one. ``search``: the coarse-to-fine search
below from stage 2's rig. STAGE2_CKPT is written on the first run (stages 1-2 from no prior).
Result (docs/benchmarks.md, "Calibration from no prior"): the landscape has its minimum at the
truth with the true rotation, and is flat or shifted at stage 2's 1-4 deg; the search placed one
camera of five on the ddad6 bench drive, so the pipeline does not use it.

The idea it tests:

Adam at stage 3's rate moves a translation about a millimetre per step, and the photometric
basin is a few pixels wide: from a zero start a camera 2 m from the reference never gets there
(issue 14). The pose net's ego-motion does not place it either: the lever arm it shows through
the turns, ``(R_P - I) t``, is a few centimetres per frame against the net's errors (measured on
the ddad6 bench drive: 1.1 - 7.9 m off, docs/benchmarks.md). What does place it is the overlap
with a neighbour whose place is known: with the frozen metric depth of stage 1, a camera's
image warps onto its neighbour's only near the right position. The search scores a grid of
positions at a coarse image level, then finer grids at finer levels around the best, one camera
at a time outward from the reference along the neighbour graph.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import torch
from torch import Tensor
from torch.nn import functional as F

from sesc_ros.method.geometry import axis_angle_to_matrix, invert_transform, make_transform, matrix_to_euler, warp
from sesc_ros.method.losses.photometric import photometric_error, target_stats
from sesc_ros.method.model import SescModel, _scale_K
from sesc_ros.sample import Sample, collate

CHUNK_ROWS = 2048  # candidate x sample rows warped at once (bounds memory at any resolution)


@dataclass(frozen=True)
class SearchSettings:
    radius_m: float = 4.0          # half-width of the first grid across and along (reference x / z)
    height_m: float = 1.0          # half-width of the first grid in height (reference y)
    step_m: float = 0.5            # first grid's spacing; each later round halves it
    rotation_deg: float = 4.0      # half-width of the first rotation grid per axis (stage 2's error: 1-4 deg)
    rotation_step_deg: float = 1.0
    rounds: int = 4                # position and rotation grids, each round at half the spacing
    samples: int = 8               # rig samples the score averages over, spread over the drive
    min_gain: float = 0.01         # relative score gain over the start below which the start stays


@dataclass
class Scene:
    """What the score needs of a few samples, computed once: images at t-1, t, t+1, depth at t,
    intrinsics and the frozen ego-motion of every camera."""

    images: Tensor   # (B, N, 3, 3, H, W): frames t-1, t, t+1
    depth: Tensor    # (B, N, 1, H, W)
    K: Tensor        # (B, N, 3, 3)
    poses: Tensor    # (B, N, 3, 4, 4): T_{cam@k <- cam@t} for frames t, t-1, t+1


def spread_samples(source: Sequence[Sample], n: int) -> list[Sample]:
    """``n`` samples evenly spread over the drive (different places, different overlap content)."""
    idx = np.unique(np.linspace(0, len(source) - 1, min(n, len(source))).round().astype(int))
    return [source[int(i)] for i in idx]


@torch.no_grad()
def build_scene(model: SescModel, samples: list[Sample], device: torch.device) -> Scene:
    batch = collate(samples, device)
    was = model.training
    model.eval()
    out = model(batch, with_depth=True, grad_pose=False, grad_depth=False)
    model.train(was)
    B, N = batch.size
    H, W = batch.images.shape[-2:]
    eye = torch.eye(4, device=device).expand(B, N, 4, 4)
    poses = torch.stack([eye, out.poses[:, :, 0].float(), out.poses[:, :, 1].float()], 2)
    return Scene(batch.images, out.depth[0].reshape(B, N, 1, H, W), model.intrinsics(batch.K), poses)


def search_order(neighbors: list[list[int]], ref: int) -> list[tuple[int, list[int]]]:
    """Cameras in breadth-first order from the reference over the (undirected) neighbour graph,
    each with its neighbours placed before it."""
    adj = [set(ns) for ns in neighbors]
    for c, ns in enumerate(neighbors):
        for n in ns:
            adj[n].add(c)
    placed, order, frontier = {ref}, [], [ref]
    while frontier:
        nxt = []
        for c in frontier:
            for n in sorted(adj[c]):
                if n not in placed:
                    placed.add(n)
                    order.append((n, sorted(adj[n] & placed - {n})))
                    nxt.append(n)
        frontier = nxt
    return order


def _pair_errors(scene: Scene, tgt: int, src: int, E_tgt: Tensor, E_src: Tensor, f: int,
                 crop: tuple[float, float]) -> tuple[Tensor, Tensor]:
    """Photometric error (C, B, 1, h, w) of camera ``tgt`` at t synthesised from camera ``src`` at
    t-1, t, t+1 (minimum over the three) for C candidate rigs ``E_tgt`` / ``E_src`` (C, 4, 4), and
    whether any of them landed (C, B, 1, h, w)."""
    C, (B, _, _, _, H, W) = E_tgt.shape[0], scene.images.shape
    h, w = H // f, W // f
    r0, r1 = int(crop[0] * h), h - int(crop[1] * h)
    target = F.avg_pool2d(scene.images[:, tgt, 1], f) if f > 1 else scene.images[:, tgt, 1]
    depth = F.avg_pool2d(scene.depth[:, tgt], f) if f > 1 else scene.depth[:, tgt]
    target, depth = target[..., r0:r1, :], depth[..., r0:r1, :]
    K_t, K_s = _scale_K(scene.K[:, tgt], f), _scale_K(scene.K[:, src], f)
    stats = target_stats(target)
    E_st = (E_src @ invert_transform(E_tgt)).float()  # (C, 4, 4): T_{src@t <- tgt@t}
    best = torch.full((C, B, 1, r1 - r0, w), math.inf, device=target.device)
    landed = torch.zeros_like(best, dtype=torch.bool)
    for k in range(3):  # frames t, t-1, t+1 of the source
        source = scene.images[:, src, (1, 0, 2)[k]]
        source = F.avg_pool2d(source, f) if f > 1 else source
        T = scene.poses[None, :, src, k] @ E_st[:, None]  # (C, B, 4, 4)
        rows_per = max(CHUNK_ROWS // B, 1)
        for a in range(0, C, rows_per):
            c = slice(a, min(a + rows_per, C))
            n = T[c].shape[0]
            rep = torch.arange(B, device=target.device).repeat(n)
            warped, valid = warp(source[rep], depth[rep], K_t[rep], K_s[rep], T[c].flatten(0, 1), r0)
            err = photometric_error(warped, stats.select(rep)).reshape(n, B, 1, r1 - r0, w)
            ok = valid.reshape(n, B, 1, r1 - r0, w) > 0
            best[c] = torch.minimum(best[c], torch.where(ok, err, math.inf))
            landed[c] |= ok
    return best, landed


def _score(scene: Scene, cam: int, placed: list[int], E: Tensor, E_cand: Tensor, f: int,
           crop: tuple[float, float], cap: float | None) -> tuple[Tensor, float]:
    """Mean truncated photometric error of ``cam`` against its placed neighbours, both ways, per
    candidate ``E_cand`` (C, 4, 4) of ``cam``; pixels that land nowhere count as ``cap``, the
    error of a wrong alignment (the median error of the first grid, where most candidates are wrong)."""
    C = E_cand.shape[0]
    parts = []
    for q in placed:
        E_q = E[q].expand(C, 4, 4)
        parts.append(_pair_errors(scene, cam, q, E_cand, E_q, f, crop))
        parts.append(_pair_errors(scene, q, cam, E_q, E_cand, f, crop))
    if cap is None:
        cap = float(torch.cat([e[m] for e, m in parts]).median()) if any(m.any() for _, m in parts) else 1.0
    score = sum(torch.where(m, e.clamp_max(cap), cap).flatten(1).mean(1) for e, m in parts) / len(parts)
    return score, cap


def _grid(center: Tensor, half: tuple[float, float, float], step: float) -> Tensor:
    """Points (G, 3) on a grid of spacing ``step`` within ``half`` of ``center`` per axis."""
    axes = [center[i] + step * torch.arange(-round(h / step), round(h / step) + 1, dtype=center.dtype)
            for i, h in enumerate(half)]
    return torch.stack([torch.stack(p) for p in itertools.product(*axes)])


def _rigs(R: Tensor, p: Tensor) -> Tensor:
    """Extrinsics ``T_{cam <- ref}`` (C, 4, 4) of rotations R (C | 1, 3, 3) at camera centres p (C, 3)
    in the reference frame."""
    R = R.expand(p.shape[0], 3, 3)
    return make_transform(R, -(R @ p[..., None])[..., 0])


def _search_camera(scene: Scene, cam: int, placed: list[int], E: Tensor, settings: SearchSettings,
                   levels: list[int], crop: tuple[float, float]) -> tuple[Tensor, Tensor, dict]:
    """Coordinate descent, coarse to fine: a grid of positions at the current rotation, then a
    grid of small rotations at the found position, each round at a finer image level and half the
    spacing. The rotation rounds matter: the landscape over the position has its minimum at the
    truth with the true rotation, and is shifted or flat at stage 2's 1-4 deg rotation error
    (docs/benchmarks.md)."""
    R = E[cam, :3, :3].double()
    p = -(R.transpose(0, 1) @ E[cam, :3, 3].double())  # camera centre in the reference frame
    start_R, start_p = R, p
    cap = None
    start_score, cap = _score(scene, cam, placed, E, _rigs(R[None], p[None]), levels[0], crop, cap)
    t_half = (settings.radius_m, settings.height_m, settings.radius_m)
    t_step, r_step = settings.step_m, math.radians(settings.rotation_step_deg)
    r_half = math.radians(settings.rotation_deg)
    rounds = []
    for i, f in enumerate(levels):
        cand = _grid(p.cpu(), t_half, t_step).to(p)
        if i == 0 and r_half > 0:
            # first round: position and turn about the reference's vertical axis together (a yaw
            # error shifts the overlap as a sideways offset does, and stage 2 leaves a few degrees)
            yaws = _grid(torch.zeros(3, dtype=p.dtype), (0.0, r_half, 0.0), r_step).to(p)
            Ry = R[None] @ axis_angle_to_matrix(yaws)                       # (Y, 3, 3)
            Rc = Ry.repeat(len(cand), 1, 1)
            pc = cand.repeat_interleave(len(yaws), 0)
            score, cap = _score(scene, cam, placed, E, _rigs(Rc, pc), f, crop, cap)
            j = int(score.argmin())
            R, p = Rc[j], pc[j]
        else:
            score, cap = _score(scene, cam, placed, E, _rigs(R[None], cand), f, crop, cap)
            p = cand[int(score.argmin())]
        if r_half > 0:
            deltas = _grid(torch.zeros(3, dtype=p.dtype), (r_half,) * 3, r_step).to(p)
            Rc = R[None] @ axis_angle_to_matrix(deltas)
            score, cap = _score(scene, cam, placed, E, _rigs(Rc, p[None].expand(len(deltas), 3)), f, crop, cap)
            R = Rc[int(score.argmin())]
        rounds.append({'level': f, 'step_m': round(t_step, 4), 'step_deg': round(math.degrees(r_step), 4),
                       'score': round(float(score.min()), 5)})
        t_half, t_step = (t_step,) * 3, t_step / 2
        r_half, r_step = r_step, r_step / 2
    final, _ = _score(scene, cam, placed, E, _rigs(R[None], p[None]), levels[-1], crop, cap)
    at_start, _ = _score(scene, cam, placed, E, _rigs(start_R[None], start_p[None]), levels[-1], crop, cap)
    info = {'start_position': start_p, 'first_score_at_start': float(start_score), 'score_start': float(at_start),
            'score_found': float(final), 'rounds': rounds}
    return R, p, info


def search_translations(model: SescModel, source: Sequence[Sample], cameras: list[str],
                        settings: SearchSettings, device: torch.device,
                        crop: tuple[float, float] = (0.15, 0.25)) -> dict[str, dict]:
    """Place each camera of ``cameras`` (names, translations unknown) by the search; writes the
    rig's translations (and the rotations the search refined with them) and returns per camera
    what the search found (for the report)."""
    rig, names, ref = model.rig, model.rig.names, model.ref_index
    wanted = {names.index(n) for n in cameras if n in rig.others}
    if not wanted or len(source) == 0:
        return {}
    scene = build_scene(model, spread_samples(source, settings.samples), device)
    H = scene.images.shape[-2]
    levels = [max(min(2**i, H // 16), 1) for i in range(settings.rounds, -1, -1)][: settings.rounds]
    report: dict[str, dict] = {}
    for cam, placed in search_order(model.neighbors, ref):
        if cam not in wanted:
            continue
        with torch.no_grad():
            E = rig.stacked().detach().to(device)
            R, p, info = _search_camera(scene, cam, placed, E, settings, levels, crop)
            gain = (info['score_start'] - info['score_found']) / max(info['score_start'], 1e-9)
            moved = gain >= settings.min_gain
            if moved:
                k = rig.others.index(names[cam])
                rig.euler[k] = matrix_to_euler(R).to(rig.euler)
                rig.translation[k] = -(R @ p).to(rig.translation)
        report[names[cam]] = {
            'placed_from': [names[q] for q in placed],
            'start_position': [round(float(v), 4) for v in info['start_position']],
            'found_position': [round(float(v), 4) for v in p], 'moved': moved, 'gain': round(gain, 4),
            'score_start': round(info['score_start'], 5), 'score_found': round(info['score_found'], 5),
            'rounds': info['rounds']}
    return report


def _errors(rig, gt: dict) -> dict[str, tuple[float, float]]:
    E = rig.as_numpy()
    out = {}
    for n in rig.others:
        R, Rg = E[n][:3, :3], gt[n][:3, :3]
        ang = math.degrees(math.acos(np.clip((np.trace(R @ Rg.T) - 1) / 2, -1, 1)))
        out[n] = (float(np.linalg.norm(E[n][:3, 3] - gt[n][:3, 3])), ang)
    return out


def main() -> None:
    import argparse
    import sys
    import time
    from dataclasses import replace
    from pathlib import Path

    from sesc_ros.calibrate import ground_truth_for, ingest_bag
    from sesc_ros.config import load_config
    from sesc_ros.method.trainer import Trainer
    from sesc_ros.outputs.groundtruth import read_ground_truth

    ap = argparse.ArgumentParser()
    ap.add_argument('bag')
    ap.add_argument('config')
    ap.add_argument('checkpoint')
    ap.add_argument('mode', choices=['landscape', 'search'])
    args = ap.parse_args()
    bag, ck = Path(args.bag), Path(args.checkpoint)
    cfg = load_config(args.config, ['ingest.use_prior=false'])
    ing = ingest_bag(bag, cfg, progress=False)
    gt = ground_truth_for(read_ground_truth(bag / 'ground_truth.yaml'), ing.cams).extrinsics()
    names = [c.name for c in ing.cfg.cameras]
    tr = Trainer(replace(ing.cfg, train=replace(ing.cfg.train, skip_stages=['extrinsics', 'end_to_end', 'polish'])),
                 names, ing.samples)
    if ck.exists():
        tr.load_checkpoint(ck)
    else:
        tr.run()
        tr.save_checkpoint(ck)
    m, crop = tr.model, (cfg.train.crop_top, cfg.train.crop_bottom)
    if args.mode == 'search':
        t0 = time.time()
        rep = search_translations(m, ing.samples, tr.rig.others, SearchSettings(), tr.device, crop)
        for n, (t, a) in _errors(tr.rig, gt).items():
            print(f'{n:12s} after the search {t:.3f} m {a:.2f} deg (gain {rep[n]["gain"]})')
        print(f'search: {time.time() - t0:.0f} s', file=sys.stderr)
        return
    scene = build_scene(m, spread_samples(ing.samples, 8), tr.device)
    E_fit = m.rig.stacked().detach().float()
    E_gt = torch.stack([torch.from_numpy(gt[n]) for n in names]).float()
    offs = torch.arange(-2.0, 2.01, 0.25, dtype=torch.float64)
    zero = torch.zeros_like(offs)
    print('camera       rotation  level  score at truth / at zero translation  argmin offset x / z [m]')
    for cam, placed in search_order(m.neighbors, m.ref_index):
        for label, src in (('stage 2', E_fit), ('true', E_gt)):
            R = src[cam, :3, :3].double()
            p_true = -(E_gt[cam, :3, :3].double().T @ E_gt[cam, :3, 3].double())
            along_x = _rigs(R[None], p_true + torch.stack([offs, zero, zero], 1)).float()
            along_z = _rigs(R[None], p_true + torch.stack([zero, zero, offs], 1)).float()
            at_zero = _rigs(R[None], torch.zeros(1, 3, dtype=torch.float64)).float()
            for f in (6, 2, 1):
                sx, cap = _score(scene, cam, placed, E_gt, along_x, f, crop, None)
                sz, _ = _score(scene, cam, placed, E_gt, along_z, f, crop, cap)
                s0, _ = _score(scene, cam, placed, E_gt, at_zero, f, crop, cap)
                best = f'{float(offs[sx.argmin()]):+.2f} / {float(offs[sz.argmin()]):+.2f}'
                print(f'{names[cam]:12s} {label:8s}  1/{f}    {float(sx[8]):.4f} / {float(s0[0]):.4f}'
                      f'                   {best}', flush=True)


if __name__ == '__main__':
    main()
