"""Stage 2's rotation error against two candidate error bars, per camera and axis (pitch / yaw /
roll of the reference frame): the information floor (method/rotation_uncertainty.py) and the
spread of Gauss-Newton refits over consecutive drive segments.

    .venv/bin/python scripts/stage2_segments.py [BAG] [CONFIG] [--segments 8]

Runs stage 1 (from the config's networks) and stage 2, keeping stage 2's ego-motion cache; needs
the bag's ground_truth.yaml. The figures behind docs/benchmarks.md's stage-2 section.
"""

from __future__ import annotations

import argparse
import math
from pathlib import Path

import numpy as np
import torch
from scipy.spatial.transform import Rotation

from sesc_ros.calibrate import choose_prior, ingest_bag
from sesc_ros.config import load_config
from sesc_ros.method import rotation_stage
from sesc_ros.method.geometry import axis_angle_to_matrix
from sesc_ros.method.losses.pose_consistency import eliminate_translation
from sesc_ros.method.rotation_uncertainty import (
    AXES,
    normal_equations,
    residual_jacobian,
    residual_weights,
    rotation_std_floor_deg,
)
from sesc_ros.method.trainer import Trainer
from sesc_ros.outputs.groundtruth import read_ground_truth


def _gauss_newton(R: torch.Tensor, P_i: torch.Tensor, P_ref: torch.Tensor, t: torch.Tensor, iters: int = 3):
    for _ in range(iters):
        r0, J = residual_jacobian(R, P_i, P_ref, t)
        H, g = normal_equations(r0, J, residual_weights(r0))
        R = R @ axis_angle_to_matrix(-torch.linalg.solve(H, g))
    return R


def _rotvec_deg(R: np.ndarray) -> np.ndarray:
    return np.degrees(Rotation.from_matrix(R).as_rotvec())


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument('bag', nargs='?', default='bags/ddad6_sample')
    ap.add_argument('config', nargs='?', default='config/ddad6.yaml')
    ap.add_argument('--segments', type=int, default=8)
    args = ap.parse_args()
    kept: dict[str, torch.Tensor] = {}
    original = rotation_stage.RotationStage.guard

    def keep(self, model, enabled):  # stage 2's cache is cleared when it ends: copy it first
        kept.update(P=self.motion.clone(), R=model.rig.rotations().detach().clone(),
                    t=model.rig.translations().detach().clone())
        return original(self, model, enabled)

    rotation_stage.RotationStage.guard = keep
    ing = ingest_bag(args.bag, load_config(args.config, []), False)
    names = [c.name for c in ing.cfg.cameras]
    trainer = Trainer(ing.cfg, names, ing.samples, prior=choose_prior(ing, names, True))
    while trainer.stage_index < 2:
        trainer.step()
    P, R, t = kept['P'], kept['R'], kept['t']
    ref = names.index(ing.cfg.reference_name)
    gt = read_ground_truth(Path(args.bag) / 'ground_truth.yaml').extrinsics()
    t = eliminate_translation(R, P, ref, t)
    floor = rotation_std_floor_deg(R, t, P, ref)
    print(f'{"camera":<14} {"axis":<6} {"error":>8} {"floor":>8} {"segments":>9}   (deg, 1 sigma)')
    for i, name in enumerate(names):
        if i == ref:
            continue
        full = _gauss_newton(R[i], P[:, i], P[:, ref], t[i])
        refits = np.array([_rotvec_deg((full.T @ _gauss_newton(full, P[s, i], P[s, ref], t[i])).numpy())
                           for s in np.array_split(np.arange(P.shape[0]), args.segments)])
        spread = refits.std(0, ddof=1) / math.sqrt(args.segments)
        err = _rotvec_deg(gt[name][:3, :3].T @ R[i].numpy())
        for k, axis in enumerate(AXES):
            print(f'{name:<14} {axis:<6} {err[k]:8.3f} {floor[i][axis]:8.3f} {spread[k]:9.3f}')


if __name__ == '__main__':
    main()
