"""sesc bench scale / alongtrack on a small simulated drive: the true ego-motion puts the temporal
loss's minimum at the true depth scale, and true depth and motion put every extrinsic term's
minimum at the true position along the direction of travel (simulator, warps and losses agree), so
a shifted minimum under the trained networks is the networks' doing."""

import pytest

from sesc_ros.bench.alongtrack import bench_alongtrack
from sesc_ros.bench.scale import bench_scale
from sesc_ros.config import config_from_dict
from sesc_ros.sim.simulate import SimConfig, simulate


@pytest.fixture(scope='module')
def drive(tmp_path_factory):
    cfg = SimConfig(rig='stereo', width=192, height=64, seconds=2.0, seed=3, workers=1, depth=True)
    return simulate(cfg, tmp_path_factory.mktemp('scale') / 'drive', progress=False)


def test_true_ego_motion_puts_the_depth_scale_at_one(drive):
    cfg = config_from_dict({'model': {'height': 64, 'width': 192}})  # cameras from the bag's /tf_static
    result = bench_scale(str(drive), cfg, every=1)
    assert result['best_depth_scale (true ego-motion)'] == pytest.approx(1.0, abs=0.02)
    assert set(result['cameras']) == {'left', 'right'}
    assert all(c['true_rotation_deg_per_frame'] > 0.1 for c in result['cameras'].values())  # the drive turns


def test_true_depth_and_motion_put_the_along_track_minimum_at_the_true_position(drive):
    cfg = config_from_dict({'model': {'height': 64, 'width': 192}})
    result = bench_alongtrack(str(drive), cfg, every=2)
    right = result['cameras']['right']
    for key in ('true rotations; spatial (t); true depth, true motion',
                'true rotations; spatial + spatio-temporal; true depth, true motion',
                'true rotations; pose consistency; true motion'):
        assert abs(right[key]['min_shift_m']) < 0.01, (key, right[key])
    assert set(result['cameras']) == {'right'}  # the reference camera is not scanned
    curve = right['true rotations; spatial (t); true depth, true motion']['loss']
    assert curve[0] > curve[len(curve) // 2] < curve[-1]  # a minimum, not the edge of a flat curve


def test_the_polishs_depth_scale_takes_a_short_depth_to_the_velocitys_scale(drive):
    """train.stages.polish.depth_scale camera: under metric ego-motion the temporal term moves each
    camera's learned scale until a frozen depth 6 % short is metric again (the spatial term then sets
    the baselines at that scale)."""
    import torch

    from sesc_ros.bench.scale import simulated_truth
    from sesc_ros.method.model import Forward

    cfg = config_from_dict({'model': {'height': 64, 'width': 192}})
    truth = simulated_truth(str(drive), cfg, every=1)
    model, batch = truth.trainer.model, truth.batch
    model.scale_depth = True
    short = Forward([truth.true_depth.flatten(0, 1) * 0.94], truth.true_motion)
    opt = torch.optim.Adam([model.depth_log_scale], lr=0.01)
    for _ in range(100):
        opt.zero_grad()
        model.losses(batch, short, frozenset({'temporal'}))['temporal'].backward()
        opt.step()
    scales = model.depth_scales()
    assert set(scales) == {'left', 'right'}
    for name, s in scales.items():
        assert s * 0.94 == pytest.approx(1.0, abs=0.02), (name, s)


def test_depth_median_ratios_are_per_camera_and_skip_the_pixels_without_a_true_depth():
    import torch

    from sesc_ros.bench.scale import depth_median_ratios

    g = torch.Generator().manual_seed(0)
    true = 1.0 + 50.0 * torch.rand(2, 3, 1, 8, 10, generator=g)
    true[..., :3, :] = 1000.0  # the simulator's fill where a ray meets nothing
    scale = torch.tensor([0.97, 1.0, 1.03]).view(1, 3, 1, 1, 1)
    pred = true * scale
    pred[..., :3, :] = 0.5  # whatever the net says about the sky must not count
    assert torch.allclose(depth_median_ratios(pred, true), scale.flatten(), atol=1e-6)


@pytest.fixture(scope='module')
def late_drive(tmp_path_factory):
    """The same drive with the right camera capturing (and stamping) every frame 5 ms after the left."""
    cfg = SimConfig(rig='stereo', width=192, height=64, seconds=2.0, seed=3, workers=1, depth=True,
                    stamp_jitter_ms=0.0, stamp_offset_ms={'right': 5.0})
    return simulate(cfg, tmp_path_factory.mktemp('late') / 'drive', progress=False)


def test_a_camera_captured_later_is_placed_at_its_own_stamp(late_drive):
    """5 ms at about 10 m/s is 5 cm along the direction of travel: at the reference's instant alone
    (train.capture_times false) every spatial term puts the late camera that far ahead; with each
    image at its own stamp the minimum is back at the true position."""
    import numpy as np

    speed = np.loadtxt(late_drive / 'trajectory.csv', delimiter=',', skiprows=1)[:, 4].mean()
    keys = ('true rotations; spatial (t); true depth, true motion',
            'true rotations; spatial + spatio-temporal; true depth, true motion')
    for on in (True, False):
        cfg = config_from_dict({'model': {'height': 64, 'width': 192}, 'train': {'capture_times': on}})
        right = bench_alongtrack(str(late_drive), cfg, every=2)['cameras']['right']
        for key in keys:
            shift = right[key]['min_shift_m']
            if on:
                assert abs(shift) < 0.01, (key, shift)
            else:
                assert shift == pytest.approx(speed * 0.005, rel=0.3), (key, shift, speed)
