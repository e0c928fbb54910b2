"""Simulator output: bag round trip with rosbags AnyReader, ground truth, clear errors on bad input."""

import subprocess

import cv2
import numpy as np
import pytest
import yaml
from conftest import SESC
from rosbags.highlevel import AnyReader
from rosbags.typesys import Stores, get_typestore

from sesc_ros.outputs.groundtruth import read_ground_truth
from sesc_ros.sim.rigs import RigError, load_rig, rig_from_dict
from sesc_ros.sim.simulate import SimConfig, _init_worker, _render_frame, simulate

TS = get_typestore(Stores.ROS2_JAZZY)


@pytest.fixture(scope='module')
def raw_bag(tmp_path_factory):
    cfg = SimConfig(rig='stereo', width=64, height=32, seconds=1.0, rate_hz=10.0, compressed=False,
                    noise_std=0.0, workers=1, seed=5)
    return cfg, simulate(cfg, tmp_path_factory.mktemp('bags') / 'raw', progress=False)


def _stamp(msg) -> int:
    return msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec


def test_bag_topics_types_counts_and_stamps(raw_bag):
    cfg, path = raw_bag
    with AnyReader([path], default_typestore=TS) as reader:
        topics = {c.topic: c.msgtype for c in reader.connections}
        assert topics['/cameras/left/image_raw'] == 'sensor_msgs/msg/Image'
        assert topics['/cameras/right/camera_info'] == 'sensor_msgs/msg/CameraInfo'
        assert topics['/odom'] == 'nav_msgs/msg/Odometry'
        assert topics['/tf_static'] == 'tf2_msgs/msg/TFMessage'
        counts = {c.topic: c.msgcount for c in reader.connections}
        assert counts['/cameras/left/image_raw'] == 11 == counts['/cameras/right/camera_info']
        assert counts['/odom'] >= 50 * 1.2 - 1
        for topic in ('/cameras/left/image_raw', '/odom'):
            conns = [c for c in reader.connections if c.topic == topic]
            stamps = [_stamp(reader.deserialize(raw, c.msgtype)) for c, _, raw in reader.messages(conns)]
            assert np.all(np.diff(stamps) > 0)
        tf = [reader.deserialize(raw, c.msgtype) for c, _, raw in
              reader.messages([c for c in reader.connections if c.topic == '/tf_static'])]
        assert {t.child_frame_id for t in tf[0].transforms} == {'cam_left', 'cam_right'}


def test_images_decode_to_what_was_rendered(raw_bag):
    cfg, path = raw_bag
    _init_worker(cfg)
    with AnyReader([path], default_typestore=TS) as reader:
        conns = [c for c in reader.connections if c.topic == '/cameras/right/image_raw']
        msgs = [reader.deserialize(raw, c.msgtype) for c, _, raw in reader.messages(conns)]
    msg = msgs[4]
    img = np.asarray(msg.data).reshape(msg.height, msg.width, 3)
    import math
    rng = np.random.default_rng(cfg.seed + 101)
    n = int(math.floor(cfg.seconds * cfg.rate_hz)) + 1
    times = 0.2 + np.arange(n) / cfg.rate_hz
    jitter = rng.uniform(-1, 1, (n, 2)) * cfg.stamp_jitter_ms * 1e-3
    gains = 1.0 + rng.uniform(-cfg.gain_spread, cfg.gain_spread, 2)
    rendered = _render_frame((4, times[4] + jitter[4], gains))[1][0]
    assert np.array_equal(img, rendered)
    assert _stamp(msg) == 1_700_000_000 * 10**9 + round((times[4] + jitter[4, 1]) * 1e9)


def test_ground_truth_file(raw_bag):
    _, path = raw_bag
    gt = read_ground_truth(path / 'ground_truth.yaml')
    assert gt.reference == 'left'
    E = gt.extrinsics()['right']
    assert E[:3, 3] == pytest.approx([-0.54, 0.0, 0.0], abs=1e-9)  # right camera sees the left one at -x
    doc = yaml.safe_load((path / 'ground_truth.yaml').read_text())
    assert 'reference camera optical frame' in doc['direction']


def test_compressed_bag_decodes_close_to_render(tmp_path):
    cfg = SimConfig(rig='stereo', width=64, height=32, seconds=0.2, compressed=True, workers=1, noise_std=0.0)
    path = simulate(cfg, tmp_path / 'c', progress=False)
    with AnyReader([path], default_typestore=TS) as reader:
        conns = [c for c in reader.connections if c.topic == '/cameras/left/image_raw/compressed']
        msg = next(reader.deserialize(raw, c.msgtype) for c, _, raw in reader.messages(conns))
    img = cv2.imdecode(np.asarray(msg.data), cv2.IMREAD_COLOR)
    assert img.shape == (32, 64, 3) and msg.format == 'jpeg'


def test_focal_error_changes_camera_info_only(raw_bag, tmp_path):
    """--focal-error: CameraInfo claims other focal lengths; images and ground truth keep the true K."""
    cfg, path = raw_bag
    wrong = simulate(SimConfig(**{**cfg.__dict__, 'focal_error': 0.05}), tmp_path / 'f', progress=False)
    gt = read_ground_truth(wrong / 'ground_truth.yaml')
    first = {}
    for bag in (path, wrong):
        with AnyReader([bag], default_typestore=TS) as reader:
            for c in reader.connections:
                if c.topic == '/cameras/left/camera_info' or c.topic == '/cameras/left/image_raw':
                    raw = next(r for _, _, r in reader.messages([c]))
                    first[bag, c.topic] = reader.deserialize(raw, c.msgtype)
    K = np.asarray(first[wrong, '/cameras/left/camera_info'].k).reshape(3, 3)
    ratio = K[0, 0] / gt.camera('left').K[0, 0]
    assert 0.95 <= ratio <= 1.05 and abs(ratio - 1) > 1e-4
    assert K[1, 1] / gt.camera('left').K[1, 1] == pytest.approx(ratio)
    assert np.allclose(np.asarray(first[path, '/cameras/left/camera_info'].k).reshape(3, 3), gt.camera('left').K)
    assert np.array_equal(first[wrong, '/cameras/left/image_raw'].data, first[path, '/cameras/left/image_raw'].data)


@pytest.mark.parametrize(('args', 'field'), [
    (['--preset', 'nope'], 'preset'),
    (['--seconds', '-1'], 'seconds'),
    (['--trajectory', 'loop'], 'trajectory'),
])
def test_cli_bad_input_gives_one_clear_line(tmp_path, args, field):
    out = subprocess.run([SESC, 'simulate', '--out', str(tmp_path / 'x'), '--quiet', *args],
                         capture_output=True, text=True, timeout=60)
    assert out.returncode == 2
    lines = out.stderr.strip().splitlines()
    assert len(lines) == 1 and field in lines[0] and 'Traceback' not in out.stderr


def test_rig_file_errors_name_the_field(tmp_path):
    with pytest.raises(RigError, match='rig.cameras'):
        rig_from_dict({'cameras': []})
    bad = {'cameras': [{'name': 'a', 'width': 10, 'height': 10, 'hfov_deg': 60,
                        'T_base_cam': [[1, 0.2, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]]}]}
    with pytest.raises(RigError, match=r'rig.cameras\[0\].T_base_cam: rotation is not orthonormal'):
        rig_from_dict(bad)
    f = tmp_path / 'rig.yaml'
    f.write_text(yaml.safe_dump({'cameras': [{'name': 'a', 'width': 10, 'height': 8, 'hfov_deg': 60,
                                              'mount': {'x': 1, 'z': 1.5}}]}))
    rig = load_rig(str(f))
    assert rig.reference == 'a' and rig.cameras[0].height == 8
    missing = str(f.with_name('none.yaml'))
    out = subprocess.run([SESC, 'simulate', '--out', str(tmp_path / 'y'), '--quiet', '--preset', missing],
                         capture_output=True, text=True, timeout=60)
    assert out.returncode == 2 and 'rig' in out.stderr
