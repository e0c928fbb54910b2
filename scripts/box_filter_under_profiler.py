"""The SSIM box filter's wall time in warm trainer steps, timed directly, with and without torch.profiler.

    .venv/bin/python scripts/box_filter_under_profiler.py [BAG] [CONFIG] [--stage extrinsics] [--steps 10]

A profiler table ranks ops by the time it records; on a 2-core machine it recorded the large
elementwise passes of the box filter's adjoint several times longer than they take without it
(docs/benchmarks.md "Session 29"). This wraps ``_box3`` in a ``time.perf_counter`` pair and runs the
same steps plain, profiled, and plain again, printing the step, the box filter's direct time and the
profiler's row for its largest add.
"""

from __future__ import annotations

import argparse
import time
from collections import defaultdict
from contextlib import nullcontext

from torch.profiler import ProfilerActivity, profile

import sesc_ros.method.losses.photometric as photometric
from sesc_ros.bench.step import single_stage_trainer
from sesc_ros.calibrate import ingest_bag
from sesc_ros.config import load_config


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument('bag', nargs='?', default='bags/ddad6_sample')
    ap.add_argument('config', nargs='?', default='config/ddad6.yaml')
    ap.add_argument('--stage', default='extrinsics')
    ap.add_argument('--steps', type=int, default=10)
    args = ap.parse_args()

    box3 = photometric._box3
    spent: dict[tuple[int, ...], float] = defaultdict(float)

    def timed(x):
        t = time.perf_counter()
        y = box3(x)
        spent[tuple(x.shape)] += time.perf_counter() - t
        return y

    photometric._box3 = timed  # the photometric error looks the name up at each call
    cfg = load_config(args.config, [])
    trainer = single_stage_trainer(ingest_bag(args.bag, cfg, progress=False), args.stage, 4 * args.steps + 20)
    trainer.fill_caches()
    n = args.steps
    for _ in range(n):
        trainer.step()
    for mode in ('plain', 'profiled', 'plain'):
        spent.clear()
        prof = profile(activities=[ProfilerActivity.CPU], record_shapes=True) if mode == 'profiled' else None
        t = time.perf_counter()
        with prof or nullcontext():
            for _ in range(n):
                trainer.step()
        wall = (time.perf_counter() - t) / n
        largest = max(spent, key=lambda s: spent[s])
        print(f'{mode:9s} step {wall * 1e3:6.1f} ms; _box3 of {largest}: {spent[largest] / n * 1e3:5.2f} ms a step '
              f'(all box filters {sum(spent.values()) / n * 1e3:5.2f} ms)')
        if prof is not None:
            out_shape = [largest[0], largest[1], largest[2] - 2, largest[3]]  # the first add's output
            rows = [e for e in prof.key_averages(group_by_input_shape=True)
                    if e.key == 'aten::add' and e.input_shapes and list(e.input_shapes[0]) == out_shape]
            print(f'{"":9s} the profiler\'s row for aten::add of {tuple(out_shape)}: '
                  f'{sum(e.self_cpu_time_total for e in rows) / n / 1e3:5.2f} ms a step')


if __name__ == '__main__':
    main()
