"""Issue 15's coverage: for finished calibrations of simulated drives, how often each camera's
error per axis lies within the reported 2 sigma (method/photometric_uncertainty.py), and how wide
the intervals are.

    .venv/bin/python scripts/uncertainty_coverage.py out/def_stereo:config/stereo.yaml \
        out/def_ddad6:config/ddad6.yaml ... [--json out/coverage.json] [--plot docs/img/coverage.png]

Each RESULTS directory is a `sesc calibrate` output (checkpoint.pt, report.json naming its bag);
the bag must be a simulated one (ground_truth.yaml). The uncertainty is recomputed from the final
checkpoint, so calibrations made before it was reported can be measured too.
"""

from __future__ import annotations

import argparse
import json
import math
import time
from pathlib import Path

import numpy as np
import torch

from sesc_ros.calibrate import ingest_bag
from sesc_ros.config import TrainConfig, load_config
from sesc_ros.method.photometric_uncertainty import (
    POSITION_AXES,
    ROTATION_AXES,
    extrinsics_error,
    photometric_uncertainty,
)
from sesc_ros.method.trainer import Trainer
from sesc_ros.outputs.groundtruth import read_ground_truth


def measure(results: Path, config: str, threads: int = 0, **options) -> dict:
    report = json.loads((results / 'report.json').read_text())
    bag = report['data_used']['bag']
    cfg = load_config(config, [f'train.threads={threads}'])
    ing = ingest_bag(bag, cfg, progress=False)
    names = [c.name for c in ing.cfg.cameras]
    trainer = Trainer(ing.cfg, names, ing.samples)
    state = torch.load(results / 'checkpoint.pt', map_location=trainer.device, weights_only=True)
    missing, unexpected = trainer.model.load_state_dict(state['model'], strict=False)
    if unexpected or any(not k.endswith('depth_log_scale') for k in missing):
        raise SystemExit(f'{results}: checkpoint does not fit this model (missing {missing}, unexpected {unexpected})')
    last = trainer.stages[-1].settings
    t0 = time.perf_counter()
    u = photometric_uncertainty(trainer.model, ing.samples, trainer.device, last.spatial_frames,
                                last.resolution, min_speed=ing.cfg.ingest.min_speed, **options)
    seconds = time.perf_counter() - t0
    assert u is not None
    gt = read_ground_truth(Path(bag) / 'ground_truth.yaml')
    with torch.no_grad():
        E_est = trainer.model.rig.stacked()
    E_true = torch.from_numpy(np.stack([gt.camera(n).T_cam_from_ref for n in names])).to(E_est)
    err = extrinsics_error(E_est, E_true).cpu().numpy()
    rows = []
    for i, n in enumerate(names):
        if n not in u.rotation_std_deg:
            continue
        for j, a in enumerate(ROTATION_AXES):
            rows.append({'camera': n, 'axis': a, 'kind': 'rotation_deg', 'error': float(np.degrees(err[i, j])),
                         'std': u.rotation_std_deg[n][a], 'offset': u.rotation_offset_deg[n][a]})
        for j, a in enumerate(POSITION_AXES):
            rows.append({'camera': n, 'axis': a, 'kind': 'position_m', 'error': float(err[i, 3 + j]),
                         'std': u.position_std_m[n][a], 'offset': u.position_offset_m[n][a]})
    return {'results': str(results), 'bag': bag, 'seconds': round(seconds, 1), 'rows': rows,
            'depth_scale_std': u.depth_scale_std, 'depth_scale_offset': u.depth_scale_offset}


def summary(runs: list[dict]) -> None:
    for kind in ('rotation_deg', 'position_m'):
        rows = [r for run in runs for r in run['rows'] if r['kind'] == kind]
        if not rows:
            continue
        err = np.abs([r['error'] for r in rows])
        std = np.array([r['std'] for r in rows])
        off = np.abs([r['offset'] for r in rows])
        inside = err <= 2 * std
        print(f'{kind}: {inside.mean() * 100:.0f} % of {len(rows)} (camera, axis) errors within 2 sigma; '
              f'median 2-sigma half-width {np.median(2 * std):.4g}, median |error| {np.median(err):.4g}, '
              f'median |Newton offset| {np.median(off):.4g}')


def markdown(runs: list[dict]) -> None:
    """One table row per drive: coverage and widths per kind, for docs/benchmarks.md."""
    print('| drive | axes | rotation: within 2 sigma | median sigma / median abs error (deg) '
          '| position: within 2 sigma | median sigma / median abs error (mm) | seconds |')
    print('|---|---|---|---|---|---|---|')
    for run in runs:
        cells = []
        for kind, unit in (('rotation_deg', 1.0), ('position_m', 1000.0)):
            rows = [r for r in run['rows'] if r['kind'] == kind]
            err = np.abs([r['error'] for r in rows]) * unit
            std = np.array([r['std'] for r in rows]) * unit
            cells += [f'{int((err <= 2 * std).sum())} / {len(rows)}', f'{np.median(std):.3g} / {np.median(err):.3g}']
        print(f'| {Path(run["bag"]).name} | {len(run["rows"])} | ' + ' | '.join(cells) + f' | {run["seconds"]} |')


def plot(runs: list[dict], path: Path) -> None:
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(10, 4.5))
    for ax, kind, unit in zip(axes, ('rotation_deg', 'position_m'), ('deg', 'm'), strict=True):
        for run in runs:
            rows = [r for r in run['rows'] if r['kind'] == kind]
            ax.loglog([r['std'] for r in rows], [max(abs(r['error']), 1e-6) for r in rows], 'o', ms=4,
                      label=Path(run['bag']).name)
        lo, hi = ax.get_xlim()
        xs = np.array([lo, hi])
        ax.plot(xs, 2 * xs, 'k--', lw=1, label='|error| = 2 sigma')
        ax.set_xlabel(f'reported sigma [{unit}]')
        ax.set_ylabel(f'|error| against ground truth [{unit}]')
        ax.set_title(kind.split('_')[0] + ' per camera and axis')
    axes[0].legend(fontsize=7)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=90)
    plt.close(fig)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    ap.add_argument('runs', nargs='*', help='RESULTS_DIR:CONFIG')
    ap.add_argument('--json', type=Path)
    ap.add_argument('--from-json', type=Path, help='summarise and plot the runs of an earlier --json')
    ap.add_argument('--plot', type=Path)
    ap.add_argument('--count', type=int, default=TrainConfig.uncertainty_samples, help='samples behind the gradients')
    ap.add_argument('--curvature-count', type=int, default=TrainConfig.uncertainty_curvature_samples,
                    help='samples behind the curvature')
    ap.add_argument('--rot-step-deg', type=float, default=0.1)
    ap.add_argument('--pos-step-m', type=float, default=0.01)
    ap.add_argument('--threads', type=int, default=0, help='torch threads (0: every core)')
    ap.add_argument('--no-depth-scale', action='store_true', help='leave the depth scale out of the problem')
    args = ap.parse_args()
    runs = json.loads(args.from_json.read_text()) if args.from_json else []
    for spec in args.runs:
        results, config = spec.split(':', 1)
        run = measure(Path(results), config, args.threads, count=args.count, curvature_count=args.curvature_count,
                      rot_step=math.radians(args.rot_step_deg), pos_step=args.pos_step_m,
                      depth_scale=not args.no_depth_scale)
        runs.append(run)
        print(f'{results} ({run["bag"]}, {run["seconds"]} s; log depth scale: offset '
              f'{run["depth_scale_offset"]:+.4f}, sigma {run["depth_scale_std"]:.4f}):')
        for r in run['rows']:
            flag = '' if abs(r['error']) <= 2 * r['std'] else '  OUTSIDE'
            print(f'  {r["camera"]:<12} {r["kind"]:<12} {r["axis"]:<5} error {r["error"]:+.4f}  sigma {r["std"]:.4f}'
                  f'  offset {r["offset"]:+.4f}{flag}', flush=True)
        summary([run])
        if args.json:
            args.json.write_text(json.dumps(runs, indent=1))
    print('all runs:')
    summary(runs)
    markdown(runs)
    if args.plot:
        plot(runs, args.plot)


if __name__ == '__main__':
    main()
