"""Does the calibration sit at the trained networks' minimum? Extrinsics alone against frozen networks.

    .venv/bin/python scripts/extrinsics_polish_probe.py BAG CONFIG RESULTS/checkpoint.pt
                                                        [--steps 300] [--batch 4] [--lr 1e-3]
                                                        [--terms spatial,pose_consistency]

Loads a finished calibration, freezes both networks and runs Adam on the extrinsics alone over the
stage-3 objective (spatial + spatio-temporal + pose consistency; the temporal term does not depend
on the extrinsics), ``--batch`` samples per step, printing the mean error against the bag's
ground_truth.yaml every 25 steps. `sesc bench alongtrack` puts the trained networks' minimum 1-2 cm
from the truth along the direction of travel while the calibration ends 4-9 cm forward on the
ddad6 bench drive: if this descent walks there, the bias is the co-trained optimisation's path.
"""

from __future__ import annotations

import argparse
import time

import numpy as np
import torch

from sesc_ros.calibrate import choose_prior, ground_truth_for, ingest_bag
from sesc_ros.config import load_config
from sesc_ros.method.trainer import Trainer
from sesc_ros.outputs.evaluation import extrinsic_errors, mean_errors
from sesc_ros.outputs.groundtruth import read_ground_truth
from sesc_ros.sample import collate


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument('bag')
    ap.add_argument('config')
    ap.add_argument('checkpoint')
    ap.add_argument('--steps', type=int, default=300)
    ap.add_argument('--batch', type=int, default=4)
    ap.add_argument('--lr', type=float, default=1e-3)
    ap.add_argument('--terms', default='spatial,pose_consistency', help='comma-separated loss terms')
    args = ap.parse_args()
    cfg = load_config(args.config)
    ing = ingest_bag(args.bag, cfg, progress=False)
    gt = ground_truth_for(read_ground_truth(f'{args.bag}/ground_truth.yaml'), ing.cams)
    names = [c.name for c in ing.cfg.cameras]
    tr = Trainer(ing.cfg, names, ing.samples, prior=choose_prior(ing, names, True))
    tr.load_checkpoint(args.checkpoint)
    model, ref = tr.model, ing.cfg.reference_name
    model.eval()
    for p in list(model.depth_net.parameters()) + list(model.pose_net.parameters()) + [model.pose_bias]:
        p.requires_grad_(False)
    params = [p for p in model.rig.parameters() if p.numel()]
    opt = torch.optim.Adam(params, lr=args.lr)
    rng = np.random.default_rng(0)

    def report(step: int, t0: float) -> None:
        errs = extrinsic_errors(tr.rig.as_numpy(), gt.extrinsics(), ref)
        m, d = mean_errors(errs)
        print(f'step {step:4d} {time.perf_counter() - t0:6.0f} s  {m:.4f} m / {d:.3f} deg  '
              + ' '.join(f'{e.name} {e.translation_m:.3f}' for e in errs if e.name != ref), flush=True)

    t0 = time.perf_counter()
    report(0, t0)
    for step in range(1, args.steps + 1):
        samples = [ing.samples[int(i)] for i in rng.integers(len(ing.samples), size=args.batch)]
        batch = collate(samples, tr.device)
        with torch.no_grad():
            out = model(batch, grad_pose=False, grad_depth=False)
        wanted = args.terms.split(',')
        terms = model.losses(batch, out, frozenset(wanted))
        loss = sum(terms[k] for k in wanted)
        opt.zero_grad(set_to_none=True)
        loss.backward()
        torch.nn.utils.clip_grad_value_(params, ing.cfg.train.grad_clip)
        opt.step()
        if step % 25 == 0:
            report(step, t0)


if __name__ == '__main__':
    main()
