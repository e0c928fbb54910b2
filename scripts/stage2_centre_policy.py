"""What stage 2's new rotations should do to the start's translations, measured after stage 2.

    .venv/bin/python scripts/stage2_centre_policy.py CONFIG BAG/after_stage2.pt BAG/ground_truth.yaml [...]

Reads a trainer checkpoint written right after stage 2 with ``train.stage2_keep: translation``
(scripts/stage_schedule.py's ``<BAG>/after_stage2.pt``: t of T_cam<-ref is the start's, the
rotations are stage 2's, ``fit_start`` the start's rotations) and prints the mean translation
error and camera-centre error against the ground truth under each rule of
sesc_ros/method/stage2_centres.py (position, common, translation).
"""

from __future__ import annotations

import argparse

import numpy as np
import torch

from sesc_ros.config import STAGE2_KEEP_RULES, load_config
from sesc_ros.method.geometry import euler_to_matrix
from sesc_ros.method.stage2_centres import translations_after_rotation
from sesc_ros.outputs.groundtruth import read_ground_truth


def _errors(E: dict[str, np.ndarray], gt: dict[str, np.ndarray]) -> tuple[float, float]:
    t = [np.linalg.norm(E[n][:3, 3] - gt[n][:3, 3]) for n in E]
    c = [np.linalg.norm(E[n][:3, :3].T @ E[n][:3, 3] - gt[n][:3, :3].T @ gt[n][:3, 3]) for n in E]
    return float(np.mean(t)), float(np.mean(c))


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument('config')
    ap.add_argument('pairs', nargs='+', help='CHECKPOINT GROUND_TRUTH pairs')
    args = ap.parse_args()
    cfg = load_config(args.config)
    names = [c.name for c in cfg.cameras]
    others = [n for n in names if n != cfg.reference_name]
    for ckpt, gt_path in zip(args.pairs[::2], args.pairs[1::2], strict=True):
        state = torch.load(ckpt, map_location='cpu', weights_only=True)
        R_new = euler_to_matrix(state['model']['rig.euler'].double())
        R_start = euler_to_matrix(state['fit_start'].double())
        t = state['model']['rig.translation'].double()
        rules = {rule: translations_after_rotation(R_start, R_new, t, rule) for rule in STAGE2_KEEP_RULES}
        gt_all = read_ground_truth(gt_path).extrinsics()
        gt = {n: gt_all[n] for n in others}
        print(ckpt)
        for rule, tr in rules.items():
            E = {}
            for i, n in enumerate(others):
                M = np.eye(4)
                M[:3, :3], M[:3, 3] = R_new[i].numpy(), tr[i].numpy()
                E[n] = M
            t_err, c_err = _errors(E, gt)
            print(f'  {rule:<12} translation {t_err:.4f} m   centre {c_err:.4f} m')


if __name__ == '__main__':
    main()
