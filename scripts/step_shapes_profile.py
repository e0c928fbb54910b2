"""The largest operators of a warm trainer step, grouped by input shape (torch.profiler).

    .venv/bin/python scripts/step_shapes_profile.py BAG CONFIG STAGE [--warm 10] [--steps 10] [--rows 45]
        [--set KEY=VALUE]

The stage's per-sample caches are filled first (as a long stage holds them). Grouping by shape tells
one call on a large tensor from many small ones: session 27 found a 14 MB zero-fill at 10 ms a call
this way, the cost of fresh pages (docs/benchmarks.md "Session 27"). The profiler slows the large elementwise
passes themselves 5-8x on a 2-core machine (session 29, scripts/box_filter_under_profiler.py): rank
those rows by direct timing, not by their share of this table.
"""

from __future__ import annotations

import argparse

from torch.profiler import ProfilerActivity, profile

from sesc_ros.bench.step import warm_stage_trainer
from sesc_ros.method.curriculum import STAGE_NAMES


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument('bag')
    ap.add_argument('config')
    ap.add_argument('stage', choices=[s for s in STAGE_NAMES if s != 'rotation'])
    ap.add_argument('--warm', type=int, default=10, help='untimed steps first')
    ap.add_argument('--steps', type=int, default=10, help='profiled steps')
    ap.add_argument('--rows', type=int, default=45)
    ap.add_argument('--set', action='append', default=[], metavar='KEY=VALUE')
    args = ap.parse_args()
    trainer = warm_stage_trainer(args.bag, args.config, args.set, args.stage, args.warm, args.steps)
    with profile(activities=[ProfilerActivity.CPU], record_shapes=True) as prof:
        for _ in range(args.steps):
            trainer.step()
    print(prof.key_averages(group_by_input_shape=True).table(
        sort_by='self_cpu_time_total', row_limit=args.rows, max_name_column_width=40, max_shapes_column_width=90))


if __name__ == '__main__':
    main()
