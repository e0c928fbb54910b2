"""How well each camera's turning axis is known from the trained depth's road plane and from the pose
net's rotations on the odometry's signed yaw, against the simulator's truth.

    .venv/bin/python scripts/ground_plane_probe.py BAG CONFIG RESULTS/checkpoint.pt [--every 3]
                                                   [--rows 0.3] [--set KEY=VALUE]

A vehicle on a flat road turns about the road's normal. The axes train.align_turns can give each
camera (docs/benchmarks.md "Session 36") against the truth: per camera, the angle between the true
up axis (base_link z in the camera frame) and (a) the plane fitted to the bottom ``--rows`` of every
sample's depth (the trained depth and, as a check of the fit, the simulator's;
``turn_alignment.road_normals``), (b) the slope of the pose net's rotations on the odometry's signed
yaw (``turn_alignment.net_axes``).
"""

from __future__ import annotations

import argparse

import numpy as np
import torch

from sesc_ros.bench.scale import simulated_truth
from sesc_ros.config import load_config
from sesc_ros.method.turn_alignment import net_axes, road_normals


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
    with torch.no_grad():
        net_depth = model.predict_depth(batch)[0].reshape(B, N, *batch.images.shape[-2:])
        aa = model.raw_rotations(batch).reshape(2 * B, N, 3)
    K = model.intrinsics(batch.K)
    yaw = model.signed_yaw(batch).reshape(2 * B, N)
    masks = model.masks[:, 0] if model.use_masks else None
    planes = {label: road_normals(d, K, masks, args.rows)
              for label, d in (('true depth', truth.true_depth[:, :, 0]), ('net depth', net_depth))}
    slopes = net_axes(aa, yaw)
    print(f'{B} samples, the bottom {args.rows:.0%} of the rows')
    for i, name in enumerate(names):
        up = np.linalg.inv(truth.ground_truth.camera(name).T_base_cam)[:3, :3] @ np.array([0.0, 0.0, 1.0])
        line = [f'{name}:']
        for label, fits in planes.items():
            fit = fits[i]
            line.append(f'{label} plane ' + ('-' if fit is None else
                                              f'{_angle_deg(fit[0].numpy(), up):.2f} deg off (height {fit[1]:.3f} m)'))
        line.append(f"the net's axis on the signed yaw {_angle_deg(slopes[i].numpy(), up):.2f} deg off")
        print('  '.join(line), flush=True)

if __name__ == '__main__':
    main()
