"""test_per_drive_residuals_recover_a_3cm_difference_across_two_ranks as a probe: the same two drives
and command, with extra ``--set`` values, printing the recovered per-drive difference (docs/benchmarks.md,
session 25).

    .venv/bin/python scripts/fleet_residual_probe.py NAME [KEY=VALUE ...]

The drives are simulated once into out/fleet_probe/ (two 8 s stereo drives, the second with its right
camera 3 cm further out); each run writes out/fleet_probe/runs/NAME. Runs ``torchrun`` with 2 ranks of
one thread each, as the test does. A later ``train.skip_stages=...`` replaces the test's own.
"""

from __future__ import annotations

import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import yaml

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / 'test'))

from test_distributed import _sets, _wider_rig  # noqa: E402

from sesc_ros.outputs.groundtruth import read_ground_truth  # noqa: E402
from sesc_ros.sim.rigs import stereo  # noqa: E402
from sesc_ros.sim.simulate import SimConfig, simulate  # noqa: E402

TEST_SETS = ['train.threads=1', 'train.sequence_residuals=true', 'train.checkpoint_every=0',
             'train.stages.monodepth.steps=100', 'train.stages.rotation.steps=50',
             'train.stages.extrinsics.steps=600', 'train.skip_stages=[end_to_end,polish]']


def drives(root: Path) -> list[Path]:
    """The test's fixture ``fleet``, simulated once."""
    out = [root / 'drive1', root / 'drive2']
    if not (out[1] / 'ground_truth.yaml').exists():
        root.mkdir(parents=True, exist_ok=True)
        _wider_rig(stereo(), root / 'wider.yaml')
        base = dict(seconds=8.0, workers=1, prior_noise_deg=1.0, prior_noise_m=0.02)
        simulate(SimConfig(rig='stereo', seed=5, **base), out[0], progress=False)
        simulate(SimConfig(rig=str(root / 'wider.yaml'), seed=6, **base), out[1], progress=False)
    return out


def main() -> None:
    if len(sys.argv) < 2:
        raise SystemExit(__doc__)
    name, extra = sys.argv[1], sys.argv[2:]
    root = ROOT / 'out' / 'fleet_probe'
    fleet = drives(root)
    out = root / 'runs' / name
    t0 = time.time()
    run = subprocess.run([sys.executable, '-m', 'torch.distributed.run', '--standalone', '--nproc-per-node', '2',
                          '-m', 'sesc_ros.cli', 'calibrate', *map(str, fleet), '--config',
                          str(ROOT / 'config' / 'stereo.yaml'), '--out', str(out), '--quiet',
                          *_sets(TEST_SETS + extra)], env=dict(os.environ, OMP_NUM_THREADS='1'),
                         capture_output=True, text=True)
    if run.returncode != 0:
        raise SystemExit(run.stderr[-3000:])
    seqs = yaml.safe_load((out / 'calibration.yaml').read_text())['per_sequence']
    right = [next(c for c in s['cameras'] if c['name'] == 'right') for s in seqs]
    pos = [np.array(c['pose_in_ref']['xyz']) for c in right]
    truth = [np.linalg.inv(read_ground_truth(d / 'ground_truth.yaml').camera('right').T_cam_from_ref)[:3, 3]
             for d in fleet]
    errors = [1000 * np.linalg.norm(p - t) for p, t in zip(pos, truth, strict=True)]
    print(f'{name}: drive 2 - drive 1 {np.round(1000 * (pos[1] - pos[0]), 1)} mm (true [30, 0, 0]), '
          f'per-drive errors {np.round(errors, 1)} mm, {time.time() - t0:.0f} s, extra {extra}', flush=True)


if __name__ == '__main__':
    main()
