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
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / 'test'))

from test_distributed import RESIDUAL_SETS, _sets, _torchrun, residual_fleet, right_camera_positions  # noqa: E402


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
        residual_fleet(root, args.axis)
    out = root / f'res_{args.tag}'
    run = _torchrun(['calibrate', *map(str, fleet), '--config', str(ROOT / 'config' / 'stereo.yaml'),
                     '--out', str(out), '--quiet', *_sets(RESIDUAL_SETS + args.set)], ROOT)
    if run.returncode:
        raise SystemExit(run.stderr[-3000:])
    pos, truth = right_camera_positions(out, fleet)
    errs = [np.linalg.norm(p - t) for p, t in zip(pos, truth, strict=True)]
    print(f'{args.tag} axis {args.axis}: drive 2 - drive 1 (mm) {np.round((pos[1] - pos[0]) * 1e3, 1)}; '
          f'right camera errors (mm) {np.round(np.array(errs) * 1e3, 1)}')


if __name__ == '__main__':
    main()
