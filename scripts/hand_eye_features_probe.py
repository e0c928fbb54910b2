"""Can tracked corners (feature_motion.py) place the cameras by hand-eye (hand_eye.py)? Each
camera's direction of travel against the simulator's true motion, then the positions in the
reference frame against the truth, from the true rotations and from rotations turned off the truth
by a few degrees (what stage 2 leaves), all translations started at zero. Each camera's rotation
over a pair is the odometry's yaw about the reference's true vertical, turned into the camera
by the rotations in use (as the pipeline does after stage 2).

    .venv/bin/python scripts/hand_eye_features_probe.py BAG CONFIG [--deg 2] [--every 1]
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np
import torch

from sesc_ros.bench.scale import true_camera_motion
from sesc_ros.calibrate import ground_truth_for, ingest_bag
from sesc_ros.config import load_config
from sesc_ros.method import hand_eye
from sesc_ros.method.feature_motion import FeatureMotions, sample_motions
from sesc_ros.method.hand_eye import pair_rotations, solve_rig
from sesc_ros.method.losses.pose_consistency import turn_axis
from sesc_ros.method.rotation_stage import signed_yaw
from sesc_ros.outputs.groundtruth import read_ground_truth
from sesc_ros.transforms import rotation_matrix, rotation_vector


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument('bag')
    ap.add_argument('config')
    ap.add_argument('--deg', type=float, default=2.0, help='rotation error of the perturbed rows')
    ap.add_argument('--every', type=int, default=1)
    ap.add_argument('--true-motion', action='store_true', help="the simulator's motion instead of the tracks'")
    ap.add_argument('--no-correction', action='store_true', help="hold the rotations (no joint correction)")
    args = ap.parse_args()
    bag = Path(args.bag)
    if args.no_correction:
        hand_eye.PRIOR_SIGMA_DEG = 1e-4
    cfg = load_config(args.config, ['ingest.use_prior=false'])
    ing = ingest_bag(bag, cfg, progress=False)
    truth = read_ground_truth(bag / 'ground_truth.yaml')
    gt = ground_truth_for(truth, ing.cams).extrinsics()
    names = [c.name for c in ing.cfg.cameras]
    ref = names.index(ing.cfg.reference_name)
    samples = ing.samples[::args.every]
    E = np.stack([gt[n] for n in names])
    true_P = true_camera_motion(bag, samples, {n: truth.camera(n).T_base_cam for n in names}, names)
    yaw = np.array([signed_yaw(s, ref) for s in samples])               # (M, 2)
    axis = turn_axis(torch.from_numpy(true_P[:, ref, :, :3, :3]), torch.from_numpy(yaw)).numpy()
    print(f'reference turn axis {np.round(axis / np.linalg.norm(axis), 4)}; gain {np.linalg.norm(axis):.4f}')
    dist = np.stack([s.dist[ref] for s in samples])
    others = [i for i in range(len(names)) if i != ref]
    rng = np.random.default_rng(0)
    for label, turn in (('true R', 0.0), (f'R {args.deg} deg off', args.deg)):
        R_X = E[:, :3, :3].copy()
        for i in others:
            w = rng.normal(size=3)
            R_X[i] = rotation_matrix(w * np.radians(turn) / np.linalg.norm(w)) @ R_X[i]
        t0 = time.perf_counter()
        motions = sample_motions(samples, pair_rotations(R_X, axis / np.linalg.norm(axis), yaw))
        if args.true_motion:
            u = true_P[..., :3, 3] / np.linalg.norm(true_P[..., :3, 3], axis=-1, keepdims=True)
            motions = FeatureMotions(true_P[..., :3, :3], u, np.ones(u.shape[:3], dtype=bool))
        print(f'--- {label}: {len(samples)} samples, feature motion {time.perf_counter() - t0:.1f} s')
        for i, n in enumerate(names):
            ok = motions.valid[:, i]
            u_true = true_P[:, i, :, :3, 3] / np.linalg.norm(true_P[:, i, :, :3, 3], axis=-1, keepdims=True)
            d = np.degrees(np.arccos(np.clip(np.einsum('mkj,mkj->mk', u_true, motions.t[:, i]), -1, 1)))[ok]
            print(f'{n:12s} {ok.sum()} pairs; direction against the truth: median {np.median(d):.2f} '
                  f'p90 {np.percentile(d, 90):.2f} deg')
        fits = solve_rig(R_X, np.zeros((len(names), 3)), motions, dist, ref, others)
        for i in others:
            f = fits.get(i)
            p_true = -E[i, :3, :3].T @ E[i, :3, 3]
            if f is None:
                print(f'{names[i]:12s} not solved')
                continue
            R_new = rotation_matrix(f.rotation_correction) @ R_X[i]
            p = f.centre(R_X[i])
            rot_before = np.degrees(np.linalg.norm(rotation_vector(R_X[i] @ E[i, :3, :3].T)))
            rot_err = np.degrees(np.linalg.norm(rotation_vector(R_new @ E[i, :3, :3].T)))
            print(f'{names[i]:12s} centre {np.round(p, 2)} true {np.round(p_true, 2)} err {np.round(p - p_true, 2)} '
                  f'held {f.held.shape[1]}; std {np.round(f.centre_std_m, 3)}; '
                  f'rotation {rot_before:.2f} -> {rot_err:.2f} deg; rms {f.residual_rms:.4f}')


if __name__ == '__main__':
    main()
