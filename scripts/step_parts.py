"""A warm trainer step split into its parts by direct timing (no profiler): each network's forward +
backward alone, the loss terms' forward + backward on fixed network outputs, and the whole step.

    .venv/bin/python scripts/step_parts.py BAG CONFIG STAGE [--warm 10] [--rounds 8] [--set KEY=VALUE]

torch.profiler slows the large elementwise passes 5-8x on a 2-core machine (session 29), so its table
cannot say how a step divides; this script times each part with ``time.perf_counter``, the parts
taking turns with the whole step, round after round, and prints the median of each. The parts do not
add up to the step exactly: the step also runs the optimiser, the guards and the bookkeeping.
"""

from __future__ import annotations

import argparse
import statistics
import time
from collections.abc import Callable

import torch

from sesc_ros.bench.step import single_stage_trainer
from sesc_ros.calibrate import ingest_bag
from sesc_ros.config import load_config
from sesc_ros.method.curriculum import STAGE_NAMES
from sesc_ros.method.model import Forward
from sesc_ros.sample import collate


def _timed(fn: Callable[[], None], n: int) -> float:
    t0 = time.perf_counter()
    for _ in range(n):
        fn()
    return (time.perf_counter() - t0) / n


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument('bag')
    ap.add_argument('config')
    ap.add_argument('stage', choices=[s for s in STAGE_NAMES if s not in ('rotation', 'monodepth')])
    ap.add_argument('--warm', type=int, default=10, help='untimed steps first')
    ap.add_argument('--rounds', type=int, default=8)
    ap.add_argument('--per-round', type=int, default=3, help='calls of each part per round')
    ap.add_argument('--set', action='append', default=[], metavar='KEY=VALUE')
    args = ap.parse_args()
    cfg = load_config(args.config, args.set)
    steps = args.warm + args.rounds * args.per_round + 2
    trainer = single_stage_trainer(ingest_bag(args.bag, cfg, progress=False), args.stage, steps)
    trainer.fill_caches()
    for _ in range(args.warm):
        trainer.step()
    stage, model = trainer.stage, trainer.model
    samples = [trainer.source[i] for i in range(cfg.train.batch_size)]
    batch = collate(samples, trainer.device)
    with torch.no_grad():
        out = model(batch, with_depth=True, with_poses=True)
    trainer._from_caches(stage, samples, batch, out)

    def pose() -> None:
        model.predict_poses(batch).sum().backward()

    def depth() -> None:
        d = model.predict_depth(batch)
        sum(x.mean() for x in d).backward()

    def losses() -> None:
        fixed = Forward([d.detach().requires_grad_(stage.train_depth) for d in out.depth],
                        out.poses.detach().requires_grad_(True), out.identity)
        terms = model.losses(batch, fixed, stage.losses, stage.settings.temporal_scales,
                             stage.settings.spatial_frames, max(stage.settings.resolution, 1))
        sum(v for k, v in terms.items() if k in stage.losses).backward()

    parts: dict[str, Callable[[], None]] = {'whole step': trainer.step, 'pose net fwd+bwd': pose,
                                            'loss terms fwd+bwd': losses}
    if stage.train_depth:
        parts['depth net fwd+bwd'] = depth
    times: dict[str, list[float]] = {k: [] for k in parts}
    for _ in range(args.rounds):
        for name, fn in parts.items():
            times[name].append(_timed(fn, args.per_round))
            model.zero_grad(set_to_none=True)
    print(f'{args.stage}, {torch.get_num_threads()} threads, median of {args.rounds} rounds:')
    for name, t in times.items():
        print(f'  {name:20s} {1e3 * statistics.median(t):7.1f} ms  (range {1e3 * min(t):.1f}-{1e3 * max(t):.1f})')


if __name__ == '__main__':
    main()
