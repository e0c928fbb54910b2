"""`sesc bench step`: trainer step time per curriculum stage on a bag's samples."""

from __future__ import annotations

import time
from dataclasses import replace

import torch

from ..calibrate import ingest_bag
from ..config import Config


def bench_step(bag: str, cfg: Config, steps: int = 25) -> dict:
    """Trainer step time per stage on a bag's samples (stage 2 is one full-batch step over all)."""
    from ..method.curriculum import STAGE_NAMES
    from ..method.trainer import Trainer

    ing = ingest_bag(bag, cfg, progress=False)
    names = [c.name for c in ing.cfg.cameras]
    out = {}
    for stage in STAGE_NAMES:
        run_cfg = replace(ing.cfg, train=replace(ing.cfg.train, skip_stages=[s for s in STAGE_NAMES if s != stage],
                                                 checkpoint_every=0, stage2_guard=False))
        trainer = Trainer(run_cfg, names, ing.samples, prior=ing.cams.prior_extrinsics())
        trainer.stages[0] = replace(trainer.stages[0], settings=replace(trainer.stages[0].settings, steps=steps + 3))
        for _ in range(3):  # warm-up (first-step allocations, stage 2's ego-motion cache)
            trainer.step()
        t0 = time.perf_counter()
        for _ in range(steps):
            trainer.step()
        out[stage] = round((time.perf_counter() - t0) / steps, 4)
        print(f'{stage:<12} {out[stage]:.3f} s/step ({len(names)} cameras, '
              f'{ing.cfg.model.width}x{ing.cfg.model.height}, batch {ing.cfg.train.batch_size}, '
              f'{torch.get_num_threads()} thread(s), {trainer.device})')
    return out
