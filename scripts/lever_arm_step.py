"""A stage's steady step with the velocity scaling at the ingested distances and at lever arms that
follow the estimate (train.levers_from_estimate), alternated in one process.

    .venv/bin/python scripts/lever_arm_step.py [extrinsics | end_to_end] [--bag B] [--config C]

Both trainers run the stage alone from the bag's prior with their caches filled; one has its lever
arms set from the rig (``Trainer.follow_levers`` with the optical-frame orientation), so the only
difference is the per-step lever update and the distances computed from each sample's motion.
"""

from __future__ import annotations

import argparse

from sesc_ros.bench.step import alternated_step_times, single_stage_trainer
from sesc_ros.calibrate import ingest_bag
from sesc_ros.config import load_config
from sesc_ros.method.rig_layout import OPTICAL_IN_BASE


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument('stage', nargs='?', default='extrinsics', choices=['extrinsics', 'end_to_end'])
    ap.add_argument('--bag', default='bags/ddad6_sample')
    ap.add_argument('--config', default='config/ddad6.yaml')
    ap.add_argument('--rounds', type=int, default=3)
    ap.add_argument('--steps', type=int, default=15)
    args = ap.parse_args()
    ing = ingest_bag(args.bag, load_config(args.config), progress=False)
    trainers = {}
    for name in ('ingested', 'levers'):
        trainer = single_stage_trainer(ing, args.stage, 10**6)
        if name == 'levers':
            trainer.follow_levers(OPTICAL_IN_BASE)
        trainers[name] = trainer
    times = alternated_step_times(trainers, args.rounds, args.steps)
    for name, values in times.items():
        print(f'{args.stage} {name:<9} ' + ' / '.join(f'{v:.3f}' for v in values) + ' s/step', flush=True)


if __name__ == '__main__':
    main()
