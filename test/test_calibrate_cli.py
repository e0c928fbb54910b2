"""`sesc calibrate` end to end on tiny simulated bags: results files, several drives with
per-sequence residuals, and one clear error when the drives are of different rigs."""

import json
import shutil
from pathlib import Path

import cv2
import pytest
import yaml

from sesc_ros.cli import main
from sesc_ros.outputs.results import read_calibration
from sesc_ros.sim.simulate import SimConfig, simulate

TINY = ['model.height=64', 'model.width=64', 'model.encoder_channels=[8,8,8,8,8]',
        'model.decoder_channels=[8,8,8,8,8]', 'model.scales=1', 'train.checkpoint_every=0',
        'train.stages.monodepth.steps=2', 'train.stages.rotation.steps=3', 'train.stages.extrinsics.steps=3',
        'train.stages.end_to_end.steps=2', 'train.stages.polish.steps=2', 'train.uncertainty_curvature_samples=4']


@pytest.fixture(scope='module')
def drives(tmp_path_factory):
    root = tmp_path_factory.mktemp('drives')
    base = dict(rig='stereo', width=128, height=64, seconds=1.5, workers=1, prior_noise_deg=1.0)
    return [simulate(SimConfig(**base, seed=s), root / f'drive{s}', progress=False) for s in (1, 2)]


def _sets(values):
    return [a for v in values for a in ('--set', v)]


def test_two_drives_give_a_shared_rig_and_one_residual_each(drives, tmp_path, capsys):
    out = tmp_path / 'res'
    rc = main(['calibrate', *map(str, drives), '--out', str(out), '--quiet',
               *_sets(TINY + ['train.sequence_residuals=true'])])
    assert rc == 0
    doc = yaml.safe_load((out / 'calibration.yaml').read_text())
    assert [s['sequence'] for s in doc['per_sequence']] == [str(d) for d in drives]
    assert {c['name'] for c in doc['per_sequence'][1]['cameras']} == {'left', 'right'}
    assert doc['data_used']['bag'] == [str(d) for d in drives]
    reference, E = read_calibration(out)
    assert reference == 'left' and set(E) == {'left', 'right'}
    report = json.loads((out / 'report.json').read_text())
    assert 'mean_translation_m' in report['errors_vs_ground_truth']
    assert report['data_used']['uncertainty_seconds'] > 0  # what the final uncertainty cost, for the user
    for name in ('overlay_before.png', 'overlay_after.png'):  # one stereo pair: one row, 2x the training size
        assert cv2.imread(str(out / name)).shape == (128, 128, 3)
    printed = capsys.readouterr().out
    assert 'sequence 0' in printed and 'sequence 1' in printed  # each drive against its own ground truth
    # the final estimate's 1 sigma per axis: in calibration.yaml, report.json and the printed table
    right = next(c for c in doc['cameras'] if c['name'] == 'right')['uncertainty']
    assert set(right['rotation_std_deg']) == {'pitch', 'yaw', 'roll'}
    assert set(right['position_std_m']) == {'x', 'y', 'z'}
    # (two steps a stage of untrained tiny networks: an axis may be reported undetermined, 180 deg)
    assert all(0 < v <= 180 for v in right['rotation_std_deg'].values())
    assert 'the final estimate, 1 sigma per axis' in printed and '\nright ' in printed
    assert main(['evaluate', str(out), str(drives[0] / 'ground_truth.yaml')]) == 0


def test_drives_of_different_rigs_are_refused(drives, tmp_path, capsys):
    other = simulate(SimConfig(rig='ddad6', width=64, height=32, seconds=0.5, workers=1), tmp_path / 'six',
                     progress=False)
    rc = main(['calibrate', str(drives[0]), str(other), '--out', str(tmp_path / 'x'), '--quiet', *_sets(TINY)])
    assert rc == 2
    assert 'one rig per calibration' in capsys.readouterr().err


def test_the_sample_bag_cut_at_half_calibrates_from_what_it_holds(tmp_path, capsys):
    """A recorder killed half-way: the bag has no summary and its last chunk is cut. The run recovers
    every complete message, says so, trains on them, and records it in report.json."""
    sample = Path(__file__).resolve().parents[1] / 'bags' / 'ddad6_sample'
    bag = tmp_path / 'half'
    shutil.copytree(sample, bag)
    mcap = next(bag.glob('*.mcap'))
    data = mcap.read_bytes()
    mcap.write_bytes(data[:len(data) // 2])
    out = tmp_path / 'out'
    config = sample.parents[1] / 'config' / 'ddad6.yaml'
    rc = main(['calibrate', str(bag), '--out', str(out), '--quiet', '--config', str(config),
               *_sets([*TINY, 'train.init_checkpoint='])])
    err = capsys.readouterr().err
    assert rc == 0, err
    assert 'recorder was stopped' in err and 'recovered' in err
    report = json.loads((out / 'report.json').read_text())
    health = report['data_used']['bag_health']
    assert health['truncated'] and 1000 < health['messages'] < 3433  # the intact bag holds 3433
    assert report['data_used']['samples'] > 30 and 'errors_vs_ground_truth' in report
    assert not list(out.glob('.*.tmp'))  # results written whole (atomic writes leave no temporaries)
    assert main(['calibrate', str(bag), '--out', str(tmp_path / 'strict'), '--quiet', '--strict', *_sets(TINY)]) == 2
    assert 'damaged and --strict is set' in capsys.readouterr().err


def test_report_says_where_the_translations_started(drives, tmp_path):
    """--no-prior: zero translation, said in report.json; with the bag's /tf_static: the prior."""
    for flags, want in ((['--no-prior'], 'zero (no prior, no position)'), ([], 'prior')):
        out = tmp_path / f'start{len(flags)}'
        assert main(['calibrate', str(drives[0]), '--out', str(out), '--quiet', *flags, *_sets(TINY)]) == 0
        report = json.loads((out / 'report.json').read_text())
        assert report['data_used']['translation_start'] == {'right': want}


def test_a_pretraining_resumes_only_its_own_run(drives, tmp_path, capsys):
    """`sesc pretrain` keeps its resumable state beside the output file (OUT.state) with what made it:
    the same command again continues it (after an interrupt: where it stopped); another pretraining
    into the same folder (other settings) starts its own, and the same output with other settings
    is refused, not silently continued (which once wrote one run's networks under another's name)."""
    sets = _sets(TINY)
    out = tmp_path / 'nets.pt'
    assert main(['pretrain', str(drives[0]), '--out', str(out), '--steps', '2', '--quiet', *sets]) == 0
    assert (tmp_path / 'nets.pt.state' / 'checkpoint.pt').exists()
    capsys.readouterr()
    assert main(['pretrain', str(drives[0]), '--out', str(out), '--steps', '2', '--quiet', *sets]) == 0
    captured = capsys.readouterr()
    assert 'resumed pretraining at step 2' in captured.err and '(2 steps' in captured.out
    other = tmp_path / 'other.pt'  # same folder, the auto-mask off: its own run from step 0
    assert main(['pretrain', str(drives[0]), '--out', str(other), '--steps', '2', '--quiet', *sets,
                 '--set', 'train.automask=false']) == 0
    assert 'resumed' not in capsys.readouterr().err
    assert main(['pretrain', str(drives[0]), '--out', str(out), '--steps', '4', '--quiet', *sets,
                 '--set', 'train.automask=false']) == 2
    assert 'holds a pretraining of other bags or settings' in capsys.readouterr().err
