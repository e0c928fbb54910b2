"""Error against step and time of stages 3-4 under schedule variants, from one shared start.

    .venv/bin/python scripts/stage_schedule.py BAG CONFIG [--variant NAME:KEY=VALUE,KEY=VALUE ...]
                                              [--json OUT.json] [--cache START.pt] [--after-stage3]
                                              [--after-stage4] [--shared KEY=VALUE ...]

Stages 1 and 2 run once with the config (their state is kept in ``--cache``, default
``<BAG>/after_stage2.pt``, and reused on the next call; the stage-3 state is named after it);
each variant then continues from that state with its ``--set``-style overrides (e.g.
``train.stages.extrinsics.lr_extrinsics=3e-3``) and runs the remaining stages to their end,
recording the mean errors against the bag's ground_truth.yaml every 25 steps. With
``--after-stage3`` stage 3 too runs once with the config (``<BAG>/after_stage3.pt``) and the
variants differ from stage 4 on: for schedules of stage 4 and the polish, without paying stage 3
per variant; ``--shared`` overrides apply to the shared stages (e.g. a shorter stage 3: name the
cache after it). ``--after-stage4`` shares stage 4 as well (``<BAG>/after_stage4_seed<N>.pt``, N the
shared ``train.seed``, which orders stage 4's samples): for variants of the polish alone. The figures
behind docs/benchmarks.md's schedule sections.
"""

from __future__ import annotations

import argparse
import json
import time
from dataclasses import replace
from pathlib import Path

import torch

from sesc_ros.calibrate import choose_prior, ground_truth_for, ingest_bag
from sesc_ros.config import load_config
from sesc_ros.method.curriculum import hires_factor
from sesc_ros.method.trainer import Trainer
from sesc_ros.outputs.evaluation import extrinsic_errors, mean_errors
from sesc_ros.outputs.groundtruth import read_ground_truth

EVERY = 25


def _errors(trainer: Trainer, gt, reference: str) -> tuple[float, float]:
    return mean_errors(extrinsic_errors(trainer.snapshot().extrinsics, gt.extrinsics(), reference))


def _print_axes(what: str, trainer: Trainer, gt, reference: str) -> None:
    """Each camera's rotation error about the reference's x / y / z and centre error (the error table's
    columns): which axis a variant changes, not only the means."""
    print(f'    {what}: rotation about x / y / z deg, centre x / y / z mm', flush=True)
    for e in extrinsic_errors(trainer.snapshot().extrinsics, gt.extrinsics(), reference):
        r, c = e.rotation_error_deg, [1e3 * v for v in e.position_error_m]
        print(f'      {e.name:<12} {r[0]:+.3f} {r[1]:+.3f} {r[2]:+.3f}   {c[0]:+6.1f} {c[1]:+6.1f} {c[2]:+6.1f}',
              flush=True)


def _shared_stage(trainer: Trainer, start: Path, end: Path, stage: str, gt, reference: str) -> None:
    """Run ``stage`` once from the state in ``start`` and keep the state at its end in ``end``."""
    trainer.load_checkpoint(start)
    t0 = time.perf_counter()
    while trainer.stage.name == stage and not trainer.finished:
        trainer.step()
    print(f'{stage}: {trainer.stage_ends[-1]["steps"]} steps, {time.perf_counter() - t0:.0f} s, '
          f'error {_errors(trainer, gt, reference)}', flush=True)
    trainer.save_checkpoint(end)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument('bag')
    ap.add_argument('config')
    ap.add_argument('--variant', action='append', default=[],
                    help='NAME:KEY=VALUE,KEY=VALUE (config overrides for stages 3-4); "base:" = the config')
    ap.add_argument('--cache', default='')
    ap.add_argument('--json', default='')
    ap.add_argument('--after-stage3', action='store_true',
                    help='share stage 3 too (variants that differ in stage 4 and the polish only)')
    ap.add_argument('--after-stage4', action='store_true',
                    help='share stage 4 too (variants of the polish; the cache is named after train.seed)')
    ap.add_argument('--shared', action='append', default=[], metavar='KEY=VALUE',
                    help='config override for the shared stages 1-3 (the variants start from the config)')
    args = ap.parse_args()
    bag = Path(args.bag)
    cfg = load_config(args.config, args.shared)
    specs = [(name, [s for s in sets.split(',') if s])
             for name, _, sets in (spec.partition(':') for spec in args.variant or ['base:'])]
    # ingest keeps the highest second resolution any variant's polish asks for (samples are shared)
    hires = max(specs, key=lambda v: hires_factor(load_config(args.config, v[1]).train))
    ing = ingest_bag(bag, load_config(args.config, hires[1]), progress=False)
    ing.cfg = replace(ing.cfg, train=cfg.train)  # stages 1-3 (shared) with the config's own curriculum
    gt = ground_truth_for(read_ground_truth(bag / 'ground_truth.yaml'), ing.cams)
    names = [c.name for c in ing.cfg.cameras]
    prior = choose_prior(ing, names, True)
    ref = ing.cfg.reference_name
    cache = Path(args.cache) if args.cache else bag / 'after_stage2.pt'
    if not cache.exists():
        trainer = Trainer(ing.cfg, names, ing.samples, prior=prior)
        t0 = time.perf_counter()
        while trainer.stage.name in ('monodepth', 'rotation') and not trainer.finished:
            trainer.step()
        print(f'stages 1-2: {trainer.global_step} steps, {time.perf_counter() - t0:.0f} s, '
              f'error {_errors(trainer, gt, ref)}', flush=True)
        trainer.save_checkpoint(cache)
    if args.after_stage3 or args.after_stage4:
        # named after the stage-2 cache; a name without 'stage2' gets a suffix (a plain replace would
        # name the stage-3 state after the stage-2 file itself, which then counts as stage 3 done)
        cache3 = cache.with_name(cache.name.replace('stage2', 'stage3') if 'stage2' in cache.name
                                 else f'{cache.stem}_stage3{cache.suffix}')
        if not cache3.exists():
            _shared_stage(Trainer(ing.cfg, names, ing.samples, prior=prior), cache, cache3, 'extrinsics', gt, ref)
        cache = cache3
    if args.after_stage4:
        cache4 = cache.with_name(cache.name.replace('stage3', 'stage4').replace('.pt', f'_seed{cfg.train.seed}.pt'))
        if not cache4.exists():
            _shared_stage(Trainer(ing.cfg, names, ing.samples, prior=prior), cache, cache4, 'end_to_end', gt, ref)
        cache = cache4
    results = {}
    for name, overrides in specs:
        vcfg = replace(ing.cfg, train=load_config(args.config, overrides).train)  # cameras as resolved
        trainer = Trainer(vcfg, names, ing.samples, prior=prior)
        trainer.load_checkpoint(cache)
        start, ends0 = trainer.global_step, len(trainer.stage_ends)
        curve = [(0, 0.0, trainer.stage.name, *_errors(trainer, gt, ref))]
        t0 = time.perf_counter()
        while not trainer.finished:
            stage = trainer.stage.name
            trainer.step()
            if trainer.finished or trainer.stage.name != stage:
                _print_axes(f'{name} after {stage}', trainer, gt, ref)
            if (trainer.global_step - start) % EVERY == 0 or trainer.finished:
                curve.append((trainer.global_step - start, round(time.perf_counter() - t0, 1), stage,
                              *_errors(trainer, gt, ref)))
        seconds = time.perf_counter() - t0
        final = extrinsic_errors(trainer.snapshot().extrinsics, gt.extrinsics(), ref)
        results[name] = {'overrides': overrides, 'seconds': seconds, 'steps': trainer.global_step - start,
                         'stage_ends': trainer.stage_ends[ends0:], 'curve': curve,
                         'final': [(e.name, e.translation_m, e.rotation_deg, e.position_error_m) for e in final],
                         'threads': torch.get_num_threads()}
        m, d = curve[-1][3:]
        print(f'{name:<16} {trainer.global_step - start:5d} steps {seconds:6.0f} s  final {m:.4f} m {d:.3f} deg  '
              + ' '.join(f'{e["stage"]}:{e["steps"]}' for e in trainer.stage_ends[-2:]), flush=True)
        marks = [p for p in curve if p[0] % 200 == 0]
        print('    ' + '  '.join(f'{p[0]}:{p[3]:.4f}/{p[4]:.3f}' for p in marks), flush=True)
        if args.json:
            Path(args.json).write_text(json.dumps(results, indent=1))


if __name__ == '__main__':
    main()
