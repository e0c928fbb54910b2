"""Resident memory of a trainer over a long stage: does it settle, or keep growing?

    .venv/bin/python scripts/memory_over_steps.py BAG CONFIG STAGE [--steps 600] [--every 100] [--set KEY=VALUE]

Prints the resident set (from /proc/self/statm, Linux) and the peak so far every ``--every`` steps.
Since session 27 the package keeps freed tensor memory in the process (sesc_ros/allocator.py); run
it once as it is and once with ``GLIBC_TUNABLES=glibc.malloc.perturb=0`` in front (glibc's default) to
see what that costs (docs/benchmarks.md "Session 27").
"""

from __future__ import annotations

import argparse
import resource
import time

import sesc_ros
from sesc_ros.bench.step import single_stage_trainer
from sesc_ros.calibrate import ingest_bag
from sesc_ros.config import load_config
from sesc_ros.method.curriculum import STAGE_NAMES


def _resident_mb() -> float:
    with open('/proc/self/statm') as f:
        return int(f.read().split()[1]) * resource.getpagesize() / 2**20


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument('bag')
    ap.add_argument('config')
    ap.add_argument('stage', choices=[s for s in STAGE_NAMES if s != 'rotation'])
    ap.add_argument('--steps', type=int, default=600)
    ap.add_argument('--every', type=int, default=100)
    ap.add_argument('--set', action='append', default=[], metavar='KEY=VALUE')
    args = ap.parse_args()
    cfg = load_config(args.config, args.set)
    trainer = single_stage_trainer(ingest_bag(args.bag, cfg, progress=False), args.stage, args.steps + 2)
    print(f'malloc kept: {sesc_ros.MALLOC_TUNED}; after ingest {_resident_mb():.0f} MB resident')
    t0 = time.perf_counter()
    for i in range(1, args.steps + 1):
        trainer.step()
        if i % args.every == 0:
            peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
            print(f'step {i:5d}  {_resident_mb():6.0f} MB resident  peak {peak:6.0f} MB  '
                  f'{(time.perf_counter() - t0) / i:.3f} s/step', flush=True)


if __name__ == '__main__':
    main()
