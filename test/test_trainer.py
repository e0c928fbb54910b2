"""Trainer behaviour: frozen modules stay frozen, checkpoints resume exactly, threads stop cleanly."""

import copy
import threading
import time

import numpy as np
import pytest
import torch
from conftest import dummy_sample

from sesc_ros.method.networks import use_channels_last
from sesc_ros.method.trainer import Trainer
from sesc_ros.method.trainer_thread import TrainerThread

CAMS = [{'name': 'front', 'neighbors': ['left']}, {'name': 'left', 'neighbors': ['front']},
        {'name': 'back', 'backward': True}]
SHORT = {'monodepth': {'steps': 3}, 'rotation': {'steps': 3}, 'extrinsics': {'steps': 3}, 'end_to_end': {'steps': 2},
         'polish': {'steps': 2}}


def _trainer(tiny_config, tmp_path=None, **train):
    cfg = tiny_config(CAMS, {'stages': SHORT, 'checkpoint_every': 0, **train})
    source = [dummy_sample(3, seed=i) for i in range(4)]
    return Trainer(cfg, ['front', 'left', 'back'], source, checkpoint_dir=tmp_path)


def _spread_prior():
    """A start with the cameras half a metre and two metres from the reference."""
    prior = {n: np.eye(4) for n in ('front', 'left', 'back')}
    prior['left'][:3, 3] = [0.5, 0.0, 0.1]
    prior['back'][:3, 3] = [0.0, 0.1, 2.0]
    return prior


def _state(trainer):
    return {k: v.detach().clone() for k, v in trainer.model.state_dict().items()}


def test_frozen_modules_change_no_parameter_and_no_batchnorm_statistic(tiny_config):
    tr = _trainer(tiny_config, stage2_guard=False)  # untrained nets: the guard would undo stage 2
    for _ in range(3):
        tr.step()  # stage 1 trains the networks
    assert tr.stage.name == 'rotation'
    before = _state(tr)
    for _ in range(3):
        tr.step()  # stage 2: networks frozen
    assert tr.stage.name == 'extrinsics'
    after = _state(tr)
    for k in before:
        if k.startswith(('depth_net', 'pose_net')):
            assert torch.equal(before[k], after[k]), k
    assert not torch.equal(before['rig.euler'], after['rig.euler'])
    before = after
    for _ in range(3):
        tr.step()  # stage 3: depth frozen, pose and extrinsics train
    after = _state(tr)
    assert all(torch.equal(before[k], after[k]) for k in before if k.startswith('depth_net'))
    assert any(not torch.equal(before[k], after[k]) for k in before if k.startswith('pose_net'))
    assert any('running_mean' in k for k in before)
    assert torch.equal(after['intrinsics_delta'], torch.zeros(3, 4))  # SESC(I) off: CameraInfo as is


def test_a_stage_schedule_override_decays_the_rates_and_bad_names_are_refused(tiny_config):
    import pytest

    stages = {**SHORT, 'extrinsics': {'steps': 4, 'schedule': 'cosine'}}
    tr = _trainer(tiny_config, stages=stages, skip_stages=['monodepth', 'rotation'])
    rates = []
    while tr.stage.name == 'extrinsics':
        tr.step()
        if tr.optimizer is not None:  # None once the stage has ended
            rates.append(max(g['lr'] for g in tr.optimizer.param_groups))
    assert len(rates) == 3 and rates == sorted(rates, reverse=True) and rates[-1] < 0.6 * rates[0]
    with pytest.raises(ValueError, match='schedule'):
        _trainer(tiny_config, stages={**SHORT, 'extrinsics': {'schedule': 'linear'}})


def test_rotation_angle_from_odometry_except_in_a_stage_1_from_scratch(tiny_config, tmp_path):
    """Measured: a net pretrained from scratch with its angle fixed kept one rotation axis for left
    and right turns (yaw gain 0.33); so stage 1 from scratch predicts the angle, as in the paper."""
    def angle_source(tr):
        used = {}
        while not tr.finished:
            name = tr.stage.name
            tr.step()
            used.setdefault(name, tr.model.rotation_from_odometry)
        return used

    scratch = angle_source(_trainer(tiny_config))
    assert scratch == {'monodepth': False, 'rotation': True, 'extrinsics': True, 'end_to_end': True, 'polish': True}
    _trainer(tiny_config).save_networks(tmp_path / 'nets.pt')
    tuned = angle_source(_trainer(tiny_config, init_checkpoint=str(tmp_path / 'nets.pt')))
    assert all(tuned.values())
    off = angle_source(_trainer(tiny_config, rotation_from_odometry=False))
    assert not any(off.values())


def test_learned_intrinsics_train_in_every_stage_but_rotation(tiny_config):
    tr = _trainer(tiny_config, learn_intrinsics=True)
    seen = [_state(tr)['intrinsics_delta']]
    while not tr.finished:
        stage = tr.stage.name
        tr.step()
        seen.append(_state(tr)['intrinsics_delta'])
        assert torch.equal(seen[-1], seen[-2]) == (stage == 'rotation'), stage
    assert set(tr.snapshot().intrinsics) == {'front', 'left', 'back'}
    assert tr.snapshot().intrinsics['left']['fx_scale'] != 1.0


def test_resumed_run_matches_uninterrupted(tiny_config, tmp_path):
    full = _trainer(tiny_config)
    for _ in range(8):
        full.step()
    first = _trainer(tiny_config, tmp_path)
    for _ in range(4):  # stops inside stage 2 (after a stage boundary)
        first.step()
    first.save_checkpoint()
    resumed = _trainer(tiny_config, tmp_path)
    resumed.load_checkpoint(tmp_path / 'checkpoint.pt')
    assert resumed.global_step == 4 and resumed.stage.name == 'rotation'
    for _ in range(4):
        resumed.step()
    a, b = _state(full), _state(resumed)
    for k in a:
        assert torch.equal(a[k], b[k]), k
    assert np.array_equal(full.snapshot().extrinsics['back'], resumed.snapshot().extrinsics['back'])


def test_checkpoint_write_is_atomic(tiny_config, tmp_path):
    tr = _trainer(tiny_config, tmp_path)
    tr.step()
    path = tr.save_checkpoint()
    assert path.exists() and not path.with_suffix('.pt.tmp').exists()
    state = torch.load(path, weights_only=True)
    assert state['format'] == 'sesc_checkpoint/1'


def test_background_thread_trains_and_stops(tiny_config):
    tr = _trainer(tiny_config)
    th = TrainerThread(tr, idle_s=0.01)
    th.start()
    deadline = time.monotonic() + 60
    while tr.snapshot().global_step < 3 and time.monotonic() < deadline:
        time.sleep(0.05)
    # work handed to the trainer thread runs there, between two steps (a consistent checkpoint)
    seen = th.call(lambda: (threading.current_thread().name, tr.global_step)).result(timeout=30)
    assert seen[0] == 'sesc-trainer' and seen[1] >= 3
    failed = th.call(lambda: 1 / 0)
    assert isinstance(failed.exception(timeout=30), ZeroDivisionError) and th.alive
    th.stop()
    assert not th.alive and th.error is None
    assert tr.snapshot().global_step >= 3
    assert isinstance(th.call(lambda: None).exception(timeout=1), RuntimeError)  # stopped: refused, not hung


def test_no_convergence_claim_without_motion(tiny_config):
    tr = _trainer(tiny_config)
    tr.source[:] = [dummy_sample(3, seed=i) for i in range(4)]
    for s in tr.source:
        s.yaw_rate = 0.0  # straight driving only
    while not tr.finished:
        tr.step()
    q = tr.snapshot().quality
    assert not q.converged and 'straight' in q.reason


def test_stage_1_is_a_short_fine_tune_from_shipped_networks_and_explicit_lengths_win():
    from sesc_ros.config import TrainConfig
    from sesc_ros.method.curriculum import FINETUNE_STEPS, STAGES, build_curriculum

    scratch = {s.name: s.settings for s in build_curriculum(TrainConfig())}
    tuned = {s.name: s.settings for s in build_curriculum(TrainConfig(init_checkpoint='nets.pt'))}
    assert scratch['monodepth'].steps == STAGES[0].settings.steps == 3000
    assert tuned['monodepth'].steps == FINETUNE_STEPS < 3000
    from sesc_ros.config import config_from_dict

    forced = config_from_dict({'train': {'init_checkpoint': 'nets.pt',
                                         'stages': {'monodepth': {'steps': 40}, 'extrinsics': {'steps': 70}}}}).train
    got = {s.name: s.settings for s in build_curriculum(forced)}
    assert got['monodepth'].steps == 40
    # only a default-length fine-tune may go on while the pose net is blind to the rig's turning
    stages = {s.name: s for s in build_curriculum(TrainConfig(init_checkpoint='nets.pt'))}
    assert stages['monodepth'].extend_to == TrainConfig().finetune_max_steps > FINETUNE_STEPS
    assert build_curriculum(forced)[0].extend_to == build_curriculum(TrainConfig())[0].extend_to == 0
    assert build_curriculum(TrainConfig(init_checkpoint='n.pt', finetune_min_yaw_gain=0.0))[0].extend_to == 0
    # an explicit length runs to the end: no early stop in that stage, the others keep theirs
    assert got['extrinsics'].steps == 70 and got['extrinsics'].tol_deg == got['extrinsics'].tol_m == 0
    assert got['end_to_end'].tol_deg > 0 and got['end_to_end'].tol_m > 0


def test_several_drives_fine_tune_on_by_a_block_per_drive_and_run_stage_3_s_minimum_per_drive():
    """Three stereo drives at one drive's schedule: a 300-step fine-tune left the depth's scale 4-7 %
    off, stage 3 stopped after 309 steps (docs/benchmarks.md "Session 39"). A fine-tune that goes on
    does so by a block per drive (its first block stays: a rig the networks know pays nothing), and
    stage 3's minimum scales; every other length, and one the config gives, stays; train.drive_scale_max
    caps both."""
    from dataclasses import replace

    from sesc_ros.config import TrainConfig, config_from_dict
    from sesc_ros.method.curriculum import FINETUNE_STEPS, build_curriculum

    train = TrainConfig(init_checkpoint='nets.pt')
    one = {s.name: s for s in build_curriculum(train, prior=True)}
    three = {s.name: s for s in build_curriculum(train, prior=True, drives=3)}
    assert one['monodepth'].extend_by == FINETUNE_STEPS and one['monodepth'].extend_to == train.finetune_max_steps
    assert three['monodepth'].settings == one['monodepth'].settings  # the first block
    assert three['monodepth'].extend_by == 3 * FINETUNE_STEPS
    assert three['monodepth'].extend_to == FINETUNE_STEPS + 3 * (train.finetune_max_steps - FINETUNE_STEPS)
    minimum = one['extrinsics'].settings.min_steps
    assert minimum > 0 and three['extrinsics'].settings == replace(one['extrinsics'].settings, min_steps=3 * minimum)
    for name in ('rotation', 'end_to_end', 'polish'):
        assert three[name] == one[name]
    capped = {s.name: s for s in build_curriculum(train, prior=True, drives=9)}
    assert capped['extrinsics'].settings.min_steps == train.drive_scale_max * minimum
    assert capped['monodepth'].extend_by == train.drive_scale_max * FINETUNE_STEPS
    assert build_curriculum(replace(train, drive_scale_max=1), True, drives=3) == list(one.values())
    given = config_from_dict({'train': {'init_checkpoint': 'nets.pt',
                                        'stages': {'monodepth': {'steps': 200}, 'extrinsics': {'steps': 500}}}}).train
    kept = {s.name: s for s in build_curriculum(given, True, drives=3)}
    assert kept['monodepth'].extend_to == 0 and kept['extrinsics'].settings.min_steps == minimum
    told = config_from_dict({'train': {'stages': {'extrinsics': {'min_steps': 100}}}}).train
    assert {s.name: s for s in build_curriculum(told, drives=3)}['extrinsics'].settings.min_steps == 100


def test_a_fine_tune_over_three_drives_goes_on_by_three_blocks(tiny_config, tmp_path):
    """The trainer's extension adds the stage's own block (Trainer._extend_finetune)."""
    _trainer(tiny_config).save_networks(tmp_path / 'nets.pt')
    cfg = tiny_config(CAMS, {'init_checkpoint': str(tmp_path / 'nets.pt'), 'checkpoint_every': 0})
    tr = Trainer(cfg, ['front', 'left', 'back'], [dummy_sample(3, seed=i) for i in range(2)], sequences=3)
    stage = tr.stages[0]
    tr.stage2.turning = lambda ref: (0.2, 5.0)  # a pose net that follows a fifth of the turning
    tr.stage2.motion_cache = lambda *a, **k: None
    assert tr._extend_finetune(stage)
    assert tr.stages[0].settings.steps == stage.settings.steps + 3 * 150


def test_under_torchrun_the_schedule_scales_with_one_rank_s_share_of_the_drives(tiny_config):
    """Every rank draws its own batch each step, so a rank's schedule scales with its own drives."""
    from sesc_ros.method.curriculum import build_curriculum
    from sesc_ros.method.distributed import DistContext

    cfg = tiny_config(CAMS, {'checkpoint_every': 0})
    source = [dummy_sample(3, seed=i) for i in range(2)]
    one = {s.name: s for s in build_curriculum(cfg.train)}['extrinsics'].settings.min_steps
    assert one > 0
    for drives, world, share in ((5, 2, 3), (4, 2, 2), (1, 1, 1), (3, 1, 3)):
        tr = Trainer(cfg, ['front', 'left', 'back'], source, sequences=drives,
                     dist=DistContext(rank=0, world_size=world))
        assert tr.drives == share and tr.stages == build_curriculum(cfg.train, drives=share)
        assert {s.name: s for s in tr.stages}['extrinsics'].settings.min_steps == share * one


def test_stage_4_takes_the_temporal_term_at_the_finest_scale_unless_told_otherwise():
    from sesc_ros.config import TrainConfig, config_from_dict
    from sesc_ros.method.curriculum import build_curriculum

    default = {s.name: s.settings.temporal_scales for s in build_curriculum(TrainConfig())}
    assert default['end_to_end'] == 1
    assert default['monodepth'] == default['extrinsics'] == 0  # every scale
    changed = config_from_dict({'train': {'stages': {'end_to_end': {'temporal_scales': 2},
                                                     'extrinsics': {'temporal_scales': 1}}}}).train
    got = {s.name: s.settings.temporal_scales for s in build_curriculum(changed)}
    assert got['end_to_end'] == 2 and got['extrinsics'] == 1


def test_only_an_extrinsics_only_spatial_stage_may_run_above_the_training_resolution():
    import pytest

    from sesc_ros.config import config_from_dict
    from sesc_ros.method.curriculum import build_curriculum
    from sesc_ros.method.errors import MethodError

    def curriculum(stages):
        return build_curriculum(config_from_dict({'train': {'stages': stages}}).train)

    polish = curriculum({'polish': {'steps': 5, 'resolution': 2, 'spatial_frames': 1}})[-1]
    assert polish.name == 'polish' and polish.settings.resolution == 2 and not polish.needs_poses
    with pytest.raises(MethodError, match='extrinsics alone'):
        curriculum({'extrinsics': {'resolution': 2, 'spatial_frames': 1}})
    with pytest.raises(MethodError, match='not one of'):
        curriculum({'polish': {'steps': 5, 'resolution': 3, 'spatial_frames': 1}})
    with pytest.raises(MethodError, match='spatial_frames'):
        curriculum({'polish': {'steps': 5, 'spatial_frames': 2}})


def test_a_polish_at_twice_the_resolution_trains_the_extrinsics_alone(tiny_config):
    stages = {**SHORT, 'polish': {'steps': 3, 'resolution': 2, 'lr_extrinsics': 1e-2}}
    cfg = tiny_config(CAMS, {'stages': stages, 'checkpoint_every': 0, 'stage2_guard': False})
    source = [dummy_sample(3, seed=i) for i in range(4)]
    for i, smp in enumerate(source):
        smp.hires = np.random.default_rng(i).integers(0, 255, (3, 3, 128, 128, 3), dtype=np.uint8)
    tr = Trainer(cfg, ['front', 'left', 'back'], source)
    while tr.stage.name != 'polish':
        tr.step()
    nets, rig = _state(tr), tr.rig.as_numpy()
    tr.step()
    # above the training resolution the cameras turn at a tenth of the rate (curriculum.HIRES_ROTATION_RATE)
    rates = {id(p): g['lr'] for g in tr.optimizer.param_groups for p in g['params']}
    assert rates[id(tr.model.rig.euler)] == pytest.approx(1e-3) and rates[id(tr.model.rig.translation)] == 1e-2
    while not tr.finished:
        tr.step()
    after = _state(tr)
    assert all(torch.equal(nets[k], after[k]) for k in nets if k.startswith(('depth_net', 'pose_net')))
    assert not np.allclose(tr.rig.as_numpy()['left'], rig['left'])
    assert tr.resolution == 2 and tr.stage_ends[-1]['resolution'] == 2  # report.json says so
    assert tr.stage_ends[-1]['lr_rotations'] == pytest.approx(1e-3)


def test_a_polish_above_what_the_samples_hold_runs_at_the_training_resolution_and_says_so(tiny_config):
    """Samples of cameras whose own images are no larger than the training size carry no second
    resolution (ingest.decode.hires_within): a polish asked for at 2x runs the 1x polish, to the
    digit, and tells the user, instead of failing or upsampling."""
    def polished(resolution: int) -> tuple[Trainer, list[str]]:
        stages = {**SHORT, 'polish': {'steps': 3, 'resolution': resolution, 'lr_extrinsics': 1e-2}}
        cfg = tiny_config(CAMS, {'stages': stages, 'checkpoint_every': 0, 'stage2_guard': False})
        tr = Trainer(cfg, ['front', 'left', 'back'], [dummy_sample(3, seed=i) for i in range(4)])
        said: list[str] = []
        tr.notify = said.append
        while not tr.finished:
            tr.step()
        return tr, said

    at_2x, said_2x = polished(2)
    at_1x, said_1x = polished(0)
    assert at_2x.resolution == 1 and at_2x.stage_ends[-1]['resolution'] == 1
    assert 'lr_rotations' not in at_2x.stage_ends[-1]  # one rate at 1x, as at_1x's
    assert all(np.array_equal(at_2x.rig.as_numpy()[n], at_1x.rig.as_numpy()[n]) for n in ('left', 'back'))
    assert [m for m in said_2x if 'resolution' in m] == [
        "polish at 1x the training resolution, not 2x: the samples hold no more (a camera's own images are "
        'smaller than that)']
    assert not [m for m in said_1x if 'resolution' in m]


def _polished(tiny_config, **polish) -> tuple[Trainer, dict[str, np.ndarray], float]:
    """A short curriculum from a spread prior with a 6-step polish (``polish``: its options), run to
    the end; the trainer, and the rig and its size when the polish began."""
    polish = {'steps': 6, 'lr_extrinsics': 2e-2, 'spatial_frames': 1, **polish}
    cfg = tiny_config(CAMS, {'stages': {**SHORT, 'polish': polish}, 'checkpoint_every': 0, 'stage2_guard': False})
    tr = Trainer(cfg, ['front', 'left', 'back'], [dummy_sample(3, seed=i) for i in range(4)], prior=_spread_prior())
    while tr.stage.name != 'polish':
        tr.step()
    start, size = tr.rig.as_numpy(), tr.rig.size()
    while not tr.finished:
        tr.step()
    return tr, start, size


def test_a_polish_with_the_scale_kept_holds_the_rigs_size_and_the_default_does_not(tiny_config):
    """Frozen depth and same-time views cannot tell a depth-scale error from a rig-scale one:
    scale kept lets the polish turn and shift the cameras but not grow or shrink the rig."""
    tr, start, size = _polished(tiny_config, scale='kept')
    moved = np.linalg.norm(tr.rig.as_numpy()['left'][:3, 3] - start['left'][:3, 3])
    assert tr.rig.size() == pytest.approx(size, rel=1e-9) and moved > 1e-3
    tr, _, size = _polished(tiny_config)  # the default: free (on ddad6 its along-track correction changes the size)
    assert abs(tr.rig.size() - size) > 1e-4


def test_a_polish_with_the_rotations_held_moves_the_positions_alone(tiny_config):
    """rotations held: the polish may shift the cameras but not turn them (on ddad6 the frozen depth's
    spatial term turned the rear cameras while it fixed the translations)."""
    from sesc_ros.config import load_config
    from sesc_ros.method.curriculum import build_curriculum
    from sesc_ros.method.errors import MethodError

    def turned_and_moved(**polish) -> tuple[float, float]:
        tr, start, _ = _polished(tiny_config, **polish)
        end, begin = tr.rig.as_numpy()['left'], start['left']
        return np.abs(end[:3, :3] - begin[:3, :3]).max(), np.linalg.norm(end[:3, 3] - begin[:3, 3])

    turned, moved = turned_and_moved(rotations='held')
    assert turned < 1e-12 and moved > 1e-3  # (the window's mean pose rounds in the last bit)
    turned, moved = turned_and_moved()  # the default: free
    assert turned > 1e-6 and moved > 1e-3
    with pytest.raises(MethodError, match='rotations'):
        build_curriculum(load_config(None, ['train.stages.polish.rotations=fixed']).train)


def test_a_stage_whose_extrinsics_stop_moving_ends_early_and_says_why(tiny_config):
    still = {'steps': 40, 'min_steps': 10, 'tol_deg': 0.5, 'tol_m': 0.5, 'lr_extrinsics': 1e-9}
    tr = _trainer(tiny_config, window=5, stages={**SHORT, 'monodepth': {'steps': 12, 'min_steps': 2, 'tol_deg': 1.0},
                                                 'extrinsics': still})
    while not tr.finished:
        tr.step()
    ends = {e['stage']: e for e in tr.stage_ends}
    assert ends['monodepth']['steps'] == 12 and not ends['monodepth']['early']  # trains no extrinsics: never "still"
    assert ends['extrinsics']['early'] and ends['extrinsics']['steps'] == 10 < ends['extrinsics']['cap'] == 40
    assert 'converged early' in ends['extrinsics']['reason']
    assert not ends['end_to_end']['early'] and 'cap of 2 steps' in ends['end_to_end']['reason']
    assert ends['polish']['steps'] == 2 and tr.global_step == 12 + 3 + 10 + 2 + 2


def test_frozen_nets_outputs_are_cached_per_sample_equal_to_the_nets_and_bounded(tiny_config):
    from sesc_ros.method.frozen_cache import FrozenNetCache
    from sesc_ros.sample import collate

    tr = _trainer(tiny_config, skip_stages=['monodepth', 'rotation'])
    model = tr.model
    model.depth_net.eval()
    model.pose_net.eval()
    cache = FrozenNetCache()
    s0, s1, s2 = tr.source[0], tr.source[1], tr.source[2]
    batch = collate([s0, s1], tr.device)
    with torch.no_grad():
        direct = model.depth_net(batch.images.flatten(0, 1)[:, 1], batch.K.flatten(0, 1)[:, 0, 0])
        poses = model.predict_poses(collate([s2, s0, s1], tr.device))
    got = cache.depth(model, [s0, s1], batch)
    assert all(torch.allclose(a, b, rtol=1e-6, atol=1e-6) for a, b in zip(got, direct, strict=True))
    again = cache.depth(model, [s1, s0], collate([s1, s0], tr.device))  # revisits: no net run
    assert cache.hits == 2 and cache.misses == 2
    assert torch.equal(again[0][:3], got[0][3:]) and torch.equal(again[0][3:], got[0][:3])
    # the ego-motion: a batch of hits and misses runs the pose net on the misses alone
    assert torch.allclose(cache.poses(model, [s0], collate([s0], tr.device)), poses[1:2], atol=1e-5)
    mixed = cache.poses(model, [s2, s0, s1], collate([s2, s0, s1], tr.device))
    assert cache.hits == 3 and cache.misses == 5
    assert torch.allclose(mixed, poses, atol=1e-5) and mixed.shape == poses.shape
    one = sum(t.numel() * t.element_size() for t in got) / 2
    small = FrozenNetCache(max_mb=1.5 * one / 1e6)  # room for one sample
    small.depth(model, [s0], collate([s0], tr.device))
    small.depth(model, [s1], collate([s1], tr.device))
    assert len(small) == 1
    # the trainer caches depth in stage 3 (depth frozen), depth and ego-motion in the polish (both
    # frozen), and empties the cache whenever a stage ends
    kinds = {}
    while not tr.finished:
        name = tr.stage.name
        tr.step()
        if tr.stage.name == name and not tr.finished:
            kinds.setdefault(name, set()).update(k for k, _ in tr.frozen._entries)
        elif not tr.finished:
            assert len(tr.frozen) == 0
    assert kinds['extrinsics'] == {'depth'} and kinds['polish'] == {'depth', 'poses'}
    assert not kinds.get('end_to_end')


def test_early_stop_averages_out_the_optimisers_noise_but_not_a_drift():
    """A stationary estimate that jitters step to step (Adam's noise: 2 mm, 0.05 deg) has stopped;
    one that still travels 5 mm per window has not. The step-to-step change says the opposite of
    the first (it was the old test: stages whose error had long stopped falling ran to their cap)."""
    from sesc_ros.method.convergence import ConvergenceMonitor
    from sesc_ros.method.curriculum import STAGES
    from sesc_ros.transforms import small_perturbation

    stage = STAGES[2]  # extrinsics: tol 0.02 deg / 2 mm
    rng = np.random.default_rng(0)
    for travel_m, converged in ((0.0, True), (0.0001, False)):  # per step
        mon = ConvergenceMonitor(50)
        for k in range(100):
            E = small_perturbation(rng, 0.05, 0.002) @ np.eye(4)
            E[0, 3] += travel_m * k
            mon.record({'cam': E}, 0.0)
        rot, trans = mon.window_change()
        assert mon.stage_converged(stage, 400) == converged, (travel_m, mon.drift())
        if converged:
            assert trans['cam'] > stage.settings.tol_m or rot['cam'] > stage.settings.tol_deg  # the old test: "moving"


def test_a_fine_tune_goes_on_while_the_pose_net_is_blind_to_the_turning(tiny_config, tmp_path, monkeypatch):
    """Stage 1 from a checkpoint gets another block while the pose net's yaw gain is below
    train.finetune_min_yaw_gain and still rising; it ends at the bound, after a block that gained
    nothing, or at its cap; a resume keeps the extended length; the last check's ego-motion is
    stage 2's (a rig that passes computes it once)."""
    from dataclasses import replace

    from sesc_ros.method import trainer as trainer_module
    from sesc_ros.method.rotation_stage import RotationStage

    _trainer(tiny_config).save_networks(tmp_path / 'nets.pt')
    monkeypatch.setattr(trainer_module, 'FINETUNE_STEPS', 2)
    computed = []
    motion_cache = RotationStage.motion_cache

    def counted(self, *args, **kwargs):
        computed.append(self.motion is None)
        return motion_cache(self, *args, **kwargs)

    monkeypatch.setattr(RotationStage, 'motion_cache', counted)

    def run(gains, turning=0.8, ckpt=None):
        told = list(gains)
        monkeypatch.setattr(RotationStage, 'turning', lambda self, ref: (told.pop(0) if len(told) > 1 else told[0],
                                                                          turning))
        computed.clear()
        tr = _trainer(tiny_config, ckpt, init_checkpoint=str(tmp_path / 'nets.pt'),
                      stages={k: v for k, v in SHORT.items() if k != 'monodepth'})
        tr.stages[0] = replace(tr.stages[0], settings=replace(tr.stages[0].settings, steps=2), extend_to=8,
                               extend_by=2)
        return tr

    def stage_1(tr):
        while tr.stage.name == 'monodepth':
            tr.step()
        return tr.stage_ends[0]

    tr = run([0.3, 0.5, 0.8])
    end = stage_1(tr)
    assert end['steps'] == 6 and tr.finetune_gains == [0.3, 0.5, 0.8]
    assert 'followed 0.30, 0.50, 0.80' in end['reason']
    tr.step()  # stage 2 fits the ego-motion of the last check: not computed again
    assert computed == [True, True, True, False]

    assert stage_1(run([0.3, 0.31]))['steps'] == 4       # the second block gained nothing
    assert stage_1(run([0.3, 0.4, 0.5, 0.6]))['steps'] == 8  # the cap
    assert stage_1(run([0.1], turning=0.05))['steps'] == 2   # straight driving: the gain says nothing

    tr = run([0.3, 0.5], ckpt=tmp_path)
    for _ in range(3):  # into the second block
        tr.step()
    tr.save_checkpoint()
    resumed = run([0.6, 0.9], ckpt=tmp_path)
    resumed.load_checkpoint(tmp_path / 'checkpoint.pt')
    assert resumed.stage.settings.steps == 4 and resumed.finetune_gains == [0.3]
    assert stage_1(resumed)['steps'] == 6 and resumed.finetune_gains == [0.3, 0.6, 0.9]


def test_the_polish_trains_the_extrinsics_alone_and_continues_a_run_finished_without_it(tiny_config, tmp_path):
    """The polish (default, 400 steps) is the extrinsics-only stage after stage 4: frozen networks,
    the spatial term, 4 samples a step; a calibration finished without it, resumed, runs just that stage."""
    import pytest

    from sesc_ros.config import TrainConfig
    from sesc_ros.method.curriculum import build_curriculum
    from sesc_ros.method.errors import MethodError

    default = build_curriculum(TrainConfig())
    assert [s.name for s in default][-2:] == ['end_to_end', 'polish'] and default[-1].settings.steps == 400
    done = _trainer(tiny_config, tmp_path, skip_stages=['polish'])
    assert [s.name for s in done.stages] == ['monodepth', 'rotation', 'extrinsics', 'end_to_end']
    done.run()
    done.save_checkpoint()
    nets = {k: v for k, v in _state(done).items() if not k.startswith('rig.')}

    more = _trainer(tiny_config, tmp_path, stages={**SHORT, 'polish': {'steps': 3}})
    assert more.stages[-1].name == 'polish' and more.stages[-1].losses == frozenset({'spatial'})
    more.load_checkpoint(tmp_path / 'checkpoint.pt')
    assert more.stage.name == 'polish' and more.global_step == done.global_step
    seen, E = more.samples_seen, more.rig.as_numpy()['left'].copy()
    more.run()
    assert more.finished and more.global_step == done.global_step + 3
    assert more.samples_seen - seen == 3 * 4  # polish draws 4 samples a step
    assert not np.array_equal(more.rig.as_numpy()['left'], E)
    # it ends at the mean pose of its steps (iterate averaging), not at the last, jittered one
    steps = [r['extrinsics']['left'] for r in more.log_rows() if r['stage'] == 'polish']
    assert len(steps) == 3 and np.allclose(more.rig.as_numpy()['left'][:3, 3], np.mean([T[:3, 3] for T in steps], 0))
    after = _state(more)
    for k, v in nets.items():
        assert torch.equal(after[k], v), k  # networks (and their BatchNorm statistics) untouched

    other = _trainer(tiny_config, tmp_path, stages={**SHORT, 'polish': {'steps': 3}}, skip_stages=['rotation'])
    with pytest.raises(MethodError, match='differ from the configured curriculum'):
        other.load_checkpoint(tmp_path / 'checkpoint.pt')


def test_stage_2_turns_the_cameras_about_their_own_centres_unless_told_to_keep_t(tiny_config):
    """Stage 2 changes rotations alone. By default each camera's centre in the reference frame
    stays where the start put it (t follows the new rotation); with stage2_keep translation, t stays
    and the centre swings about the reference."""
    def after_stage_2(keep):
        stages = {**SHORT, 'rotation': {'steps': 3, 'lr_extrinsics': 0.5}}
        cfg = tiny_config(CAMS, {'stages': stages, 'checkpoint_every': 0, 'stage2_guard': False,
                                 'stage2_keep': keep})
        prior = _spread_prior()
        tr = Trainer(cfg, ['front', 'left', 'back'], [dummy_sample(3, seed=i) for i in range(4)], prior=prior)
        while tr.stage.name != 'extrinsics':
            tr.step()
        return prior, tr.rig.as_numpy()

    def centre(T):
        return -T[:3, :3].T @ T[:3, 3]

    prior, E = after_stage_2('position')
    for n in ('left', 'back'):
        assert not np.allclose(E[n][:3, :3], prior[n][:3, :3], atol=1e-4), n  # stage 2 turned it
        assert np.allclose(centre(E[n]), centre(prior[n]), atol=1e-9), n
    prior, E = after_stage_2('translation')
    assert np.allclose(E['back'][:3, 3], prior['back'][:3, 3], atol=1e-12)
    assert not np.allclose(centre(E['back']), centre(prior['back']), atol=1e-3)


def test_stage_4_from_a_prior_trains_the_nets_faster_at_the_rigs_size_and_the_config_wins(tiny_config):
    """Every camera from a prior: stage 4 at 1e-4 with the rig's size held and the polish at 3e-3; from
    no prior the paper's 1e-5 with the size free and the polish at 1e-3; an explicit
    train.stages.end_to_end.lr_nets / scale (polish.lr_extrinsics) is kept either way."""
    from sesc_ros.config import TrainConfig, config_from_dict
    from sesc_ros.method.curriculum import (
        LR_NETS_END_TO_END,
        LR_NETS_END_TO_END_WITH_PRIOR,
        LR_POLISH_WITH_PRIOR,
        STAGES,
        build_curriculum,
    )

    def polish_rate(prior, **stages):
        train = config_from_dict({'train': {'stages': stages}}).train if stages else TrainConfig()
        return next(s for s in build_curriculum(train, prior) if s.name == 'polish').settings.lr_extrinsics

    table = next(s for s in STAGES if s.name == 'polish').settings.lr_extrinsics
    assert polish_rate(True) == LR_POLISH_WITH_PRIOR > polish_rate(False) == table
    assert polish_rate(True, polish={'lr_extrinsics': 2e-3}) == 2e-3

    def stage_4(prior, **end_to_end):
        stages = {**SHORT, 'end_to_end': {**SHORT['end_to_end'], **end_to_end}}
        cfg = tiny_config(CAMS, {'stages': stages, 'checkpoint_every': 0, 'stage2_guard': False})
        tr = Trainer(cfg, ['front', 'left', 'back'], [dummy_sample(3, seed=i) for i in range(4)], prior=prior)
        return tr, next(s for s in tr.stages if s.name == 'end_to_end')

    tr, s4 = stage_4(_spread_prior())
    assert s4.settings.lr_nets == LR_NETS_END_TO_END_WITH_PRIOR and s4.keep_scale
    while tr.stage.name != 'end_to_end':
        tr.step()
    size = tr.rig.size()
    tr.step()
    assert tr.stage.name == 'end_to_end' and tr.rig.size() == pytest.approx(size, rel=1e-9)
    tr.step()  # its end says how it ran (report.json data_used.stages)
    end = next(e for e in tr.stage_ends if e['stage'] == 'end_to_end')
    assert end['lr_nets'] == LR_NETS_END_TO_END_WITH_PRIOR and end['scale'] == 'kept'
    assert 'lr_extrinsics' in end
    assert next(s for s in tr.stages if s.name == 'polish').settings.lr_extrinsics == LR_POLISH_WITH_PRIOR
    _, s4 = stage_4(None)
    assert s4.settings.lr_nets == LR_NETS_END_TO_END and not s4.keep_scale
    partial = _spread_prior()
    del partial['back']  # one camera without a prior is a run from no prior for it
    assert not stage_4(partial)[1].keep_scale
    _, s4 = stage_4(_spread_prior(), lr_nets=3e-5, scale='free')
    assert s4.settings.lr_nets == 3e-5 and not s4.keep_scale


def test_cpu_networks_run_channels_last_with_the_plain_layouts_outputs_and_portable_weights(tiny_config):
    """Session 28's CPU speed-up (oneDNN's NHWC convolutions, Adam's fused kernel) must not change
    what the networks compute beyond float rounding, nor what a checkpoint holds."""
    trainer = _trainer(tiny_config)
    depth_net, pose_net = trainer.model.depth_net, trainer.model.pose_net
    assert depth_net.encoder.stem[0].weight.is_contiguous(memory_format=torch.channels_last)
    assert pose_net.encoder.stem[0].weight.is_contiguous(memory_format=torch.channels_last)
    plain = copy.deepcopy(depth_net).to(memory_format=torch.contiguous_format)
    assert not plain.encoder.stem[0].weight.is_contiguous(memory_format=torch.channels_last)
    image, fx = torch.rand(2, 3, 64, 64), torch.full((2,), 60.0)
    fast, ref = depth_net(image, fx), plain(image, fx)
    torch.testing.assert_close(fast, ref, rtol=1e-5, atol=1e-6)
    fast[0].sum().backward()
    ref[0].sum().backward()
    for (name, a), b in zip(depth_net.named_parameters(), plain.parameters(), strict=True):
        # (float rounding against the tensor's largest entry: BatchNorm's sums make some entries near 0)
        assert (a.grad - b.grad).abs().max() <= 2e-5 * b.grad.abs().max(), name
    # weights saved from the channels-last nets load into plain ones (a GPU run's) to the bit
    other = copy.deepcopy(plain)
    other.load_state_dict(depth_net.state_dict())
    assert all(torch.equal(v, depth_net.state_dict()[k]) for k, v in other.state_dict().items())
    # no other device is touched
    cuda_side = copy.deepcopy(plain)
    use_channels_last(torch.device('cuda'), cuda_side)
    assert not cuda_side.encoder.stem[0].weight.is_contiguous(memory_format=torch.channels_last)
    trainer.step()
    assert trainer.optimizer.defaults['fused']


def test_stage_4_can_end_on_the_mean_of_its_last_steps_weights_and_resumes_that_mean(tiny_config, tmp_path):
    """train.stages.end_to_end.average_nets=N: the networks leave stage 4 as the mean of their weights
    and BatchNorm statistics after each of its last N steps, at most its second half (the same
    trajectory until then; 1 keeps the last step's), and a checkpoint taken inside those steps resumes
    the mean where it stood."""
    # steps far apart next to the rounding; average_nets 1: the last step's weights (no mean)
    stages = {**SHORT, 'end_to_end': {'steps': 4, 'lr_nets': 1e-2, 'average_nets': 1}}
    skip = ['monodepth', 'rotation', 'extrinsics', 'polish']
    plain = _trainer(tiny_config, stages=stages, skip_stages=skip)
    nets = ('depth_net.', 'pose_net.')
    after = []
    while not plain.finished:
        plain.step()
        after.append({k: v for k, v in _state(plain).items() if k.startswith(nets) and v.is_floating_point()})
    averaged_stages = {**stages, 'end_to_end': {**stages['end_to_end'], 'average_nets': 150}}  # capped: 2
    averaged = _trainer(tiny_config, stages=averaged_stages, skip_stages=skip)
    for _ in range(3):
        averaged.step()
    averaged.save_checkpoint(tmp_path / 'inside_the_window.pt')
    averaged.step()
    assert averaged.finished
    got = _state(averaged)
    for k in after[-1]:
        assert torch.allclose(got[k], (after[-2][k] + after[-1][k]) / 2, rtol=0, atol=1e-6), k
    moved = [k for k in after[-1] if (after[-1][k] - after[-2][k]).abs().max() > 1e-3]
    assert any('running_mean' in k for k in moved) and any(k.endswith('weight') for k in moved)
    resumed = _trainer(tiny_config, stages=averaged_stages, skip_stages=skip)
    resumed.load_checkpoint(tmp_path / 'inside_the_window.pt')
    resumed.step()
    again = _state(resumed)
    assert all(torch.equal(again[k], got[k]) for k in after[-1])


def test_centre_positions_keep_the_transforms_and_a_turn_leaves_the_centre_in_place():
    """train.rig_positions=centre: the same T_cam<-ref in either parametrization, a change of the Euler
    angles turns a camera on the spot instead of swinging it about the reference, and checkpoints
    written before the option (no ``centred`` entry) read back as translations."""
    from sesc_ros.method.rig import LearnableRig

    prior = _spread_prior()
    prior['back'][:3, :3] = np.diag([-1.0, 1.0, -1.0])  # a rear camera two metres back
    rig = LearnableRig(['front', 'left', 'back'], 'front', prior=prior)
    before = rig.stacked().detach().clone()
    old_format = {k: v.clone() for k, v in rig.state_dict().items() if k != 'centred'}

    def centre(E: torch.Tensor) -> torch.Tensor:
        return -(E[:3, :3].T @ E[:3, 3])

    for on in (True, False, True):
        rig.use_centres(on)
        assert rig.is_centred == on
        assert torch.allclose(rig.stacked(), before, atol=1e-12)
        assert torch.allclose(rig.translations(), before[:, :3, 3], atol=1e-12)
    with torch.no_grad():
        rig.euler[1] += 0.01  # the rear camera turned by about half a degree
    assert torch.allclose(centre(rig.stacked()[2]), centre(before[2]), atol=1e-12)
    rig.set_translations([1], before[2, :3, 3][None])  # a translation is written as one, in either mode
    assert torch.allclose(rig.translations()[2], before[2, :3, 3], atol=1e-12)
    rig.use_centres(False)
    with torch.no_grad():
        rig.euler[1] += 0.01
    assert (centre(rig.stacked()[2]) - centre(before[2])).norm() > 0.015  # 2 m x 0.01 rad: swung 2 cm
    rig.load_state_dict(old_format)
    assert not rig.is_centred and torch.equal(rig.stacked(), before)


def test_photometric_stages_move_centres_when_told_and_a_resume_is_exact(tiny_config, tmp_path):
    full = _trainer(tiny_config, rig_positions='centre')
    modes = []
    while not full.finished:
        full.step()
        modes.append((full.stage.name if not full.finished else 'done', full.rig.is_centred))
    assert ('rotation', False) in modes and ('end_to_end', True) in modes  # stage 2 keeps translations
    assert _trainer(tiny_config).rig.is_centred is False  # the default
    first = _trainer(tiny_config, tmp_path, rig_positions='centre')
    for _ in range(8):  # inside stage 3, after its first steps in centres
        first.step()
    assert first.stage.name == 'extrinsics' and first.rig.is_centred
    first.save_checkpoint()
    resumed = _trainer(tiny_config, tmp_path, rig_positions='centre')
    resumed.load_checkpoint(tmp_path / 'checkpoint.pt')
    while not resumed.finished:
        resumed.step()
    a, b = _state(full), _state(resumed)
    for k in a:
        assert torch.equal(a[k], b[k]), k
    assert np.array_equal(full.snapshot().extrinsics['back'], resumed.snapshot().extrinsics['back'])
