"""Can the pose net's ego-motion place a camera (hand-eye, ``(R_P - I) t = R_E t_ref - t_P``)?
Solved in closed form over all samples after stages 1-2 from no prior, in the directions the
turns determine; positions in the reference camera's frame against the truth
(docs/benchmarks.md, "Calibration from no prior").

    .venv/bin/python scripts/hand_eye_probe.py BAG CONFIG STAGE2_CKPT

STAGE2_CKPT as written by scripts/translation_search_probe.py. Rows: stage 2's rotations or the
true ones, the pose net's ego-rotation or the odometry's yaw about the measured up axis, and the
full residual or only its part across each camera's own direction of travel (whose length the
velocity scaling sets).
"""

from __future__ import annotations

import argparse
from dataclasses import replace
from pathlib import Path

import numpy as np
import torch

from sesc_ros.calibrate import ground_truth_for, ingest_bag
from sesc_ros.config import load_config
from sesc_ros.method.geometry import axis_angle_to_matrix, matrix_to_axis_angle
from sesc_ros.method.trainer import Trainer
from sesc_ros.outputs.groundtruth import read_ground_truth


def solve(A: torch.Tensor, b: torch.Tensor, across: torch.Tensor | None) -> torch.Tensor:
    """Least squares of ``A t = b`` (rows (..., 3, 3) / (..., 3)) in the determined directions."""
    if across is not None:
        A, b = across @ A, (across @ b[..., None])[..., 0]
    AtA = (A.transpose(-1, -2) @ A).reshape(-1, 3, 3).sum(0)
    Atb = (A.transpose(-1, -2) @ b[..., None])[..., 0].reshape(-1, 3).sum(0)
    w, V = torch.linalg.eigh(AtA)
    keep = w > 0.05 * w.max()
    return V[:, keep] @ ((V[:, keep].T @ Atb) / w[keep])


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument('bag')
    ap.add_argument('config')
    ap.add_argument('checkpoint')
    args = ap.parse_args()
    bag = Path(args.bag)
    cfg = load_config(args.config, ['ingest.use_prior=false'])
    ing = ingest_bag(bag, cfg, progress=False)
    gt = ground_truth_for(read_ground_truth(bag / 'ground_truth.yaml'), ing.cams).extrinsics()
    names = [c.name for c in ing.cfg.cameras]
    two = replace(ing.cfg, train=replace(ing.cfg.train, skip_stages=['extrinsics', 'end_to_end', 'polish']))
    tr = Trainer(two, names, ing.samples)
    tr.load_checkpoint(args.checkpoint)
    st2, ref = tr.stage2, tr.model.ref_index
    P = st2.motion_cache(tr.model, ing.samples, 0, tr.device).cpu()
    yaw = st2.odometry_yaw
    RP, tP = P[..., :3, :3], P[..., :3, 3]
    eye = torch.eye(3, dtype=P.dtype)
    down = (matrix_to_axis_angle(RP[:, ref]) * yaw[..., None]).sum((0, 1))
    down = down / down.norm()
    E_gt = torch.stack([torch.from_numpy(gt[n]) for n in names]).double()
    for label, R_all in (('stage 2 R', tr.rig.rotations().detach().cpu()), ('true R', E_gt[:, :3, :3])):
        for rotation in ('net', 'odometry'):
            for part in ('full', 'across travel'):
                print(f'--- {label}, {rotation} rotation, {part}')
                for i, n in enumerate(names):
                    if i == ref:
                        continue
                    R_i = RP[:, i] if rotation == 'net' else axis_angle_to_matrix(yaw[..., None] * (R_all[i] @ down))
                    b = (R_all[i] @ tP[:, ref][..., None])[..., 0]
                    u = tP[:, i] / tP[:, i].norm(dim=-1, keepdim=True)
                    across = eye - u[..., :, None] * u[..., None, :] if part != 'full' else None
                    t = solve(R_i - eye, b - tP[:, i] if across is None else b, across)
                    Rg = E_gt[i, :3, :3]
                    p, p_true = -Rg.T @ t, -Rg.T @ E_gt[i, :3, 3]
                    print(f'{n:12s} position {np.round(p.numpy(), 2)}  true {np.round(p_true.numpy(), 2)}')


if __name__ == '__main__':
    main()
