"""Steady-state trainer step time per stage: each stage alone, ``--warm`` steps before ``--steps``
timed ones, so that the per-sample caches hold what a long stage's hold.

    .venv/bin/python scripts/steady_step.py BAG CONFIG STAGE [STAGE ...] [--warm 180] [--steps 20]

Uses only the Trainer's public steps, so it runs against an older checkout too (old vs new, back
to back): ``scripts/run_checkout.py ../old scripts/steady_step.py ...``. The figures behind
docs/benchmarks.md's "Session 16" step table. ``sesc bench step --warm`` fills the caches directly.
"""

from __future__ import annotations

import argparse
import time
from dataclasses import replace

from sesc_ros.calibrate import ingest_bag
from sesc_ros.config import StageConfig, load_config
from sesc_ros.method.curriculum import STAGE_NAMES
from sesc_ros.method.trainer import Trainer


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument('bag')
    ap.add_argument('config')
    ap.add_argument('stages', nargs='+', choices=[s for s in STAGE_NAMES if s != 'rotation'])
    ap.add_argument('--warm', type=int, default=180, help='untimed steps first')
    ap.add_argument('--steps', type=int, default=20, help='timed steps')
    args = ap.parse_args()
    cfg = load_config(args.config)
    ing = ingest_bag(args.bag, cfg, progress=False)
    names = [c.name for c in ing.cfg.cameras]
    for stage in args.stages:
        given = ing.cfg.train.stages.get(stage) or StageConfig(stage)
        stages = {**ing.cfg.train.stages, stage: replace(given, steps=given.steps or 1)}
        train = replace(ing.cfg.train, skip_stages=[s for s in STAGE_NAMES if s != stage], checkpoint_every=0,
                        stage2_guard=False, stages=stages, uncertainty_samples=0)
        trainer = Trainer(replace(ing.cfg, train=train), names, ing.samples, prior=ing.cams.prior_extrinsics())
        total = args.warm + args.steps + 2  # the stage must not end inside the clock
        trainer.stages[0] = replace(trainer.stages[0], settings=replace(trainer.stages[0].settings, steps=total,
                                                                        tol_deg=0, tol_m=0))
        for _ in range(args.warm):
            trainer.step()
        t0 = time.perf_counter()
        for _ in range(args.steps):
            trainer.step()
        print(f'{stage:<12} {(time.perf_counter() - t0) / args.steps:.3f} s/step after {args.warm} warm-up steps '
              f'({len(ing.samples)} samples)', flush=True)


if __name__ == '__main__':
    main()
