"""`sesc bench step`: trainer step time per curriculum stage on a bag's samples, and where it goes."""

from __future__ import annotations

import time
from dataclasses import replace
from typing import TYPE_CHECKING

import torch

from ..calibrate import IngestedBag, ingest_bag
from ..config import Config, StageConfig

if TYPE_CHECKING:
    from ..method.trainer import Trainer

# record_function scopes of Trainer.step / SescModel (forward parts, losses, backward, optimiser)
SCOPES = ('collate', 'forward.pose_net', 'forward.depth_net', 'loss.temporal', 'loss.spatial', 'loss.smooth',
          'loss.pose_consistency', 'backward', 'optimizer')


def _profile(trainer, steps: int) -> dict:
    """Per-scope CPU time and the top operators (self time) of ``steps`` steps under torch.profiler."""
    from torch.profiler import ProfilerActivity, profile

    t0 = time.perf_counter()
    with profile(activities=[ProfilerActivity.CPU]) as prof:
        for _ in range(steps):
            trainer.step()
    wall = (time.perf_counter() - t0) / steps
    events = prof.key_averages()
    scopes = {e.key: e.cpu_time_total / 1e3 / steps for e in events if e.key in SCOPES}  # ms per step
    ops = sorted((e for e in events if e.key not in SCOPES and not e.key.startswith('ProfilerStep')),
                 key=lambda e: e.self_cpu_time_total, reverse=True)[:15]
    top = {e.key: round(e.self_cpu_time_total / 1e3 / steps, 2) for e in ops}
    accounted = sum(scopes.values())
    return {'wall_ms_per_step_profiled': round(wall * 1e3, 1),
            'scopes_ms_per_step': {k: round(v, 2) for k, v in scopes.items()},
            'unscoped_ms_per_step': round(wall * 1e3 - accounted, 1),  # Python between scopes, bookkeeping
            'top_ops_self_ms_per_step': top,
            'op_calls_per_step': round(sum(e.count for e in events if e.key not in SCOPES) / steps)}


def single_stage_trainer(ing: IngestedBag, stage: str, steps: int, **settings) -> Trainer:
    """A trainer that runs ``stage`` alone for ``steps`` steps, from the bag's prior, with no
    stage-end work (no checkpoints, stage-2 guard or final uncertainty) and no early stop: the set-up
    of every step-time measurement. ``settings``: the stage's own (``train.stages.STAGE.KEY``)."""
    from ..method.curriculum import STAGE_NAMES
    from ..method.trainer import Trainer

    given = ing.cfg.train.stages.get(stage) or StageConfig(stage)
    # an explicit length: a stage that is off by default (polish) is built, a fine-tune not extended
    stages = {**ing.cfg.train.stages, stage: replace(given, steps=given.steps or 1, **settings)}
    train = replace(ing.cfg.train, skip_stages=[s for s in STAGE_NAMES if s != stage], checkpoint_every=0,
                    stage2_guard=False, stage2_check=False, stages=stages, uncertainty_samples=0)
    trainer = Trainer(replace(ing.cfg, train=train), [c.name for c in ing.cfg.cameras], ing.samples,
                      prior=ing.cams.prior_extrinsics())
    trainer.stages[0] = replace(trainer.stages[0], settings=replace(trainer.stages[0].settings, steps=steps,
                                                                    tol_deg=0.0, tol_m=0.0))
    return trainer


def warm_stage_trainer(bag: str, config: str, overrides: list[str], stage: str, warm: int, steps: int) -> Trainer:
    """``single_stage_trainer`` of a bag for ``warm`` + ``steps`` steps with its per-sample caches filled and
    ``warm`` steps run: the steady state of a long stage, which the scripts under scripts/ measure."""
    from ..config import load_config

    trainer = single_stage_trainer(ingest_bag(bag, load_config(config, overrides), progress=False), stage,
                                   warm + steps + 2)
    trainer.fill_caches()
    for _ in range(warm):
        trainer.step()
    return trainer


def alternated_step_times(trainers: dict[str, Trainer], rounds: int, steps: int) -> dict[str, list[float]]:
    """Seconds per step of each trainer, its caches filled and 5 steps warmed first, the trainers taking
    turns ``steps`` steps at a time for ``rounds`` rounds, so that a shared machine's drift falls on
    all of them alike (the comparisons of scripts/variant_step.py and scripts/lever_arm_step.py)."""
    for trainer in trainers.values():
        trainer.fill_caches()
        for _ in range(5):
            trainer.step()
    times: dict[str, list[float]] = {name: [] for name in trainers}
    for _ in range(rounds):
        for name, trainer in trainers.items():
            t0 = time.perf_counter()
            for _ in range(steps):
                trainer.step()
            times[name].append((time.perf_counter() - t0) / steps)
    return times


def bench_step(bag: str, cfg: Config, steps: int = 25, profile: bool = False, warm: bool = False) -> dict:
    """Trainer step time per stage on a bag's samples (stage 2 is one full-batch step over all);
    ``warm``: with the per-sample caches filled first."""
    from ..method.curriculum import STAGE_NAMES

    ing = ingest_bag(bag, cfg, progress=False)
    names = [c.name for c in ing.cfg.cameras]
    out: dict = {}
    for stage in STAGE_NAMES:
        trainer = single_stage_trainer(ing, stage, steps + (steps if profile else 0) + 4)
        for _ in range(3):  # warm-up (first-step allocations, stage 2's ego-motion cache)
            trainer.step()
        if warm:
            trainer.fill_caches()
        t0 = time.perf_counter()
        for _ in range(steps):
            trainer.step()
        out[stage] = round((time.perf_counter() - t0) / steps, 4)
        print(f'{stage:<12} {out[stage]:.3f} s/step ({len(names)} cameras, ' + ('caches filled, ' if warm else '') +
              f'{ing.cfg.model.width}x{ing.cfg.model.height}, batch {ing.cfg.train.batch_size}, '
              f'{torch.get_num_threads()} thread(s), {trainer.device})', flush=True)
        if profile and stage != 'rotation':
            prof = _profile(trainer, steps)
            out.setdefault('profile', {})[stage] = prof
            print(f'  profiled {prof["wall_ms_per_step_profiled"]} ms/step; scopes (ms/step, CPU time incl. children): '
                  + ', '.join(f'{k} {v}' for k, v in prof['scopes_ms_per_step'].items())
                  + f'; outside scopes {prof["unscoped_ms_per_step"]}; {prof["op_calls_per_step"]} op calls/step')
            print('  top ops by self time (ms/step): '
                  + ', '.join(f'{k} {v}' for k, v in prof['top_ops_self_ms_per_step'].items()), flush=True)
    out['threads'] = torch.get_num_threads()
    return out
