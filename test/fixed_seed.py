"""Fixed-seed losses of a few curriculum steps, stored before a refactor and compared after it.

``python test/fixed_seed.py --write [tiny | sample_bag]`` records the current code's values (of both runs, or one) into
test/data/fixed_seed_reference.json; test_fixed_seed.py compares against them. Two runs: a tiny
3-camera model on random textures through all four stages, and the demo's 6-camera config on the
sample bag from the shipped networks.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import torch

ROOT = Path(__file__).resolve().parents[1]
REFERENCE = Path(__file__).with_name('data') / 'fixed_seed_reference.json'
SHORT = {'monodepth': {'steps': 3}, 'rotation': {'steps': 3}, 'extrinsics': {'steps': 3}, 'end_to_end': {'steps': 2},
         'polish': {'steps': 2}}


def _run(trainer) -> dict:
    steps = []
    while not trainer.finished:
        stage = trainer.stage.name
        losses = trainer.step()
        steps.append({'stage': stage, 'losses': {k: float(v) for k, v in sorted(losses.items())}})
    return {'steps': steps, 'extrinsics': {n: e.tolist() for n, e in trainer.rig.as_numpy().items()}}


def tiny_run() -> dict:
    sys.path.insert(0, str(Path(__file__).parent))
    from conftest import dummy_sample

    from sesc_ros.config import config_from_dict
    from sesc_ros.method.trainer import Trainer

    cams = [{'name': 'front', 'neighbors': ['left']}, {'name': 'left', 'neighbors': ['front']},
            {'name': 'back', 'backward': True}]
    model = {'height': 64, 'width': 64, 'encoder_channels': [8, 8, 8, 8, 8], 'encoder_blocks': [1, 1, 1, 1],
             'decoder_channels': [8, 8, 8, 8, 8], 'scales': 2}
    cfg = config_from_dict({'cameras': cams, 'model': model,
                            'train': {'stages': SHORT, 'checkpoint_every': 0, 'threads': 1, 'batch_size': 2,
                                      'stage2_guard': False}})
    source = [dummy_sample(3, seed=i) for i in range(4)]
    return _run(Trainer(cfg, ['front', 'left', 'back'], source))


def sample_bag_run() -> dict:
    from sesc_ros.calibrate import choose_prior, ingest_bag
    from sesc_ros.config import load_config
    from sesc_ros.method.trainer import Trainer

    overrides = [f'train.stages.{k}.steps={v["steps"] - (1 if k != "rotation" else 0)}' for k, v in SHORT.items()]
    cfg = load_config(ROOT / 'config' / 'ddad6.yaml', [*overrides, 'train.threads=1', 'train.checkpoint_every=0',
                                                          'train.uncertainty_samples=0'])
    ing = ingest_bag(ROOT / 'bags' / 'ddad6_sample', cfg, progress=False)
    names = [c.name for c in ing.cfg.cameras]
    return _run(Trainer(ing.cfg, names, ing.samples, prior=choose_prior(ing, names, True)))


def all_runs() -> dict:
    torch.set_num_threads(1)
    return {'tiny': tiny_run(), 'sample_bag': sample_bag_run()}


if __name__ == '__main__':
    if '--write' in sys.argv:  # --write [tiny | sample_bag]: one run re-recorded, the other kept
        only = sys.argv[sys.argv.index('--write') + 1:]
        if only:
            torch.set_num_threads(1)
            runs = json.loads(REFERENCE.read_text())
            runs.update({k: {'tiny': tiny_run, 'sample_bag': sample_bag_run}[k]() for k in only})
        else:
            runs = all_runs()
        REFERENCE.write_text(json.dumps(runs, indent=1))
        print(f'wrote {REFERENCE}')
    else:
        print(json.dumps(all_runs(), indent=1))
