"""Stage 2's rotations against the truth: the raw fit (train.stage2_guard=false) and what the
guard keeps of it, per camera and axis (rotation vector of the error, reference frame, deg).

    .venv/bin/python scripts/stage2_map.py BAG CONFIG [--set KEY=VALUE ...] [--guarded-only]

Runs stage 1 from the config's networks and stage 2, twice (guard off / on), from the bag's
/tf_static start; needs the bag's ground_truth.yaml. Run against an older checkout with
scripts/run_checkout.py to compare guards. The figures behind docs/benchmarks.md's stage-2 MAP section.
"""

from __future__ import annotations

import argparse
from dataclasses import replace
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

from sesc_ros.calibrate import choose_prior, ground_truth_for, ingest_bag
from sesc_ros.config import load_config
from sesc_ros.method.trainer import Trainer
from sesc_ros.outputs.groundtruth import read_ground_truth


def _errors(E: dict, gt: dict, names: list[str]) -> dict[str, np.ndarray]:
    # R_est = R_gt exp([e]) on the reference side, as the uncertainty's axes
    return {n: np.degrees(Rotation.from_matrix(gt[n][:3, :3].T @ E[n][:3, :3]).as_rotvec()) for n in names}


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument('bag')
    ap.add_argument('config')
    ap.add_argument('--set', action='append', default=[])
    ap.add_argument('--guarded-only', action='store_true', help='skip the raw fit (train.stage2_guard=false)')
    args = ap.parse_args()
    bag = Path(args.bag)
    cfg = load_config(args.config, args.set)
    ing = ingest_bag(bag, cfg, progress=False)
    gt = ground_truth_for(read_ground_truth(bag / 'ground_truth.yaml'), ing.cams).extrinsics()
    names = [c.name for c in ing.cfg.cameras]
    others = [n for n in names if n != ing.cfg.reference_name]
    prior = choose_prior(ing, names, True)
    for guard in (True,) if args.guarded_only else (False, True):
        train = replace(ing.cfg.train, stage2_guard=guard, skip_stages=['extrinsics', 'end_to_end', 'polish'])
        run = replace(ing.cfg, train=train)
        trainer = Trainer(run, names, ing.samples, prior=prior)
        start = _errors(trainer.rig.as_numpy(), gt, others)
        trainer.run()
        err = _errors(trainer.rig.as_numpy(), gt, others)
        print(f'guard {"on " if guard else "off"}: ' + '  '.join(
            f'{n} |{np.linalg.norm(start[n]):.3f}| -> |{np.linalg.norm(err[n]):.3f}| deg '
            f'(pitch {err[n][0]:+.3f} yaw {err[n][1]:+.3f} roll {err[n][2]:+.3f})' for n in others), flush=True)
        print(f'  mean |error| after stage 2: {np.mean([np.linalg.norm(err[n]) for n in others]):.4f} deg', flush=True)
        if guard:
            for n, v in trainer.rotation_fit.items():
                print(f'  {n}: {v["reason"]}; floor {v.get("rotation_std_floor_deg")}; '
                      f'undetermined {v.get("undetermined")}; spatial check {v.get("spatial_check")}', flush=True)


if __name__ == '__main__':
    main()
