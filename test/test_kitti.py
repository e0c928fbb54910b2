"""KITTI raw converter on the real frames in ../shared/data/kitti_tiny."""

import numpy as np
import pytest
from conftest import SHARED_DATA

from sesc_ros.config import load_config
from sesc_ros.datasets.kitti import convert_kitti
from sesc_ros.ingest.bag_source import open_bag, replay, resolve_cameras
from sesc_ros.outputs.groundtruth import read_ground_truth

DRIVE = SHARED_DATA / 'kitti_tiny' / '2011_09_26' / '2011_09_26_drive_0023_sync'
pytestmark = pytest.mark.skipif(not DRIVE.exists(), reason='shared KITTI data not present')


@pytest.fixture(scope='module')
def kitti_bag(tmp_path_factory):
    return convert_kitti(DRIVE, tmp_path_factory.mktemp('kitti') / 'drive_0023')


def test_stereo_baseline_matches_the_rectified_projections(kitti_bag):
    calib = {}
    for line in (DRIVE.parent / 'calib_cam_to_cam.txt').read_text().splitlines():
        k, _, v = line.partition(':')
        if k.startswith('P_rect_0'):
            calib[k] = np.array(v.split(), float).reshape(3, 4)
    fx = calib['P_rect_02'][0, 0]
    baseline = (calib['P_rect_02'][0, 3] - calib['P_rect_03'][0, 3]) / fx  # about 0.54 m
    E = read_ground_truth(kitti_bag / 'ground_truth.yaml').extrinsics()['image_03']
    assert np.allclose(E[:3, :3], np.eye(3), atol=1e-9)  # rectified pair: identity rotation
    assert E[0, 3] == pytest.approx(-baseline, abs=3e-3)
    assert 0.52 < np.linalg.norm(E[:3, 3]) < 0.55


def test_prior_odometry_and_samples_from_the_converted_bag(kitti_bag):
    cfg = load_config(None, ['model.height=96', 'model.width=320', 'ingest.max_gap_factor=3.0'])
    samples = []
    with open_bag(kitti_bag) as reader:
        cams = resolve_cameras(reader, cfg)
        assert cams.reference == 'image_02' and [c.name for c in cams.cameras] == ['image_02', 'image_03']
        prior = cams.prior_extrinsics()
        gt = read_ground_truth(kitti_bag / 'ground_truth.yaml').extrinsics()
        assert np.allclose(prior['image_03'], gt['image_03'], atol=1e-7)  # via /tf_static quaternions
        odom = [c for c in reader.connections if c.topic == '/odom']
        speeds = [reader.deserialize(raw, c.msgtype).twist.twist.linear.x for c, _, raw in reader.messages(odom)]
        stats = replay(reader, cfg, cams, samples.append)
    vf = [float((DRIVE / 'oxts' / 'data' / f'{i:010d}.txt').read_text().split()[8]) for i in range(7)]
    assert np.allclose(speeds, vf) and all(8.6 < v < 9.0 for v in speeds)
    assert stats.rig_frames == 7 and len(samples) == 5
    s = samples[0]
    assert s.images.shape == (2, 3, 96, 320, 3)
    assert s.K[0, 0, 0] == pytest.approx(721.5377 * 320 / 1242, rel=1e-6)
    assert s.dist[0, 0] == pytest.approx(np.mean(vf[:2]) * 0.1037, rel=0.05)  # |v| dt from the stamps


def _attitude(values: np.ndarray) -> np.ndarray:
    """OXTS roll, pitch, yaw -> R_world<-imu (KITTI's convention: Rz(yaw) Ry(pitch) Rx(roll))."""
    r, p, y = values[3:6]
    Rx = np.array([[1, 0, 0], [0, np.cos(r), -np.sin(r)], [0, np.sin(r), np.cos(r)]])
    Ry = np.array([[np.cos(p), 0, np.sin(p)], [0, 1, 0], [-np.sin(p), 0, np.cos(p)]])
    Rz = np.array([[np.cos(y), -np.sin(y), 0], [np.sin(y), np.cos(y), 0], [0, 0, 1]])
    return Rz @ Ry @ Rx


def test_turn_per_frame_matches_the_real_imu_attitude(kitti_bag):
    """The angle a camera turns between frames (the pose net's rotation with rotation_from_odometry)
    integrated from the OXTS angular rates, roll and pitch included, against the change of the
    OXTS attitude: on this near-straight real drive roll and pitch are as large as the yaw."""
    cfg = load_config(None, ['model.height=96', 'model.width=320', 'ingest.max_gap_factor=3.0'])
    samples = []
    with open_bag(kitti_bag) as reader:
        replay(reader, cfg, resolve_cameras(reader, cfg), samples.append)
    oxts = [np.array((DRIVE / 'oxts' / 'data' / f'{i:010d}.txt').read_text().split(), float) for i in range(7)]
    R = [_attitude(v) for v in oxts]
    dt = 0.1037
    err_all, err_yaw = [], []
    for i, s in enumerate(samples):  # sample i: frames i, i+1, i+2
        for k in range(2):
            a, b = i + k, i + k + 1
            dR = R[a].T @ R[b]
            attitude = np.degrees(np.arccos(np.clip((np.trace(dR) - 1) / 2, -1, 1)))
            yaw_only = np.degrees(abs(oxts[a][22] + oxts[b][22]) / 2 * dt)
            err_all.append(abs(np.degrees(s.turn[0, k]) - attitude))
            err_yaw.append(abs(yaw_only - attitude))
    # the rates come at the frame rate only (10 Hz), so the integral is coarse: within 0.06 deg
    assert max(err_all) < 0.06, err_all
    assert np.mean(err_all) < 0.7 * np.mean(err_yaw), (err_all, err_yaw)
