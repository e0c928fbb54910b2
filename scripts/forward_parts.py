"""Where a warm trainer step's forward time goes, by direct timing of named functions (no profiler).

    .venv/bin/python scripts/forward_parts.py BAG CONFIG STAGE [--warm 10] [--steps 20] [--set KEY=VALUE]
        [--part MODULE:FUNCTION ...]

Each named function is wrapped with ``time.perf_counter`` while the stage's real steps run (its caches
filled first, as a long stage holds them); the table gives each function's forward milliseconds a step
(nested functions count in both), the whole step's, and what the optimiser step and backward take
(the step minus the loss forward). torch.profiler slows the memory-bound passes 5-8x on a 2-core
machine (docs/benchmarks.md "Session 29"), so its table cannot rank them.
"""

from __future__ import annotations

import argparse
import importlib
import time
from collections import defaultdict
from collections.abc import Callable

from sesc_ros.bench.step import warm_stage_trainer
from sesc_ros.method.curriculum import STAGE_NAMES

PARTS = (
    'sesc_ros.method.model:SescModel.forward',
    'sesc_ros.method.model:SescModel.losses',
    'sesc_ros.method.model:SescModel._spatial',
    'sesc_ros.method.model:SescModel._temporal',
    'sesc_ros.method.losses.view_synthesis:overlap_columns',
    'sesc_ros.method.losses.view_synthesis:_warp_masked',
    'sesc_ros.method.losses.view_synthesis:photometric_error',
    'sesc_ros.method.losses.view_synthesis:target_stats',
)


def _wrap(spec: str, totals: dict[str, float]) -> None:
    module_name, _, path = spec.partition(':')
    owner = importlib.import_module(module_name)
    *outer, name = path.split('.')
    for attr in outer:
        owner = getattr(owner, attr)
    fn: Callable = getattr(owner, name)

    def timed(*args, **kwargs):
        t0 = time.perf_counter()
        try:
            return fn(*args, **kwargs)
        finally:
            totals[spec] += time.perf_counter() - t0

    setattr(owner, name, timed)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument('bag')
    ap.add_argument('config')
    ap.add_argument('stage', choices=[s for s in STAGE_NAMES if s != 'rotation'])
    ap.add_argument('--warm', type=int, default=10)
    ap.add_argument('--steps', type=int, default=20)
    ap.add_argument('--set', action='append', default=[], metavar='KEY=VALUE')
    ap.add_argument('--part', action='append', default=[], metavar='MODULE:FUNCTION')
    args = ap.parse_args()
    trainer = warm_stage_trainer(args.bag, args.config, args.set, args.stage, args.warm, args.steps)
    totals: dict[str, float] = defaultdict(float)
    for spec in (*PARTS, *args.part):
        _wrap(spec, totals)
    t0 = time.perf_counter()
    for _ in range(args.steps):
        trainer.step()
    whole = (time.perf_counter() - t0) / args.steps
    print(f'{args.stage}: {1e3 * whole:.1f} ms a step over {args.steps} steps')
    for spec in (*PARTS, *args.part):
        print(f'  {spec.split(":")[1]:32s} {1e3 * totals[spec] / args.steps:7.1f} ms forward')
    losses = totals['sesc_ros.method.model:SescModel.losses'] / args.steps
    nets = totals['sesc_ros.method.model:SescModel.forward'] / args.steps
    print(f'  {"rest (backward, optimiser, guards)":32s} {1e3 * (whole - losses - nets):7.1f} ms')


if __name__ == '__main__':
    main()
