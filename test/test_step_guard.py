"""A diverging step is undone, retried on other samples at half the rate and counted; a run that keeps
diverging stops with TrainingDivergedError, holding the last good state (never a NaN estimate)."""

import math

import pytest
import torch
from conftest import dummy_sample

from sesc_ros.method.step_guard import TrainingDivergedError
from sesc_ros.method.trainer import Trainer

CAMS = [{'name': 'front', 'neighbors': ['left']}, {'name': 'left', 'neighbors': ['front']}]
STAGES = {'extrinsics': {'steps': 30}}


def _trainer(tiny_config, **train):
    cfg = tiny_config(CAMS, {'stages': STAGES, 'checkpoint_every': 0,
                             'skip_stages': ['monodepth', 'rotation', 'end_to_end', 'polish'], **train})
    return Trainer(cfg, ['front', 'left'], [dummy_sample(2, seed=i) for i in range(4)])


def _poison(trainer, bad_steps):
    """Make the loss NaN on the given calls of the model's loss function."""
    real, calls = trainer.model.losses, {'n': 0}

    def losses(*args, **kw):
        out = real(*args, **kw)
        calls['n'] += 1
        if calls['n'] in bad_steps:
            out = {k: v * float('nan') for k, v in out.items()}
        return out

    trainer.model.losses = losses


def test_a_non_finite_loss_is_undone_counted_and_retried_at_half_the_rate(tiny_config):
    tr = _trainer(tiny_config)
    tr.step()
    while tr.guard._good_age:  # up to the step at which the guard keeps its next copy of the good state
        tr.step()
    good = {k: v.clone() for k, v in tr.model.state_dict().items()}
    moments = [s['exp_avg'].clone() for s in tr.optimizer.state.values()]
    rates = [g['lr'] for g in tr.optimizer.param_groups]
    _poison(tr, {1, 2})
    step = tr.global_step
    for _ in range(2):
        losses = tr.step()
        assert math.isnan(losses['total'])
    assert tr.global_step == step  # not a step: nothing moved on
    state = tr.model.state_dict()
    assert all(torch.equal(good[k], state[k]) for k in good if 'num_batches' not in k)
    assert all(torch.equal(m, s['exp_avg']) for m, s in zip(moments, tr.optimizer.state.values(), strict=True))
    assert [g['lr'] for g in tr.optimizer.param_groups] == [r / 4 for r in rates]
    tr.step()  # the poison is spent: a good step on other samples
    assert tr.global_step == step + 1
    faults = tr.guard.faults
    assert faults.counts == {'non-finite loss': 2} and faults.restored == 2 and faults.in_a_row == 0
    E = tr.snapshot().extrinsics
    assert all(bool(torch.isfinite(torch.as_tensor(e)).all()) for e in E.values())


def test_an_exploding_update_is_undone_like_a_non_finite_one(tiny_config):
    tr = _trainer(tiny_config, max_bad_steps=3)
    tr.step()
    before = tr.rig.translation.detach().clone()
    for g in tr.optimizer.param_groups:
        g['lr'] = 1e6  # one Adam step moves every camera by about the rate
    with pytest.raises(TrainingDivergedError, match='3 bad steps in a row'):
        for _ in range(3):
            tr.step()
    assert tr.guard.faults.counts == {'a camera translation beyond 100 m': 3}
    assert torch.equal(tr.rig.translation.detach(), before)  # the last good state, not the exploded one


def test_calibrate_saves_the_last_good_state_and_says_it_diverged(tmp_path, capsys):
    """End to end: a rate that flings the cameras away in every step stops the run with exit 4, one
    error line, and results that hold the start (the last good state) with the faults counted."""
    import json

    from sesc_ros.cli import main
    from sesc_ros.sim.simulate import SimConfig, simulate

    bag = simulate(SimConfig(rig='stereo', width=128, height=64, seconds=1.0, workers=1), tmp_path / 'd',
                   progress=False)
    sets = ['model.height=64', 'model.width=64', 'model.encoder_channels=[8,8,8,8,8]',
            'model.decoder_channels=[8,8,8,8,8]', 'model.scales=1', 'train.checkpoint_every=0',
            'train.skip_stages=[monodepth,rotation,end_to_end,polish]', 'train.stages.extrinsics.steps=20',
            'train.stages.extrinsics.lr_extrinsics=1e7', 'train.max_bad_steps=4']
    rc = main(['calibrate', str(bag), '--out', str(tmp_path / 'out'), '--quiet',
               *[a for s in sets for a in ('--set', s)]])
    err = capsys.readouterr().err
    assert rc == 4, err
    assert sum('sesc calibrate: error: training diverged' in ln for ln in err.splitlines()) == 1
    report = json.loads((tmp_path / 'out' / 'report.json').read_text())
    assert report['data_used']['bad_steps']['counts'] == {'a camera translation beyond 100 m': 4}
    assert report['errors_vs_ground_truth']['mean_translation_m'] < 1.0
