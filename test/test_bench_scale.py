"""sesc bench scale on a small simulated drive: the true ego-motion puts the temporal loss's minimum
at the true depth scale (simulator, warps and loss agree on metric scale), so a shifted minimum
under the pose net's ego-motion is the net's doing."""

import pytest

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
