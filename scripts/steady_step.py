"""Steady-state trainer step time per stage: each stage alone, ``--warm`` steps before ``--steps``
timed ones, so that the per-sample caches hold what a long stage's hold.

    .venv/bin/python scripts/steady_step.py BAG CONFIG STAGE [STAGE ...] [--warm 180] [--steps 20] [--set KEY=VALUE]

Uses only the Trainer's public steps, so it runs against an older checkout too (old vs new, back
to back): ``scripts/run_checkout.py ../old scripts/steady_step.py ...``. The figures behind
docs/benchmarks.md's "Session 16" step table. ``sesc bench step --warm`` fills the caches directly.
"""

from __future__ import annotations

import argparse
import time

from sesc_ros.bench.step import single_stage_trainer
from sesc_ros.calibrate import ingest_bag
from sesc_ros.config import load_config
from sesc_ros.method.curriculum import STAGE_NAMES


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument('bag')
    ap.add_argument('config')
    ap.add_argument('stages', nargs='+', choices=[s for s in STAGE_NAMES if s != 'rotation'])
    ap.add_argument('--warm', type=int, default=180, help='untimed steps first')
    ap.add_argument('--steps', type=int, default=20, help='timed steps')
    ap.add_argument('--set', action='append', default=[], metavar='KEY=VALUE',
                    help='config override, e.g. train.stages.end_to_end.temporal_scales=2 (the loss of 15485a0)')
    args = ap.parse_args()
    cfg = load_config(args.config, args.set)
    ing = ingest_bag(args.bag, cfg, progress=False)
    for stage in args.stages:
        trainer = single_stage_trainer(ing, stage, args.warm + args.steps + 2)  # no end inside the clock
        for _ in range(args.warm):
            trainer.step()
        t0 = time.perf_counter()
        for _ in range(args.steps):
            trainer.step()
        print(f'{stage:<12} {(time.perf_counter() - t0) / args.steps:.3f} s/step after {args.warm} warm-up steps '
              f'({len(ing.samples)} samples)', flush=True)


if __name__ == '__main__':
    main()
