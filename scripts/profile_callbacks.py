"""Where the live node's image-callback tail comes from: `sesc bench load` with the callback split
into decode and enqueue, and Python's garbage-collector pauses recorded (gc.callbacks).

    .venv/bin/python scripts/profile_callbacks.py --rate 30 --seconds 20

Prints p50 / p99 / max of each part and of the GC pauses, and how many slow callbacks (> 5 ms)
overlapped a GC pause. The numbers behind docs/benchmarks.md's callback-latency section.
"""

from __future__ import annotations

import argparse
import gc
import json
import time

import numpy as np


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument('--config', default='config/ddad6.yaml')
    ap.add_argument('--rate', type=float, default=30.0)
    ap.add_argument('--seconds', type=float, default=20.0)
    ap.add_argument('--set', action='append', default=['train.stages.monodepth.steps=100000'])
    args = ap.parse_args()

    from sesc_ros.bench.load import bench_load
    from sesc_ros.ros import node as node_module

    calls: list[tuple[float, float, float, float, float]] = []  # (start, decode, enqueue, total, thread CPU) s
    pauses: list[tuple[float, float, int]] = []  # (start, seconds, generation)
    started: dict[str, float] = {}

    def on_gc(phase: str, info: dict) -> None:
        if phase == 'start':
            started['t'] = time.perf_counter()
        elif 't' in started:
            pauses.append((started['t'], time.perf_counter() - started.pop('t'), info['generation']))

    gc.callbacks.append(on_gc)
    original = node_module.CalibratorNode._on_image

    def timed(self, name, msg, compressed):
        t0, c0 = time.perf_counter(), time.thread_time()
        prep = self.preparers.get(name)
        if self.pipeline is None or prep is None:
            return original(self, name, msg, compressed)
        rgb = prep.from_message(msg, compressed)
        t1 = time.perf_counter()
        self.pipeline.add_image(name, node_module.stamp_ns(msg), rgb)
        t2 = time.perf_counter()
        self.last_image[name] = t0
        self.callback_seconds.append(t2 - t0)
        calls.append((t0, t1 - t0, t2 - t1, t2 - t0, time.thread_time() - c0))

    node_module.CalibratorNode._on_image = timed
    result = bench_load(args.config, args.set, {'rate_hz': args.rate, 'seconds': args.seconds})
    c = np.asarray(calls)
    pct = lambda a: {'p50_ms': round(float(np.percentile(a, 50)) * 1e3, 2),  # noqa: E731
                     'p99_ms': round(float(np.percentile(a, 99)) * 1e3, 2), 'max_ms': round(float(a.max()) * 1e3, 2)}
    slow = c[c[:, 3] > 5e-3]
    p = np.asarray([q for q in pauses if q[0] >= c[0, 0]]) if pauses else np.zeros((0, 3))  # under load only
    p = p.reshape(-1, 3)
    overlapped = sum(any(s < t0 + tot and s + d > t0 for s, d, _ in p) for t0, _, _, tot, _ in slow)
    print(json.dumps({
        'callbacks': len(c), 'decode': pct(c[:, 1]), 'enqueue': pct(c[:, 2]), 'total': pct(c[:, 3]),
        'slow_callbacks_over_5ms': len(slow), 'slow_overlapping_gc': int(overlapped),
        # wall time far above the thread's own CPU time: the callback waited (GIL, or the OS ran others)
        'slow_cpu_ms_median': round(float(np.median(slow[:, 4])) * 1e3, 2) if len(slow) else None,
        'slow_wall_ms_median': round(float(np.median(slow[:, 3])) * 1e3, 2) if len(slow) else None,
        'gc_pauses': {f'gen{g}': {'count': int((p[:, 2] == g).sum()),
                                  **(pct(p[p[:, 2] == g, 1]) if (p[:, 2] == g).any() else {})} for g in (0, 1, 2)},
        'bench_load': {k: result[k] for k in ('images_lost', 'odometry_lost', 'callback_ms_p50', 'callback_ms_p99',
                                              'trainer_steps_per_s')},
    }, indent=2))


if __name__ == '__main__':
    main()
