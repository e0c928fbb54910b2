"""The two-rank per-drive residual test's run, with its figures printed instead of asserted.

    .venv/bin/python scripts/residual_test_probe.py AXIS TAG [--set KEY=VALUE ...]

AXIS 1 moves the second drive's right camera 3 cm further out (the test before session 28), 2 moves
it 3 cm lower (the test now). The drives are simulated once under out/residual_probe/axisN; TAG names
the results folder. Prints the right camera's drive-2-minus-drive-1 position in the left camera's
frame (x right, y down, z forward) and each drive's right-camera error, in mm
(docs/benchmarks.md "Session 28").
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import yaml

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / 'test'))

from test_distributed import RESIDUAL_SETS, _moved_rig, _sets  # noqa: E402

from sesc_ros.outputs.groundtruth import read_ground_truth  # noqa: E402
from sesc_ros.sim.rigs import stereo  # noqa: E402
from sesc_ros.sim.simulate import SimConfig, simulate  # noqa: E402


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument('axis', type=int, choices=[1, 2])
    ap.add_argument('tag')
    ap.add_argument('--set', action='append', default=[], metavar='KEY=VALUE')
    args = ap.parse_args()
    root = ROOT / 'out' / 'residual_probe' / f'axis{args.axis}'
    fleet = [root / 'drive1', root / 'drive2']
    if not (fleet[1] / 'ground_truth.yaml').exists():
        root.mkdir(parents=True, exist_ok=True)
        _moved_rig(stereo(), root / 'moved.yaml', args.axis)
        base = dict(seconds=8.0, workers=1, prior_noise_deg=1.0, prior_noise_m=0.02)
        simulate(SimConfig(rig='stereo', seed=5, **base), fleet[0], progress=False)
        simulate(SimConfig(rig=str(root / 'moved.yaml'), seed=6, **base), fleet[1], progress=False)
    out = root / f'res_{args.tag}'
    run = subprocess.run([sys.executable, '-m', 'torch.distributed.run', '--standalone', '--nproc-per-node', '2',
                          '-m', 'sesc_ros.cli', 'calibrate', *map(str, fleet),
                          '--config', str(ROOT / 'config' / 'stereo.yaml'),
                          '--out', str(out), '--quiet', *_sets(RESIDUAL_SETS + args.set)],
                         env=dict(os.environ, OMP_NUM_THREADS='1'), capture_output=True, text=True)
    if run.returncode:
        raise SystemExit(run.stderr[-3000:])
    seqs = yaml.safe_load((out / 'calibration.yaml').read_text())['per_sequence']
    pos = [np.array(next(c for c in s['cameras'] if c['name'] == 'right')['pose_in_ref']['xyz']) for s in seqs]
    truth = [np.linalg.inv(read_ground_truth(d / 'ground_truth.yaml').camera('right').T_cam_from_ref)[:3, 3]
             for d in fleet]
    errs = [np.linalg.norm(p - t) for p, t in zip(pos, truth, strict=True)]
    print(f'{args.tag} axis {args.axis}: drive 2 - drive 1 (mm) {np.round((pos[1] - pos[0]) * 1e3, 1)}; '
          f'right camera errors (mm) {np.round(np.array(errs) * 1e3, 1)}')


if __name__ == '__main__':
    main()
