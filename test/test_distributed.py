"""`sesc calibrate` over several drives under torchrun: 2 ranks with gloo on CPU, each holding one
drive, against 1 process; then a 2-rank checkpoint resumed in 1 process."""

import json
import os
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import yaml
from conftest import ROOT

from sesc_ros.cli import main
from sesc_ros.outputs.groundtruth import read_ground_truth
from sesc_ros.outputs.results import read_calibration
from sesc_ros.sim.rigs import stereo
from sesc_ros.sim.simulate import SimConfig, simulate
from sesc_ros.transforms import rotation_angle_deg

TINY = ['model.height=64', 'model.width=64', 'model.encoder_channels=[8,8,8,8,8]',
        'model.decoder_channels=[8,8,8,8,8]', 'model.scales=1', 'train.checkpoint_every=0',
        'train.stages.monodepth.steps=2', 'train.stages.rotation.steps=3', 'train.stages.extrinsics.steps=3',
        'train.stages.end_to_end.steps=2', 'train.stages.polish.steps=2', 'train.sequence_residuals=true',
        'train.threads=1',
        'train.skip_stages=[monodepth]']
STEPS = 3 + 3 + 2 + 2  # stages 2, 3, 4 and the polish (stage 1 skipped)
# the per-drive residual test's run (also scripts/residual_test_probe.py's)
RESIDUAL_SETS = ['train.threads=1', 'train.sequence_residuals=true', 'train.checkpoint_every=0',
                 'train.stages.monodepth.steps=100', 'train.stages.rotation.steps=50',
                 'train.stages.extrinsics.steps=600', 'train.skip_stages=[end_to_end,polish]']


def _sets(values):
    return [a for v in values for a in ('--set', v)]


def _moved_rig(rig, path: Path, base_axis: int) -> None:
    """Write ``rig`` as a rig YAML with its right camera moved 3 cm along -``base_axis`` of the base
    frame (x forward, y left, z up): 1 puts it further out (a 0.57 m baseline), 2 lower."""
    cams = []
    for c in rig.cameras:
        T = c.T_base_cam.copy()
        if c.name == 'right':
            T[base_axis, 3] -= 0.03
        cams.append({'name': c.name, 'width': c.width, 'height': c.height, 'fx': c.fx, 'fy': c.fy,
                     'cx': c.cx, 'cy': c.cy, 'T_base_cam': T.tolist()})
    path.write_text(yaml.safe_dump({'name': 'stereo', 'reference': rig.reference, 'cameras': cams}))


@pytest.fixture(scope='module')
def drives(tmp_path_factory):
    """Two short drives of a stereo rig whose right camera sits 3 cm further out on the second."""
    root = tmp_path_factory.mktemp('fleet')
    _moved_rig(stereo(128, 64), root / 'wider.yaml', 1)
    base = dict(seconds=1.5, workers=1, prior_noise_deg=1.0)
    return [simulate(SimConfig(rig='stereo', width=128, height=64, seed=1, **base), root / 'drive1', progress=False),
            simulate(SimConfig(rig=str(root / 'wider.yaml'), seed=2, **base), root / 'drive2', progress=False)]


def _torchrun(args: list[str], cwd: Path) -> subprocess.CompletedProcess:
    env = dict(os.environ, OMP_NUM_THREADS='1')
    return subprocess.run([sys.executable, '-m', 'torch.distributed.run', '--standalone', '--nproc-per-node', '2',
                           '-m', 'sesc_ros.cli', *args], cwd=cwd, env=env, capture_output=True, text=True,
                          timeout=600)


def _fingerprints(text: str) -> dict[int, str]:
    return {int(r): f for r, f in re.findall(r'rank (\d) of 2: step \d+, drives \[\d\], parameters (\w+)', text)}


def test_two_ranks_match_one_process_and_a_two_rank_checkpoint_resumes_in_one(drives, tmp_path):
    one = tmp_path / 'one'
    assert main(['calibrate', *map(str, drives), '--out', str(one), '--quiet', *_sets(TINY)]) == 0
    two = tmp_path / 'two'
    run = _torchrun(['calibrate', *map(str, drives), '--out', str(two), '--quiet', *_sets(TINY)], tmp_path)
    assert run.returncode == 0, run.stderr[-3000:]

    # rank 0 wrote the results; rank 1 logged to its file; both hold the same parameters
    report = json.loads((two / 'report.json').read_text())['data_used']
    assert report['world_size'] == 2 and report['steps'] == STEPS
    assert report['drives_per_rank'] == [[str(drives[0])], [str(drives[1])]]
    assert report['samples'] == json.loads((one / 'report.json').read_text())['data_used']['samples']
    rank1 = (two / 'logs' / 'rank1.log').read_text()
    prints = {**_fingerprints(run.stderr), **_fingerprints(rank1)}
    assert set(prints) == {0, 1} and prints[0] == prints[1], (prints, rank1[-2000:])

    # the shared rig: the same problem split over two ranks lands where one process does (stage 1
    # is skipped, so stage 2 fits the same ego-motion gathered from both ranks; stages 3-4 differ
    # in the batches drawn)
    _, E1 = read_calibration(one)
    _, E2 = read_calibration(two)
    dt = np.linalg.norm(E1['right'][:3, 3] - E2['right'][:3, 3])
    dr = rotation_angle_deg(E1['right'][:3, :3], E2['right'][:3, :3])
    print('1 vs 2 ranks:', dt, 'm', dr, 'deg')
    assert dt < 0.01 and dr < 0.5
    # each drive's residual was trained where its samples were (drive 2 only on rank 1) and reached
    # rank 0's result through the all-reduced gradients
    seqs = yaml.safe_load((two / 'calibration.yaml').read_text())['per_sequence']
    assert [s['sequence'] for s in seqs] == [str(d) for d in drives]
    for s in seqs:
        residual = next(c for c in s['cameras'] if c['name'] == 'right')['residual']
        assert residual['translation_m'] > 0 or residual['rotation_deg'] > 0, s

    # stopped after 6 steps by 2 ranks, resumed and finished by 1 process
    part = tmp_path / 'part'
    run = _torchrun(['calibrate', *map(str, drives), '--out', str(part), '--quiet',
                     *_sets(TINY + ['train.stop_after_steps=5'])], tmp_path)
    assert run.returncode == 0, run.stderr[-3000:]
    assert 'stopped at step 5' in run.stderr
    assert json.loads((part / 'report.json').read_text())['data_used']['steps'] == 5
    assert main(['calibrate', *map(str, drives), '--out', str(part), '--quiet', '--resume',
                 *_sets(TINY + ['train.stop_after_steps=0'])]) == 0
    data = json.loads((part / 'report.json').read_text())['data_used']
    assert data['steps'] == STEPS and data['world_size'] == 1


def test_more_ranks_than_drives_is_a_clear_error(drives, tmp_path):
    run = _torchrun(['calibrate', str(drives[0]), '--out', str(tmp_path / 'x'), '--quiet', *_sets(TINY)], tmp_path)
    assert run.returncode != 0
    assert '2 ranks for 1 drives: each rank needs at least one drive' in run.stderr


@pytest.fixture(scope='module')
def fleet(tmp_path_factory):
    """Two 8 s drives of the stereo rig at its own resolution, /tf_static perturbed by 1 deg / 2 cm;
    on the second the right camera sits 3 cm lower. Lower, not further out: a drive's baseline
    follows its frozen depth's scale (3-4 %, 16-25 mm on 0.54 m), so a difference along the
    baseline carries both drives' scale errors, and rounding alone moved it 10-25 mm (docs/benchmarks.md
    "Session 28"); a vertical one is scaled by the same few per cent of 3 cm."""
    return residual_fleet(tmp_path_factory.mktemp('fleet_res'), 2)


def residual_fleet(root: Path, base_axis: int) -> list[Path]:
    """The residual test's two drives under ``root``, the second's right camera moved along ``base_axis``
    (_moved_rig); also scripts/residual_test_probe.py's."""
    _moved_rig(stereo(), root / 'moved.yaml', base_axis)
    base = dict(seconds=8.0, workers=1, prior_noise_deg=1.0, prior_noise_m=0.02)
    return [simulate(SimConfig(rig='stereo', seed=5, **base), root / 'drive1', progress=False),
            simulate(SimConfig(rig=str(root / 'moved.yaml'), seed=6, **base), root / 'drive2', progress=False)]


def right_camera_positions(out: Path, drives: list[Path]) -> tuple[list[np.ndarray], list[np.ndarray]]:
    """Each drive's estimated and true right-camera position in the reference camera's frame."""
    seqs = yaml.safe_load((out / 'calibration.yaml').read_text())['per_sequence']
    estimated = [np.array(next(c for c in s['cameras'] if c['name'] == 'right')['pose_in_ref']['xyz']) for s in seqs]
    true = [np.linalg.inv(read_ground_truth(d / 'ground_truth.yaml').camera('right').T_cam_from_ref)[:3, 3]
            for d in drives]
    return estimated, true


def test_per_drive_residuals_recover_a_3cm_difference_across_two_ranks(fleet, tmp_path):
    """The shipped networks fine-tuned for 100 steps, 600 steps of stage 3, one drive per rank.
    Session 28, four roundings of the same arithmetic (NCHW / channels-last networks, per-tensor /
    fused Adam): the right camera 26.3-29.3 mm lower on drive 2 (true 30); across the baseline
    -14.9 to -1.4 mm and along the optical axis 1.9-29.4 mm (each drive's depth scale, issue 13's
    along-track noise); each drive's right camera 5.8-23.0 mm from its truth."""
    out = tmp_path / 'res'
    run = _torchrun(['calibrate', *map(str, fleet), '--config', str(ROOT / 'config' / 'stereo.yaml'),
                     '--out', str(out), '--quiet', *_sets(RESIDUAL_SETS)], tmp_path)
    assert run.returncode == 0, run.stderr[-3000:]
    pos, true = right_camera_positions(out, fleet)
    diff = pos[1] - pos[0]  # in the left camera's optical frame: x right, y down, z forward
    print('drive 2 - drive 1, right camera:', diff)
    assert abs(diff[1] - 0.03) < 0.01 and abs(diff[0]) < 0.025 and abs(diff[2]) < 0.04, diff
    for drive, p, t in zip(fleet, pos, true, strict=True):
        assert np.linalg.norm(p - t) < 0.03, (drive, p)
