"""A rig frame's images captured at different stamps: the motion a camera makes between them
(method/capture_times.py) against the exact motion of a turning vehicle."""

import math

import numpy as np
import pytest
import torch

from sesc_ros.method.capture_times import capture_motion, fraction_of_motion

SPEED, YAW_RATE = 10.0, 0.3  # m/s, rad/s: 1.7 deg a 0.1 s frame
BASE_FROM_CAM = np.array([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])  # optical axis forward


def world_from_camera(t: float, mount: np.ndarray) -> np.ndarray:
    """A camera at ``mount`` (vehicle frame) on a vehicle driving an arc, at time ``t``."""
    yaw = YAW_RATE * t
    R = np.array([[math.cos(yaw), -math.sin(yaw), 0.0], [math.sin(yaw), math.cos(yaw), 0.0], [0.0, 0.0, 1.0]])
    T = np.eye(4)
    T[:3, :3] = R @ BASE_FROM_CAM
    T[:3, 3] = [SPEED / YAW_RATE * math.sin(yaw), SPEED / YAW_RATE * (1 - math.cos(yaw)), 0.0]
    T[:3, 3] += R @ mount
    return T


def test_each_source_moves_to_its_own_stamp_exactly_on_an_arc():
    mounts = [np.array([1.5, 0.3, 1.6]), np.array([1.5, -0.4, 1.6]), np.array([-1.0, 0.0, 1.8])]
    # camera 1 captures 4 ms after camera 0, camera 2 3 ms before it; frame intervals uneven
    stamps = np.array([[0.0, 0.1, 0.2], [0.0042, 0.104, 0.2038], [-0.0031, 0.097, 0.1969]])
    poses = np.zeros((1, 3, 2, 4, 4))
    for i, m in enumerate(mounts):
        for j, k in enumerate((0, 2)):  # T_{t-1 <- t}, T_{t+1 <- t}
            poses[0, i, j] = np.linalg.inv(world_from_camera(stamps[i, k], m)) @ world_from_camera(stamps[i, 1], m)
    pairs = [(0, 1), (1, 0), (0, 2), (2, 1)]
    targets, sources = (torch.tensor(v) for v in zip(*pairs, strict=True))
    M = capture_motion(torch.from_numpy(poses).float(), torch.from_numpy(stamps[None]).float(), targets, sources)
    for p, (c, n) in enumerate(pairs):
        true = np.linalg.inv(world_from_camera(stamps[n, 1], mounts[n])) @ world_from_camera(stamps[c, 1], mounts[n])
        assert np.abs(M[0, p].double().numpy() - true).max() < 1e-6, (c, n)
        gap = stamps[n, 1] - stamps[c, 1]
        assert np.linalg.norm(true[:3, 3]) == pytest.approx(abs(gap) * SPEED, rel=0.05)  # centimetres, not noise


def test_identical_stamps_give_the_identity_exactly():
    g = torch.Generator().manual_seed(0)
    poses = torch.eye(4).repeat(2, 3, 2, 1, 1)
    poses[..., :3, 3] = torch.randn(2, 3, 2, 3, generator=g)
    times = torch.tensor([-0.1, 0.0, 0.1]).repeat(2, 3, 1)
    M = capture_motion(poses, times, torch.tensor([0, 1, 2]), torch.tensor([1, 2, 0]))
    assert torch.equal(M, torch.eye(4).expand_as(M))


def test_a_fraction_of_a_motion_composes_to_the_whole():
    T = torch.from_numpy(np.linalg.inv(world_from_camera(0.1, np.zeros(3))) @ world_from_camera(0.0, np.zeros(3)))
    half = fraction_of_motion(T, torch.tensor(0.5, dtype=T.dtype))
    assert torch.allclose(half @ half, T, atol=1e-12)
    assert torch.allclose(fraction_of_motion(T, torch.tensor(1.0, dtype=T.dtype)), T, atol=1e-12)
