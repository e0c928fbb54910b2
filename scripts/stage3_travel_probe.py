"""Stage 3 from a no-prior stage-2 rig at a chosen translation rate, errors per camera every 100
steps (docs/benchmarks.md, "Calibration from no prior", the stage-3 rate table).

    .venv/bin/python scripts/stage3_travel_probe.py BAG CONFIG STAGE2_CKPT --lr 1e-2 --steps 600 \
        [--cosine] [--set train.pose_trans_weight=0.0]

STAGE2_CKPT is the checkpoint scripts/translation_search_probe.py writes (stages 1-2 from no
prior). ``--cosine`` decays the translation rate to 3 % of ``--lr`` over the steps.
"""

from __future__ import annotations

import argparse
import math
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

from sesc_ros.calibrate import ground_truth_for, ingest_bag
from sesc_ros.config import load_config
from sesc_ros.method.curriculum import build_curriculum
from sesc_ros.method.trainer import Trainer
from sesc_ros.outputs.groundtruth import read_ground_truth


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument('bag')
    ap.add_argument('config')
    ap.add_argument('checkpoint')
    ap.add_argument('--lr', type=float, default=1e-2)
    ap.add_argument('--steps', type=int, default=600)
    ap.add_argument('--cosine', action='store_true')
    ap.add_argument('--set', action='append', default=[])
    args = ap.parse_args()
    bag = Path(args.bag)
    cfg = load_config(args.config, ['ingest.use_prior=false', f'train.stages.extrinsics.steps={args.steps}', *args.set])
    ing = ingest_bag(bag, cfg, progress=False)
    gt = ground_truth_for(read_ground_truth(bag / 'ground_truth.yaml'), ing.cams).extrinsics()
    names = [c.name for c in ing.cfg.cameras]
    two = replace(ing.cfg, train=replace(ing.cfg.train, skip_stages=['extrinsics', 'end_to_end', 'polish']))
    tr = Trainer(two, names, ing.samples)
    tr.load_checkpoint(args.checkpoint)  # a stages 1-2 checkpoint; continue with stage 3 alone
    tr.cfg = replace(ing.cfg, train=replace(ing.cfg.train, skip_stages=['end_to_end', 'polish']))
    tr.stages = build_curriculum(tr.cfg.train)
    tr.stage_index, tr.stage_step, tr.optimizer = 2, 0, None

    def errors() -> tuple[np.ndarray, np.ndarray]:
        E = tr.rig.as_numpy()
        t = [np.linalg.norm(E[n][:3, 3] - gt[n][:3, 3]) for n in tr.rig.others]
        a = [math.degrees(math.acos(np.clip((np.trace(E[n][:3, :3] @ gt[n][:3, :3].T) - 1) / 2, -1, 1)))
             for n in tr.rig.others]
        return np.round(t, 3), np.round(a, 2)

    print('cameras', tr.rig.others)
    print('start', *errors(), flush=True)
    t0 = time.time()
    while not tr.finished:
        if tr.optimizer is None:  # the translations in a group of their own, at --lr
            tr.configure_stage()
            for g in tr.optimizer.param_groups:
                if any(p is tr.rig.translation for p in g['params']):
                    g['params'] = [p for p in g['params'] if p is not tr.rig.translation]
                    tr.optimizer.add_param_group({'params': [tr.rig.translation], 'lr': args.lr})
                    break
        if args.cosine:
            for g in tr.optimizer.param_groups:
                if any(p is tr.rig.translation for p in g['params']):
                    g['lr'] = args.lr * (0.03 + 0.97 * 0.5 * (1 + math.cos(math.pi * tr.stage_step / args.steps)))
        tr.step()
        if tr.stage_step % 100 == 0 or tr.finished:
            t, a = errors()
            print(f'step {tr.global_step} {time.time() - t0:.0f} s: {t} m (mean {t.mean():.3f}), '
                  f'{a} deg (mean {a.mean():.2f})', flush=True)


if __name__ == '__main__':
    main()
