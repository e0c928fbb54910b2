"""How far off the pose net's direction of travel is, per camera, in signed yaw and pitch.

    .venv/bin/python scripts/travel_direction_probe.py BAG CONFIG CHECKPOINT [--every 3]

On straight road every camera's translation is the vehicle's, turned into that camera: its direction
fixes the camera's yaw and pitch against the direction of travel without any depth. This prints,
per camera, the mean and median signed difference (net - truth) of the translation's azimuth about
the camera's y axis and its elevation, over moving samples (all, and straight ones alone), and the
same relative to the reference camera (what a direction-consistency term would hand the extrinsics).
"""

from __future__ import annotations

import argparse

import torch

from sesc_ros.bench.scale import simulated_truth
from sesc_ros.config import load_config
from sesc_ros.method.geometry import matrix_to_axis_angle


def _angles(t: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Azimuth about the camera's y (atan2(x, z)) and elevation (up positive: y points down), deg."""
    x, y, z = t.unbind(-1)
    return torch.rad2deg(torch.atan2(x, z)), torch.rad2deg(torch.atan2(-y, torch.hypot(x, z)))


def _wrap(a: torch.Tensor) -> torch.Tensor:
    return (a + 180.0) % 360.0 - 180.0


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument('bag')
    ap.add_argument('config')
    ap.add_argument('checkpoint')
    ap.add_argument('--every', type=int, default=3)
    ap.add_argument('--straight-deg', type=float, default=0.1, help='a step turning less than this is straight')
    args = ap.parse_args()
    truth = simulated_truth(args.bag, load_config(args.config), args.checkpoint, args.every, what='direction')
    model, batch, names = truth.trainer.model, truth.batch, truth.names
    with torch.no_grad():
        P = model.predict_poses(batch).double()          # (B, N, 2, 4, 4)
    T = truth.true_motion.double()
    az_n, el_n = _angles(P[..., :3, 3])
    az_t, el_t = _angles(T[..., :3, 3])
    d_az, d_el = _wrap(az_n - az_t), el_n - el_t         # (B, N, 2)
    turn = torch.rad2deg(matrix_to_axis_angle(T[..., :3, :3]).norm(dim=-1))
    straight = (turn < args.straight_deg).all(1, keepdim=True).expand_as(d_az)
    ref = names.index(truth.trainer.cfg.reference_name)
    print(f'{batch.size[0]} moving samples, {int(straight[:, 0].sum())} of their steps straight '
          f'(< {args.straight_deg} deg); net - true direction of travel, deg')
    print(f'{"camera":<12} {"azimuth mean / median":>22} {"elevation mean / median":>24} '
          f'{"straight az / el (mean)":>24} {"rel. ref az / el":>18}')
    for i, n in enumerate(names):
        a, e, s = d_az[:, i].flatten(), d_el[:, i].flatten(), straight[:, i].flatten()
        ra, re = (d_az[:, i] - d_az[:, ref]).flatten(), (d_el[:, i] - d_el[:, ref]).flatten()
        print(f'{n:<12} {float(a.mean()):+10.3f} / {float(a.median()):+8.3f} {float(e.mean()):+11.3f} / '
              f'{float(e.median()):+8.3f} {float(a[s].mean()):+11.3f} / {float(e[s].mean()):+8.3f} '
              f'{float(ra[s].mean()):+9.3f} / {float(re[s].mean()):+6.3f}')


if __name__ == '__main__':
    main()
