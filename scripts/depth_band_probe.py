"""Where in the image the trained depth is off: each camera's median net / true depth per column band,
over the top and the bottom half of the rows.

    .venv/bin/python scripts/depth_band_probe.py BAG CONFIG RESULTS/checkpoint.pt [--every 4] [--bands 8]

`sesc bench scale` gives one median ratio per camera; a rotation bias of the spatial term comes from
depth that is wrong in one part of the image (an overlap at one edge, the far rows near the direction of
travel), which one median hides. Needs a simulated drive (`sesc simulate --depth`).
"""

from __future__ import annotations

import argparse

import torch

from sesc_ros.bench.scale import TRUE_DEPTH_RANGE_M, simulated_truth
from sesc_ros.config import load_config

MIN_PIXELS = 50  # a band with fewer pixels of known true depth prints as nan


def band_ratios(pred: torch.Tensor, true: torch.Tensor, bands: int) -> list[float]:
    """(B, H, W) predicted and true depth of one camera and one row range -> median pred / true per
    column band, left to right."""
    lo, hi = TRUE_DEPTH_RANGE_M
    W = pred.shape[-1]
    out = []
    for b in range(bands):
        cols = slice(b * W // bands, (b + 1) * W // bands)
        p, q = pred[..., cols], true[..., cols]
        valid = (q > lo) & (q < hi)
        out.append(float((p[valid] / q[valid]).median()) if int(valid.sum()) >= MIN_PIXELS else float('nan'))
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument('bag')
    ap.add_argument('config')
    ap.add_argument('checkpoint')
    ap.add_argument('--every', type=int, default=4, help='every N-th moving sample')
    ap.add_argument('--bands', type=int, default=8, help='column bands across the image')
    args = ap.parse_args()
    cfg = load_config(args.config)
    truth = simulated_truth(args.bag, cfg, args.checkpoint, args.every, what='depth bands')
    B, N = truth.batch.size
    H, W = truth.trainer.cfg.model.height, truth.trainer.cfg.model.width
    with torch.no_grad():
        pred = truth.trainer.model.predict_depth(truth.batch)[0].reshape(B, N, H, W)
    true = truth.true_depth.reshape(B, N, H, W)
    print(f'{B} samples; median net / true depth per column band, left to right')
    for i, name in enumerate(truth.names):
        for rows, label in ((slice(0, H // 2), 'top half'), (slice(H // 2, H), 'bottom half')):
            ratios = band_ratios(pred[:, i, rows], true[:, i, rows], args.bands)
            print(f'  {name:<12} {label:<11} ' + ' '.join(f'{r:5.3f}' for r in ratios))


if __name__ == '__main__':
    main()
