"""Velocity scaling at estimated lever arms (method/lever_arms.py, train.levers_from_estimate): the
distances a camera travels from the vehicle's motion and the camera's position, as ingest computes
them from a known mounting, and the trainer's switch to them after stage 2 on a rig without a prior."""

import numpy as np
import torch
from conftest import dummy_sample

from sesc_ros.ingest.pipeline import VelocityBuffer
from sesc_ros.method.lever_arms import lever_distances, levers_from_rig
from sesc_ros.method.rig_layout import OPTICAL_IN_BASE
from sesc_ros.method.trainer import Trainer
from sesc_ros.sample import collate
from sesc_ros.transforms import rotation_matrix


def _turning_buffer() -> VelocityBuffer:
    """8-10 m/s with a yaw rate swinging +-0.3 rad/s and some roll / pitch, at 100 Hz."""
    buf = VelocityBuffer()
    for k in range(300):
        buf.add(k * 10_000_000, 8.0 + 0.01 * k, 0.3 * np.sin(k / 30), (0.02, -0.01))
    return buf


def test_lever_distances_are_what_ingest_computes_at_the_same_lever_arms():
    """From a sample's stored motion, any lever arm gives the distance ingest would have given with
    that mounting; a camera on the left travels less in a left turn, one on the right more."""
    buf = _turning_buffer()
    a = np.array([100_000_000, 400_000_000, 2_000_000_000])
    b = np.array([200_000_000, 520_000_000, 2_100_000_000])
    for lever in ([-1.0, 1.0, 1.7], [2.6, 0.0, 1.8], [-1.6, -1.0, 1.8]):
        want, _, motion = buf.travel(a, b, [np.array(lever)] * 3)
        levers = torch.tensor([lever] * 3, dtype=torch.float64)
        got = lever_distances(torch.from_numpy(motion)[None, :, None], levers)
        assert np.allclose(got[0, :, 0].numpy(), want, rtol=1e-12)
    vehicle, _, motion = buf.travel(a, b, [None] * 3)
    first = torch.from_numpy(motion)[None, :1, None]
    at = {y: lever_distances(first, torch.tensor([[0.0, y, 0.0]], dtype=torch.float64)) for y in (1.0, 0.0, -1.0)}
    assert np.isclose(float(at[0.0][0, 0, 0]), vehicle[0]) and buf.at(150_000_000)[1] > 0.1   # a left turn
    assert float(at[1.0][0, 0, 0]) < vehicle[0] - 0.01 < vehicle[0] + 0.01 < float(at[-1.0][0, 0, 0])


def test_levers_from_rig_put_each_camera_at_its_position_relative_to_the_reference():
    """The estimate's camera centres, rotated from the reference camera's frame into the vehicle's:
    a camera 1 m left of and 3.6 m behind the reference, facing back-left, is there."""
    p = np.array([-3.6, 1.0, -0.1])                      # in the vehicle frame, from the reference
    R_cam = rotation_matrix(np.array([0.0, np.radians(128.0), 0.0]))
    c = OPTICAL_IN_BASE @ p                               # its centre in the reference camera's frame
    R = torch.from_numpy(np.stack([np.eye(3), R_cam]))
    t = torch.from_numpy(np.stack([np.zeros(3), -R_cam @ c]))
    L = levers_from_rig(R, t, torch.from_numpy(OPTICAL_IN_BASE))
    assert np.allclose(L.numpy(), [np.zeros(3), p], atol=1e-12)


def _no_prior_trainer(tiny_config, tmp_path) -> Trainer:
    cfg = tiny_config([{'name': 'front'}, {'name': 'left'}],
                      {'skip_stages': ['monodepth', 'rotation', 'end_to_end', 'polish'], 'checkpoint_every': 0,
                       'uncertainty_samples': 0})
    samples = []
    for k in range(2):
        s = dummy_sample(2, seed=k)
        s.motion = np.zeros((2, 2, 4), np.float32)
        s.motion[..., 0] = 0.9                             # 0.9 m forward per frame interval
        s.motion[..., 3] = 0.02                            # turning 1.1 deg per frame to the left
        samples.append(s)
    return Trainer(cfg, ['front', 'left'], samples, checkpoint_dir=tmp_path)


def test_after_stage_2_the_velocity_scaling_follows_the_estimated_positions(tiny_config, tmp_path):
    """A camera without a prior: its translation is scaled to the vehicle's distance and the
    pose-consistency translation term is off until its position is estimated; then its distance
    is the one at that position, updated as the estimate moves, and the term is on. A resume keeps it."""
    tr = _no_prior_trainer(tiny_config, tmp_path)
    assert tr.unplaced == ['left'] and tr.model.pose_trans_weight == 0.0 and tr.model.levers is None
    batch = collate(tr.source[:1], torch.device('cpu'))
    with torch.no_grad():
        before = tr.model.predict_poses(batch)[..., :3, 3].norm(dim=-1)
    assert torch.allclose(before, batch.dist, atol=1e-5), (before - batch.dist).abs().max()  # the ingested 0.9 m
    with torch.no_grad():  # the estimate puts the left camera 1 m to the reference's left
        tr.rig.translation[0] = torch.tensor([1.0, 0.0, 0.0], dtype=torch.float64)
    tr.follow_levers(OPTICAL_IN_BASE)
    assert tr.model.pose_trans_weight == tr.cfg.train.pose_trans_weight
    assert np.allclose(tr.model.levers.numpy(), [[0, 0, 0], [0, 1.0, 0]], atol=1e-6)
    with torch.no_grad():
        after = tr.model.predict_poses(batch)[..., :3, 3].norm(dim=-1)
    assert torch.allclose(after[0, 0], before[0, 0]) and float(after[0, 1, 1]) < 0.9 - 0.015  # it travels less
    want = lever_distances(batch.motion, tr.model.levers).float()
    assert torch.allclose(after, want, atol=1e-5), (after, want)
    with torch.no_grad():  # the estimate moves the camera to 1.5 m; the next step scales at 1.5 m
        tr.rig.translation[0] = torch.tensor([1.5, 0.0, 0.0], dtype=torch.float64)
    tr.step()
    assert np.allclose(tr.model.levers.numpy(), [[0, 0, 0], [0, 1.5, 0]], atol=1e-6)
    tr.save_checkpoint()
    again = _no_prior_trainer(tiny_config, tmp_path)
    again.load_checkpoint(tmp_path / 'checkpoint.pt')
    assert again.model.pose_trans_weight == tr.cfg.train.pose_trans_weight
    with torch.no_grad():  # at the saved estimate, which the step moved
        saved = levers_from_rig(tr.rig.rotations(), tr.rig.translations(), torch.from_numpy(OPTICAL_IN_BASE))
    assert torch.allclose(again.model.levers, saved.float())
