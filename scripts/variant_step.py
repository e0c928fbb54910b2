"""One stage's steady step time under several config variants, alternated in one process.

    .venv/bin/python scripts/variant_step.py BAG CONFIG STAGE --variant NAME:KEY=VALUE[,KEY=VALUE...]
                                             --variant ... [--rounds 3] [--steps 15]

Each variant is a trainer of its own with the stage's per-sample caches filled (as a long stage's
are); the variants take turns, ``--steps`` timed steps each, for ``--rounds`` rounds, so that the
shared machine's drift falls on all of them alike. Keys are the stage's own settings
(``train.stages.STAGE.KEY``), e.g. ``--variant both:temporal_scales=2 --variant finest:temporal_scales=1``:
the figures behind docs/benchmarks.md's "Session 18" step table.
"""

from __future__ import annotations

import argparse
import time
from dataclasses import fields, replace

from sesc_ros.calibrate import ingest_bag
from sesc_ros.config import StageConfig, load_config
from sesc_ros.method.curriculum import STAGE_NAMES
from sesc_ros.method.trainer import Trainer


def _settings(spec: str) -> tuple[str, dict]:
    name, _, body = spec.partition(':')
    types = {f.name: f.type for f in fields(StageConfig)}
    changes = {}
    for item in filter(None, body.split(',')):
        key, _, value = item.partition('=')
        if key not in types:
            raise SystemExit(f'--variant {spec}: {key!r} is not a stage setting ({", ".join(types)})')
        changes[key] = int(value) if types[key] in ('int', int) else float(value) if types[key] in ('float', float) \
            else value
    return name, changes


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument('bag')
    ap.add_argument('config')
    ap.add_argument('stage', choices=[s for s in STAGE_NAMES if s != 'rotation'])
    ap.add_argument('--variant', action='append', required=True, metavar='NAME:KEY=VALUE,...')
    ap.add_argument('--rounds', type=int, default=3)
    ap.add_argument('--steps', type=int, default=15)
    args = ap.parse_args()
    ing = ingest_bag(args.bag, load_config(args.config), progress=False)
    names = [c.name for c in ing.cfg.cameras]
    trainers = {}
    for spec in args.variant:
        name, changes = _settings(spec)
        given = ing.cfg.train.stages.get(args.stage) or StageConfig(args.stage)
        stages = {**ing.cfg.train.stages, args.stage: replace(given, steps=given.steps or 1, **changes)}
        train = replace(ing.cfg.train, skip_stages=[s for s in STAGE_NAMES if s != args.stage], checkpoint_every=0,
                        stage2_guard=False, stages=stages, uncertainty_samples=0)
        trainer = Trainer(replace(ing.cfg, train=train), names, ing.samples, prior=ing.cams.prior_extrinsics())
        # the stage never ends while it is timed
        trainer.stages[0] = replace(trainer.stages[0], settings=replace(trainer.stages[0].settings, steps=10**6,
                                                                       tol_deg=0.0, tol_m=0.0))
        trainer.fill_caches()
        for _ in range(5):
            trainer.step()
        trainers[name] = trainer
    times: dict[str, list[float]] = {name: [] for name in trainers}
    for _ in range(args.rounds):
        for name, trainer in trainers.items():
            t0 = time.perf_counter()
            for _ in range(args.steps):
                trainer.step()
            times[name].append((time.perf_counter() - t0) / args.steps)
    for name, values in times.items():
        print(f'{args.stage} {name:<16} ' + ' / '.join(f'{v:.3f}' for v in values) + ' s/step', flush=True)


if __name__ == '__main__':
    main()
