"""One stage's steady step time under several config variants, alternated in one process.

    .venv/bin/python scripts/variant_step.py BAG CONFIG STAGE --variant NAME:KEY=VALUE[,KEY=VALUE...]
                                             --variant ... [--rounds 3] [--steps 15]

Each variant is a trainer of its own with the stage's per-sample caches filled (as a long stage's
are); the variants take turns, ``--steps`` timed steps each, for ``--rounds`` rounds, so that the
shared machine's drift falls on all of them alike. Keys are the stage's own settings
(``train.stages.STAGE.KEY``), e.g. ``--variant both:temporal_scales=2 --variant finest:temporal_scales=1``:
the figures behind docs/benchmarks.md's "Session 18" step table. A variant with its own
``resolution`` (the polish above the training resolution) gets the bag ingested at that resolution.
"""

from __future__ import annotations

import argparse

from sesc_ros.bench.step import alternated_step_times, single_stage_trainer
from sesc_ros.calibrate import ingest_bag
from sesc_ros.config import load_config
from sesc_ros.method.curriculum import STAGE_NAMES


def _settings(spec: str, config: str, stage: str) -> tuple[str, dict]:
    """A variant's name and its stage settings, typed by the config's own override parser."""
    name, _, body = spec.partition(':')
    items = [item.partition('=') for item in filter(None, body.split(','))]
    cfg = load_config(config, [f'train.stages.{stage}.{key}={value}' for key, _, value in items])
    return name, {key: getattr(cfg.train.stages[stage], key) for key, _, _ in items}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument('bag')
    ap.add_argument('config')
    ap.add_argument('stage', choices=[s for s in STAGE_NAMES if s != 'rotation'])
    ap.add_argument('--variant', action='append', required=True, metavar='NAME:KEY=VALUE,...')
    ap.add_argument('--rounds', type=int, default=3)
    ap.add_argument('--steps', type=int, default=15)
    args = ap.parse_args()
    ingested = {}  # samples carry their frames at one second resolution: one ingest per resolution
    trainers = {}
    for spec in args.variant:
        name, changes = _settings(spec, args.config, args.stage)
        f = changes.get('resolution', 0)
        if f not in ingested:
            sets = [f'train.stages.{args.stage}.resolution={f}'] if f > 1 else []
            ingested[f] = ingest_bag(args.bag, load_config(args.config, sets), progress=False)
        trainers[name] = single_stage_trainer(ingested[f], args.stage, 10**6, **changes)  # never ends while timed
    times = alternated_step_times(trainers, args.rounds, args.steps)
    for name, values in times.items():
        print(f'{args.stage} {name:<16} ' + ' / '.join(f'{v:.3f}' for v in values) + ' s/step', flush=True)


if __name__ == '__main__':
    main()
