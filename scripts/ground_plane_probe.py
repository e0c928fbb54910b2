"""How well each camera's down axis is known from the trained depth's ground plane, against the pose
net's mean turning axis and the simulator's truth.

    .venv/bin/python scripts/ground_plane_probe.py BAG CONFIG RESULTS/checkpoint.pt [--every 3]
                                                   [--rows 0.3] [--set KEY=VALUE]

A vehicle on a flat road turns about the road's normal. The pose net's turning axis is tilted a few
degrees on the stereo drive (docs/benchmarks.md, session 35), which moves the spatio-temporal term's
along-track minimum. This prints, per camera, the angle between the true up axis (base_link z in the
camera frame) and (a) the plane fitted to the bottom ``--rows`` of every sample's depth (the trained
depth and, as a check of the fit, the simulator's), (b) the angle-weighted mean of the pose net's axes.
"""

from __future__ import annotations

import argparse

import numpy as np
import torch

from sesc_ros.bench.scale import simulated_truth
from sesc_ros.config import load_config
from sesc_ros.method.geometry import matrix_to_axis_angle


def fit_plane_normal(points: np.ndarray, iters: int = 5, cut: float = 0.05) -> tuple[np.ndarray, float]:
    """Unit normal (pointing to the camera) and height of the plane through ``points`` (M, 3), by
    least squares re-fitted to the points within ``cut`` x the height of the last fit."""
    keep = np.ones(len(points), bool)
    n, h = np.array([0.0, -1.0, 0.0]), 1.0
    for _ in range(iters):
        p = points[keep]
        c = p.mean(0)
        _, _, vt = np.linalg.svd(p - c, full_matrices=False)
        n = vt[2] * (-1.0 if vt[2] @ c > 0 else 1.0)  # towards the camera: n . c < 0 for points below
        h = -float(n @ c)
        keep = np.abs(points @ n + h) < cut * h
    return n, h


def _angle_deg(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.degrees(np.arccos(np.clip(abs(a @ b) / np.linalg.norm(a) / np.linalg.norm(b), -1, 1))))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    ap.add_argument('bag')
    ap.add_argument('config')
    ap.add_argument('checkpoint')
    ap.add_argument('--every', type=int, default=3)
    ap.add_argument('--rows', type=float, default=0.3, help='the bottom fraction of the rows fitted')
    ap.add_argument('--set', action='append', default=[], metavar='KEY=VALUE')
    args = ap.parse_args()
    truth = simulated_truth(args.bag, load_config(args.config, args.set), args.checkpoint, args.every,
                            what='ground plane')
    model, batch, names = truth.trainer.model, truth.batch, truth.names
    B, N = batch.size
    H, W = batch.images.shape[-2:]
    with torch.no_grad():
        net_depth = model.predict_depth(batch)[0].reshape(B, N, H, W).cpu().numpy()
        aa = matrix_to_axis_angle(model.predict_poses(batch)[..., :3, :3]).cpu().numpy()  # (B, N, 2, 3)
    K = model.intrinsics(batch.K).cpu().numpy()  # (B, N, 3, 3)
    true_depth = truth.true_depth[:, :, 0].cpu().numpy()
    r0 = int(round(H * (1 - args.rows)))
    v, u = np.mgrid[r0:H, 0:W]
    print(f'{B} samples, rows {r0}-{H - 1} of {H}')
    for i, name in enumerate(names):
        up = np.linalg.inv(truth.ground_truth.camera(name).T_base_cam)[:3, :3] @ np.array([0.0, 0.0, 1.0])
        rays = np.linalg.inv(K[0, i]) @ np.stack([u.ravel(), v.ravel(), np.ones(u.size)])
        line = [f'{name}:']
        for label, depth in (('true depth', true_depth), ('net depth', net_depth)):
            d = depth[:, i, r0:].reshape(B, -1)
            pts = (rays.T[None] * d[..., None]).reshape(-1, 3)
            pts = pts[(d.ravel() > 0.5) & (d.ravel() < 40.0)]
            n, h = fit_plane_normal(pts)
            line.append(f'{label} plane {_angle_deg(n, up):.2f} deg off (height {h:.3f} m)')
        w = aa[:, i].reshape(-1, 3)
        sign = np.sign(w @ up)[:, None]
        mean_axis = (w * sign).sum(0)
        line.append(f"pose net's mean axis {_angle_deg(mean_axis, up):.2f} deg off")
        print('  '.join(line), flush=True)


if __name__ == '__main__':
    main()
