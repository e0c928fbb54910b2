"""A stage's loss and backward on one batch against the same samples in micro-batches (docs/benchmarks.md,
session 25): the time of each, and how far the accumulated gradient is from the batch's.

    .venv/bin/python scripts/polish_microbatch.py BAG CONFIG STATE [--stage polish] [--steps 10] [--rounds 3]

STATE is a trainer checkpoint before the stage (e.g. ``<BAG>/after_stage4_seed0.pt``); the stage's
caches are filled first, as a long stage holds them. A camera's term is a masked mean over all of a
batch's pixels, so micro-batches weigh the samples by their own pixel counts: not the same loss.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np
import torch

from sesc_ros.calibrate import choose_prior, ingest_bag
from sesc_ros.config import load_config
from sesc_ros.method.trainer import Trainer
from sesc_ros.sample import Sample, collate


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument('bag')
    ap.add_argument('config')
    ap.add_argument('state')
    ap.add_argument('--stage', default='polish')
    ap.add_argument('--steps', type=int, default=10)
    ap.add_argument('--rounds', type=int, default=3)
    args = ap.parse_args()
    ing = ingest_bag(args.bag, load_config(args.config, []), progress=False)
    names = [c.name for c in ing.cfg.cameras]
    tr = Trainer(ing.cfg, names, ing.samples, prior=choose_prior(ing, names, True))
    tr.load_checkpoint(Path(args.state))
    while tr.stage.name != args.stage:
        tr._advance()
    tr.configure_stage()
    tr.fill_caches()
    stage = tr.stage
    assert tr.optimizer is not None
    params = [p for g in tr.optimizer.param_groups for p in g['params']]
    size = stage.settings.batch_size or tr.cfg.train.batch_size

    def gradients(samples: list[Sample], micro: int) -> tuple[float, list[torch.Tensor | None]]:
        for p in params:
            p.grad = None
        t0 = time.perf_counter()
        for a in range(0, len(samples), micro):
            part = samples[a:a + micro]
            batch = collate(part, tr.device)
            out = tr.model(batch, with_depth=False, grad_pose=False, grad_depth=False, with_poses=False)
            tr._from_caches(stage, part, batch, out)
            terms = tr.model.losses(batch, out, stage.losses, stage.settings.temporal_scales,
                                    stage.settings.spatial_frames, 1)
            loss = sum(v for k, v in terms.items() if k in stage.losses) * (len(part) / len(samples))
            loss.backward()
        return time.perf_counter() - t0, [None if p.grad is None else p.grad.clone() for p in params]

    rng = np.random.default_rng(0)
    micros = sorted({size, 1, max(size // 2, 1)}, reverse=True)
    times: dict[int, list[float]] = {m: [] for m in micros}
    for _ in range(args.rounds):
        for m in micros:
            for _ in range(args.steps):
                samples = [tr.source[int(i)] for i in rng.integers(len(tr.source), size=size)]
                times[m].append(gradients(samples, m)[0])
    samples = [tr.source[int(i)] for i in rng.integers(len(tr.source), size=size)]
    whole = gradients(samples, size)[1]
    for m in micros:
        parts = gradients(samples, m)[1]
        diff = max(float((a - b).abs().max() / b.abs().max()) for a, b in zip(parts, whole, strict=True)
                   if a is not None and b is not None)
        rounds = [round(float(np.mean(times[m][i:i + args.steps])), 3) for i in range(0, len(times[m]), args.steps)]
        print(f'{args.stage}, {size} samples as batches of {m}: {np.mean(times[m]):.3f} s (loss + backward; '
              f'rounds {rounds}), gradient {diff:.2e} of its largest entry from the whole batch\'s', flush=True)


if __name__ == '__main__':
    main()
