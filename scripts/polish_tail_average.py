"""How long a tail should the polish average? Errors of each camera's mean pose over the last W steps.

    .venv/bin/python scripts/polish_tail_average.py BAG CONFIG STATE [--set KEY=VALUE ...]
                                                    [--to-cap [--steps N]] [--tails 1,25,50,100,150,200]
                                                    [--json OUT.json]

STATE is a trainer checkpoint before the polish (``<BAG>/after_stage4_seed<N>.pt`` from
``scripts/stage_schedule.py --after-stage4``). The polish runs once with the config (and the
``--set`` overrides; ``--to-cap [--steps N]`` runs it to its cap, or N steps, and prints where the
config's early stop would have ended the same steps), every step's extrinsics are kept, and the
mean pose over the last W steps is scored against the bag's ground_truth.yaml at the stage's own
end and at earlier ends (every 50 steps from 200): the polish is stochastic descent on a fixed
objective (frozen networks), so the iterates' mean over a plateau averages out the mini-batch noise.
The trainer's own end (its window of ``train.window`` steps) is printed beside it as a check.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

from sesc_ros.calibrate import choose_prior, ground_truth_for, ingest_bag
from sesc_ros.config import load_config
from sesc_ros.method.convergence import ConvergenceMonitor, mean_extrinsics
from sesc_ros.method.curriculum import Stage, build_curriculum
from sesc_ros.method.trainer import Trainer
from sesc_ros.outputs.evaluation import extrinsic_errors, mean_abs_axis_errors, mean_errors
from sesc_ros.outputs.groundtruth import read_ground_truth


def _default_stop(stage: Stage, history: list[dict[str, np.ndarray]], window: int) -> int:
    """The step at which ``stage``'s early stop would have ended these steps (their count if never)."""
    monitor = ConvergenceMonitor(window)
    for step, E in enumerate(history, 1):
        monitor.record(E, 0.0)
        if monitor.stage_converged(stage, step):
            return step
    return len(history)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument('bag')
    ap.add_argument('config')
    ap.add_argument('state')
    ap.add_argument('--set', action='append', default=[], dest='sets', metavar='KEY=VALUE')
    ap.add_argument('--tails', default='1,25,50,100,150,200')
    ap.add_argument('--json', default='')
    ap.add_argument('--to-cap', action='store_true', help='no early stop: the polish runs its full length')
    ap.add_argument('--steps', type=int, default=0, help='with --to-cap: the length (default: the config\'s)')
    args = ap.parse_args()
    default = next(s for s in build_curriculum(load_config(args.config, args.sets).train, prior=True)
                   if s.name == 'polish')
    # an explicit length is run to its end (build_curriculum); the stop rule keeps the config's tolerances
    cap = [f'train.stages.polish.steps={args.steps or default.settings.steps}'] if args.to_cap else []
    sets = ['train.uncertainty_samples=0', *args.sets, *cap]
    ing = ingest_bag(args.bag, load_config(args.config, sets), progress=False)
    cfg = ing.cfg
    gt = ground_truth_for(read_ground_truth(Path(args.bag) / 'ground_truth.yaml'), ing.cams)
    names = [c.name for c in cfg.cameras]
    ref = cfg.reference_name
    tr = Trainer(cfg, names, ing.samples, prior=choose_prior(ing, names, True))
    tr.load_checkpoint(Path(args.state))
    if tr.stage.name != 'polish':
        raise SystemExit(f'{args.state} is before stage {tr.stage.name!r}, not the polish')
    start = len(tr.log)
    while not tr.finished:
        tr.step()
    history = [row['extrinsics'] for row in list(tr.log)[start:] if row['stage'] == 'polish']
    m_end, d_end = mean_errors(extrinsic_errors(tr.snapshot().extrinsics, gt.extrinsics(), ref))
    print(f'polish: {tr.stage_ends[-1]["steps"]} steps; trainer end (mean of last {cfg.train.window}): '
          f'{m_end:.4f} m / {d_end:.3f} deg', flush=True)
    steps = len(history)
    stop = _default_stop(default, history, cfg.train.window) if args.to_cap else steps
    if args.to_cap:
        print(f'the early stop (tol {default.settings.tol_deg} deg / {default.settings.tol_m} m after '
              f'{default.settings.min_steps}) would have ended it after {stop} steps', flush=True)
    tails = [int(t) for t in args.tails.split(',')]
    ends = sorted({e for e in (*range(200, steps + 1, 50), steps, stop) if e <= steps})
    results = {'steps': steps, 'early_stop': stop, 'rows': []}
    print(f'{"end":>5} {"tail":>5}  {"m":>7} {"deg":>6}  x / y / z mm')
    for end in ends:
        for tail in tails:
            if tail > end:
                continue
            errs = extrinsic_errors(mean_extrinsics(history[end - tail:end]), gt.extrinsics(), ref)
            m, d = mean_errors(errs)
            axes = mean_abs_axis_errors(errs)
            results['rows'].append({'end': end, 'tail': tail, 'm': m, 'deg': d, 'axes_m': axes,
                                    'per_camera': [(e.name, e.translation_m, e.rotation_deg) for e in errs]})
            print(f'{end:5d} {tail:5d}  {m:.4f} {d:.3f}  ' + ' / '.join(f'{1000 * a:.1f}' for a in axes),
                  flush=True)
    if args.json:
        Path(args.json).write_text(json.dumps(results, indent=1))


if __name__ == '__main__':
    main()
