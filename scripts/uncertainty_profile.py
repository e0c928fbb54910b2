"""The final uncertainty's time per phase, from a saved trainer state (docs/benchmarks.md, session 25).

    .venv/bin/python scripts/uncertainty_profile.py BAG CONFIG STATE [--chunk N] [--cprofile] [--json OUT]

STATE is a trainer checkpoint (e.g. ``<BAG>/after_stage4_seed0.pt`` of scripts/stage_schedule.py);
the uncertainty is computed around its extrinsics with the last stage's settings, as the trainer does
at the curriculum's end. Prints the total and the seconds of the networks' outputs, the per-sample
gradients, the curvature and the line search; ``--json`` writes the result (to compare two versions).
"""

from __future__ import annotations

import argparse
import cProfile
import json
import pstats
import time
from pathlib import Path

import torch

from sesc_ros.calibrate import choose_prior, ingest_bag
from sesc_ros.config import load_config
from sesc_ros.method import photometric_uncertainty as pu
from sesc_ros.method.trainer import Trainer


def _timed(name: str, f, seconds: dict[str, float]):
    def wrapper(*args, **kwargs):
        t0 = time.perf_counter()
        try:
            return f(*args, **kwargs)
        finally:
            seconds[name] = seconds.get(name, 0.0) + time.perf_counter() - t0
    return wrapper


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument('bag')
    ap.add_argument('config')
    ap.add_argument('state')
    ap.add_argument('--chunk', type=int, default=0, help='samples per evaluation (default: the module\'s CHUNK)')
    ap.add_argument('--cprofile', action='store_true', help='print the 25 largest self times')
    ap.add_argument('--json', default='')
    args = ap.parse_args()
    if args.chunk:
        pu.CHUNK = args.chunk
    ing = ingest_bag(args.bag, load_config(args.config, []), progress=False)
    names = [c.name for c in ing.cfg.cameras]
    trainer = Trainer(ing.cfg, names, ing.samples, prior=choose_prior(ing, names, True))
    trainer.load_checkpoint(Path(args.state))
    trainer._update_levers()
    tc, last = trainer.cfg.train, trainer.stages[-1].settings
    seconds: dict[str, float] = {}
    pu.curvature = _timed('curvature', pu.curvature, seconds)
    pu.line_search = _timed('line_search', pu.line_search, seconds)
    pu.frozen_outputs = _timed('frozen_outputs', pu.frozen_outputs, seconds)
    pu.FrozenObjective.per_sample_gradients = _timed('per_sample_gradients', pu.FrozenObjective.per_sample_gradients,
                                                     seconds)

    def run() -> pu.PhotometricUncertainty | None:
        return pu.photometric_uncertainty(trainer.model, trainer.source, trainer.device, last.spatial_frames,
                                          last.resolution, tc.uncertainty_samples, tc.uncertainty_curvature_samples,
                                          ing.cfg.ingest.min_speed)

    t0 = time.perf_counter()
    if args.cprofile:
        profile = cProfile.Profile()
        u = profile.runcall(run)
        pstats.Stats(profile).sort_stats('tottime').print_stats(25)
    else:
        u = run()
    total = time.perf_counter() - t0
    print(json.dumps({'chunk': pu.CHUNK, 'total': round(total, 1), **{k: round(v, 1) for k, v in seconds.items()},
                      'threads': torch.get_num_threads()}))
    if args.json and u is not None:
        Path(args.json).write_text(json.dumps(u.as_dict() | {'depth_scale': [u.depth_scale_std, u.depth_scale_offset]},
                                              indent=1))


if __name__ == '__main__':
    main()
