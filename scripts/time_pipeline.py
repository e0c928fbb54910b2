"""The ingest pipeline alone, as the live node drives it: 60 s of 6 cameras at 30 Hz (blank 160x96
images, already decoded) with 100 Hz odometry turning gently, into the sample buffer. Prints the
per-call time of ``add_image`` (p50 / p99 / max), which carries the sample assembly.

    .venv/bin/python scripts/time_pipeline.py [--profile]

The isolated figure behind docs/benchmarks.md's callback-latency section.
"""

from __future__ import annotations

import argparse
import cProfile
import pstats
import time

import numpy as np

from sesc_ros.config import IngestConfig
from sesc_ros.ingest.pipeline import IngestPipeline
from sesc_ros.ingest.sample_buffer import SampleBuffer


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument('--profile', action='store_true', help='print cProfile\'s top entries as well')
    args = ap.parse_args()
    names = ['front', 'front_left', 'front_right', 'back_left', 'back_right', 'back']
    buf = SampleBuffer(int(512e6))
    levers = {n: np.array([1.0 * i, 0.5, 1.5]) for i, n in enumerate(names)}
    pipe = IngestPipeline(names, 'front', IngestConfig(), buf.append, levers=levers)
    K = np.array([[100.0, 0, 80], [0, 100.0, 48], [0, 0, 1.0]])
    for n in names:
        pipe.set_intrinsics(n, K)
    img = np.zeros((96, 160, 3), np.uint8)
    times, odo = [], 0
    prof = cProfile.Profile()
    if args.profile:
        prof.enable()
    for k in range(60 * 30):
        t_ns = int(k * 1e9 / 30)
        while odo * 1e7 <= t_ns + 2e7:
            pipe.add_velocity(int(odo * 1e7), 10.0, 0.1 * np.sin(odo * 0.005), (0.0, 0.0))
            odo += 1
        for n in names:
            t0 = time.perf_counter()
            pipe.add_image(n, t_ns, img)
            times.append(time.perf_counter() - t0)
    prof.disable()
    ms = np.asarray(times) * 1e3
    p50, p99, top = np.percentile(ms, [50, 99, 100])
    print(f'add_image ms: p50 {p50:.3f}  p99 {p99:.3f}  max {top:.3f} ({pipe.stats.samples} samples, '
          f'{buf.evicted} evicted)')
    if args.profile:
        pstats.Stats(prof).sort_stats('cumulative').print_stats(12)


if __name__ == '__main__':
    main()
