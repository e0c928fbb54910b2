"""The frozen depth's metric scale over a default calibration, step by step, against the simulator's depth.

    .venv/bin/python scripts/depth_scale_over_steps.py BAG CONFIG [--every 10] [--set KEY=VALUE]

The polish sets a stereo baseline at the frozen depth's scale (docs/benchmarks.md, session 11), and
that depth is the depth net of stage 4's last step in eval mode, whose BatchNorm layers normalise by
running averages of the last dozen or so training batches (momentum 0.1, one rig sample a step).
This script runs the calibration's own trainer and, every ``--every`` steps of stage 4 (and at the
ends of stages 1 and 3), prints each camera's median depth / true depth (bench/scale.py's measure,
every third moving sample) twice: with the running statistics as they are, and with them re-estimated
over every sample (a cumulative average, as the frozen net would have with all of the drive behind
it). It also prints the right camera's position error along the reference's x axis. A spread of
the first column between evaluations a few steps apart, where the second stays put, is batch noise
in the statistics, not in the weights.
"""

from __future__ import annotations

import argparse
import copy

import numpy as np
import torch
from torch import nn

from sesc_ros.bench.scale import depth_median_ratios, simulated_truth
from sesc_ros.calibrate import choose_prior, ingest_bag
from sesc_ros.config import load_config
from sesc_ros.method.trainer import Trainer
from sesc_ros.sample import collate


def _ratios(depth_net: nn.Module, truth, model) -> np.ndarray:
    B, N = truth.batch.size
    with torch.no_grad():
        pred = model.predict_depth(truth.batch, depth_net)[0]
    return depth_median_ratios(pred.reshape(B, N, *pred.shape[1:]), truth.true_depth).cpu().numpy()


def _recomputed(depth_net: nn.Module, samples, device, model) -> nn.Module:
    """A copy of ``depth_net`` whose BatchNorm statistics are the average over every sample."""
    net = copy.deepcopy(depth_net)
    for m in net.modules():
        if isinstance(m, nn.modules.batchnorm._BatchNorm):
            m.reset_running_stats()
            m.momentum = None  # cumulative average
    net.train()
    with torch.no_grad():
        for s in samples:
            model.predict_depth(collate([s], device), net)
    return net.eval()


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument('bag')
    ap.add_argument('config')
    ap.add_argument('--every', type=int, default=10)
    ap.add_argument('--set', action='append', default=[], metavar='KEY=VALUE')
    args = ap.parse_args()
    cfg = load_config(args.config, args.set)
    truth = simulated_truth(args.bag, cfg, every=3)
    ing = ingest_bag(args.bag, cfg, progress=False)
    names = [c.name for c in ing.cfg.cameras]
    trainer = Trainer(ing.cfg, names, ing.samples, prior=choose_prior(ing, names, True))
    gt = truth.ground_truth
    ref = trainer.rig.reference
    other = next(n for n in names if n != ref)
    true_x = (np.linalg.inv(gt.camera(ref).T_base_cam) @ gt.camera(other).T_base_cam)[:3, 3]

    def position_error_mm() -> np.ndarray:  # the camera's centre in the reference frame minus the truth
        return 1000 * (np.linalg.inv(trainer.rig.as_numpy()[other])[:3, 3] - true_x)  # E_i = T_{cam <- ref}

    print(f'{"stage":<11}{"step":>6}  {"depth / true (running stats)":<28}  {"(re-estimated)":<24}  {other} x error mm')
    while not trainer.finished:
        stage, k = trainer.stage.name, trainer.stage_step
        cap = trainer.stage.settings.steps
        trainer.step()
        at_end = trainer.finished or trainer.stage.name != stage
        show = (stage == 'end_to_end' and (k + 1) % args.every == 0) or (
            at_end and stage in ('monodepth', 'extrinsics', 'end_to_end')) or (
            stage == 'extrinsics' and (k + 1) % (5 * args.every) == 0 and k + 1 < cap)
        if not show:
            continue
        model = trainer.model
        modes = [m.training for m in model.modules()]
        model.eval()
        running = _ratios(model.depth_net, truth, model)
        averaged = _ratios(_recomputed(model.depth_net, ing.samples, trainer.device, model), truth, model)
        for m, mode in zip(model.modules(), modes, strict=True):
            m.train(mode)
        err_x = position_error_mm()[0]
        print(f'{stage:<11}{k + 1:>6}  ' + ' '.join(f'{r:.4f}' for r in running).ljust(28) + '  '
              + ' '.join(f'{r:.4f}' for r in averaged).ljust(24) + f'  {err_x:+.1f}', flush=True)
    print(f'final {other} position error x / y / z mm: ' + ' / '.join(f'{v:+.1f}' for v in position_error_mm()))


if __name__ == '__main__':
    main()
