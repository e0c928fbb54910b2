"""Metric scale against the simulator's truth: where translation errors that grow with the
baseline come from.

Every extrinsic translation inherits the depth net's metric scale (the spatial terms trade baseline
against depth), and the depth inherits it from the ego-motion the temporal term is trained with.
This measures both ends on a simulated bag (ground_truth.yaml, trajectory.csv, depth.npz): the
depth net's median depth / true depth per camera, the pose net's rotation and direction of travel
against the true ego-motion, and the temporal loss with the true depth scaled by s, under the true
and under the predicted ego-motion. With the true ego-motion its minimum sits at s = 1; where the
predicted ego-motion moves it, training pulls the depth (and with it every baseline) there.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np
import torch

from ..calibrate import ingest_bag
from ..config import Config
from ..method.geometry import matrix_to_axis_angle
from ..method.losses.view_synthesis import temporal_loss
from ..method.trainer import Trainer
from ..outputs.groundtruth import GroundTruth, read_ground_truth
from ..sample import Batch, Sample, collate

SCALES = (0.92, 0.94, 0.96, 0.98, 1.0, 1.02, 1.04, 1.06, 1.08)
TRUE_DEPTH_RANGE_M = (0.1, 200.0)  # pixels with a true depth: not the sky's fill, not the car itself


def depth_median_ratios(pred: torch.Tensor, true: torch.Tensor) -> torch.Tensor:
    """(B, N, 1, H, W) predicted and true depth -> (N,) each camera's median of pred / true over
    the pixels whose true depth is known (TRUE_DEPTH_RANGE_M)."""
    lo, hi = TRUE_DEPTH_RANGE_M
    valid = (true > lo) & (true < hi)
    return torch.stack([(pred[:, i][valid[:, i]] / true[:, i][valid[:, i]]).median() for i in range(pred.shape[1])])


def _trajectory(bag: Path) -> np.ndarray:
    """trajectory.csv's rows: stamp, x, y, yaw, speed, yaw rate at the nominal frame times."""
    return np.loadtxt(bag / 'trajectory.csv', delimiter=',', skiprows=1, ndmin=2)


def _base_poses_at(rows: np.ndarray, stamps_ns: np.ndarray) -> np.ndarray:
    """(M, 4, 4) T_world<-base_link at any stamps: from the nearest row, the arc its speed and yaw
    rate drive (the simulator's cameras capture up to milliseconds off the nominal frame times)."""
    stamps_ns = np.asarray(stamps_ns, np.int64)
    f = np.abs(rows[None, :, 0].astype(np.int64) - stamps_ns[:, None]).argmin(1)
    dt = (stamps_ns - rows[f, 0].astype(np.int64)) * 1e-9
    x, y, yaw, v, w = (rows[f, k] for k in range(1, 6))
    yaw_t = yaw + w * dt
    turning = np.abs(w) > 1e-9
    w_safe = np.where(turning, w, 1.0)
    dx = np.where(turning, v / w_safe * (np.sin(yaw_t) - np.sin(yaw)), v * dt * np.cos(yaw))
    dy = np.where(turning, -v / w_safe * (np.cos(yaw_t) - np.cos(yaw)), v * dt * np.sin(yaw))
    T = np.tile(np.eye(4), (len(stamps_ns), 1, 1))
    c, s = np.cos(yaw_t), np.sin(yaw_t)
    T[:, 0, 0], T[:, 0, 1], T[:, 1, 0], T[:, 1, 1] = c, -s, s, c
    T[:, 0, 3], T[:, 1, 3] = x + dx, y + dy
    return T


def true_camera_motion(bag: Path, samples: list[Sample], T_base_cam: dict[str, np.ndarray],
                       names: list[str]) -> np.ndarray:
    """(M, N, 2, 4, 4) every camera's true ``T_{cam@k <- cam@t}``, k = t-1, t+1, between its own
    capture stamps (Sample.stamps; the nominal frame times of a sample without them)."""
    rows = _trajectory(bag)
    frame_stamps = rows[:, 0].astype(np.int64)
    out = np.zeros((len(samples), len(names), 2, 4, 4))
    for b, s in enumerate(samples):
        if s.stamps is not None:
            when = s.stamps
        else:
            k = int(np.clip(np.argmin(np.abs(frame_stamps - s.stamp_ns)), 1, len(rows) - 2))
            when = np.tile(frame_stamps[k - 1:k + 2], (len(names), 1))
        for i, n in enumerate(names):
            T_wc = _base_poses_at(rows, when[i]) @ T_base_cam[n]   # t-1, t, t+1
            for j, k in enumerate((0, 2)):
                out[b, i, j] = np.linalg.inv(T_wc[k]) @ T_wc[1]
    return out


@dataclass
class SimulatedTruth:
    """A simulated bag's moving samples with the trained model and the simulator's truth for them."""

    trainer: Trainer
    names: list[str]
    batch: Batch
    true_motion: torch.Tensor    # (B, N, 2, 4, 4) T_{cam@k <- cam@0}, k = -1, +1
    true_depth: torch.Tensor     # (B, N, 1, H, W), 1000 m where the simulator saw sky
    ground_truth: GroundTruth


def simulated_truth(bag: str, cfg: Config, checkpoint: str | None = None, every: int = 3,
                    what: str = 'scale') -> SimulatedTruth:
    """Ingest ``bag``, load ``checkpoint``'s model (a results checkpoint.pt) and pair every
    ``every``-th moving sample with its true ego-motion and depth (trajectory.csv, depth.npz)."""
    path = Path(bag)
    for need in ('ground_truth.yaml', 'trajectory.csv', 'depth.npz'):
        if not (path / need).exists():
            raise FileNotFoundError(f'{path / need} missing: bench {what} needs a simulated bag '
                                    '(sesc simulate --depth)')
    ing = ingest_bag(bag, cfg, progress=False)
    names = [c.name for c in ing.cfg.cameras]
    trainer = Trainer(ing.cfg, names, ing.samples)
    if checkpoint:
        state = torch.load(checkpoint, map_location=trainer.device, weights_only=True)
        trainer.model.load_state_dict(state['model'])
    trainer.model.eval()
    gt = read_ground_truth(path / 'ground_truth.yaml')
    T_base_cam = {n: gt.camera(n).T_base_cam for n in names}
    depth_file = np.load(path / 'depth.npz')
    H, W = ing.cfg.model.height, ing.cfg.model.width
    samples = [s for s in ing.samples[::every] if abs(s.speed) > 1.0]
    if not samples:
        raise ValueError(f'{bag}: no moving samples')
    batch = collate(samples, trainer.device)
    B, N = batch.size
    true_P = true_camera_motion(path, samples, T_base_cam, names)
    depth = np.zeros((B, N, 1, H, W), np.float32)
    for b, s in enumerate(samples):
        f = int(np.argmin(np.abs(depth_file['stamps_ns'].min(1) - s.stamp_ns)))
        for i, n in enumerate(names):
            d = cv2.resize(depth_file[n][f].astype(np.float32), (W, H), interpolation=cv2.INTER_NEAREST)
            depth[b, i, 0] = np.where(d > 0, d, 1000.0)
    return SimulatedTruth(trainer, names, batch, torch.from_numpy(true_P).float().to(trainer.device),
                          torch.from_numpy(depth).to(trainer.device), gt)


def bench_scale(bag: str, cfg: Config, checkpoint: str | None = None, every: int = 3) -> dict:
    """Figures as a dict (printed as they are measured); ``checkpoint`` a results checkpoint.pt."""
    truth = simulated_truth(bag, cfg, checkpoint, every)
    trainer, names, batch, model = truth.trainer, truth.names, truth.batch, truth.trainer.model
    B, N = batch.size
    H, W = trainer.cfg.model.height, trainer.cfg.model.width
    true_P_t, depth_t = truth.true_motion, truth.true_depth
    result: dict = {'samples': B, 'cameras': {}}
    with torch.no_grad():
        P = model.predict_poses(batch)
        pred = model.predict_depth(batch)[0]
        pred = pred.reshape(B, N, 1, H, W)
        rotvec = matrix_to_axis_angle(P[..., :3, :3].double())
        true_rotvec = matrix_to_axis_angle(true_P_t[..., :3, :3].double())
        angle, true_angle = rotvec.norm(dim=-1), true_rotvec.norm(dim=-1)
        turning = true_angle > math.radians(0.2)  # the axis means little on straight road
        axis = torch.rad2deg(torch.arccos(torch.nn.functional.cosine_similarity(rotvec, true_rotvec, dim=-1)
                                          .clamp(-1, 1)))
        cos = torch.nn.functional.cosine_similarity(P[..., :3, 3], true_P_t[..., :3, 3], dim=-1)
        direction = torch.rad2deg(torch.arccos(cos.clamp(-1, 1)))
        # velocity scaling's per-camera distances against each camera's true step (ingest.lever_arm)
        dist_error = (batch.dist.double() - true_P_t[..., :3, 3].double().norm(dim=-1)).abs() * 1000
        ratios = depth_median_ratios(pred, depth_t)
        for i, n in enumerate(names):
            result['cameras'][n] = {
                'depth_median_ratio': round(float(ratios[i]), 4),
                'rotation_deg_per_frame': round(math.degrees(float(angle[:, i].mean())), 4),
                'true_rotation_deg_per_frame': round(math.degrees(float(true_angle[:, i].mean())), 4),
                'direction_error_deg_median': round(float(direction[:, i].median()), 3),
                'distance_error_mm_mean': round(float(dist_error[:, i].mean()), 2),
                'rotation_axis_error_deg_median': (round(float(axis[:, i][turning[:, i]].median()), 3)
                                                   if turning[:, i].any() else None)}
        for label, motion in (('true ego-motion', true_P_t), ('pose net', P)):
            losses = []
            for s in SCALES:
                total = sum(float(temporal_loss(batch.images[:, c, 1], [batch.images[:, c, 0], batch.images[:, c, 2]],
                                                depth_t[:, c] * s, batch.K[:, c], [motion[:, c, 0], motion[:, c, 1]]))
                            for c in range(N))
                losses.append(total / N)
            result[f'temporal_loss_vs_depth_scale ({label})'] = dict(zip(SCALES, losses, strict=True))
            result[f'best_depth_scale ({label})'] = _parabola_min(SCALES, losses)
    _print(result)
    return result


def _parabola_min(xs: tuple[float, ...], ys: list[float]) -> float:
    """Minimum of a parabola through the lowest sample and its neighbours (sub-grid)."""
    i = int(np.clip(np.argmin(ys), 1, len(xs) - 2))
    a, b, _ = np.polyfit(xs[i - 1:i + 2], ys[i - 1:i + 2], 2)
    return round(float(-b / (2 * a)) if a > 0 else float(xs[int(np.argmin(ys))]), 4)


def _print(result: dict) -> None:
    print(f'{result["samples"]} moving samples')
    print(f'{"camera":<14}{"depth/true":>11}{"rot/frame":>11}{"true rot":>10}{"dir err":>9}{"axis err":>10}'
          f'{"dist err":>10}')
    for n, c in result['cameras'].items():
        axis = c['rotation_axis_error_deg_median']
        print(f'{n:<14}{c["depth_median_ratio"]:>11.4f}{c["rotation_deg_per_frame"]:>10.3f}d'
              f'{c["true_rotation_deg_per_frame"]:>9.3f}d{c["direction_error_deg_median"]:>8.2f}d'
              f'{axis if axis is not None else float("nan"):>9.2f}d{c["distance_error_mm_mean"]:>7.1f}mm')
    for label in ('true ego-motion', 'pose net'):
        curve = result[f'temporal_loss_vs_depth_scale ({label})']
        print(f'temporal loss, true depth x s, {label}: best s = {result[f"best_depth_scale ({label})"]:.3f}  (' +
              ' '.join(f'{s:.2f}:{v:.4f}' for s, v in curve.items()) + ')')
