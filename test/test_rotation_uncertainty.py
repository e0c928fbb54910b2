"""Stage 2's rotation uncertainty: large about an axis the driving does not excite, small where it
does, and honest (the true error lies within 2 sigma) for white ego-motion noise."""

import math

import torch

from sesc_ros.method.geometry import axis_angle_to_matrix, make_transform
from sesc_ros.method.losses.pose_consistency import eliminate_translation
from sesc_ros.method.rotation_uncertainty import (
    AXES,
    normal_equations,
    residual_jacobian,
    rotation_information,
    rotation_std_floor_deg,
    undetermined,
)


def _drive(turning: bool, seed: int, n: int = 300, rot_noise_deg: float = 0.03, trans_noise_m: float = 0.003):
    """Ego-motion (n, 2, 1, 4, 4) of a reference camera and a second camera 1 m to its side, 30 deg
    yawed; the reference drives 1 m per frame forward (optical z), turning about its y axis (and
    pitching slightly over bumps) or straight. Gaussian noise on every predicted motion."""
    g = torch.Generator().manual_seed(seed)
    E = make_transform(axis_angle_to_matrix(torch.tensor([0.02, math.radians(30.0), -0.01], dtype=torch.float64)),
                       torch.tensor([-1.0, 0.05, 0.2], dtype=torch.float64))
    yaw = (torch.rand(n, generator=g, dtype=torch.float64) - 0.5) * (math.radians(6.0) if turning else 0.0)
    pitch = (torch.rand(n, generator=g, dtype=torch.float64) - 0.5) * (math.radians(1.0) if turning else 0.0)
    aa = torch.stack([pitch, yaw, torch.zeros(n, dtype=torch.float64)], -1)
    t = torch.tensor([0.0, 0.0, 1.0], dtype=torch.float64).expand(n, 3)
    P_ref = make_transform(axis_angle_to_matrix(aa), t)
    P_cam = E @ P_ref @ torch.linalg.inv(E)

    def noisy(P):
        dR = axis_angle_to_matrix(torch.randn(n, 3, generator=g, dtype=torch.float64) * math.radians(rot_noise_deg))
        dt = torch.randn(n, 3, generator=g, dtype=torch.float64) * trans_noise_m
        return make_transform(dR @ P[:, :3, :3], P[:, :3, 3] + dt)

    P = torch.stack([noisy(P_ref), noisy(P_cam)], 1)[:, :, None]  # (n, 2 cameras, 1 context, 4, 4)
    return E, P


def _rt(E, P):
    R = torch.stack([torch.eye(3, dtype=torch.float64), E[:3, :3]])
    return R, eliminate_translation(R, P, 0, torch.stack([torch.zeros(3, dtype=torch.float64), E[:3, 3]]))


def _std(E, P):
    return rotation_std_floor_deg(*_rt(E, P), P, 0)[1]


def _information(E, P):
    return rotation_information(*_rt(E, P), P, 0)[1]


def test_straight_driving_leaves_the_rotation_about_the_travel_direction_undetermined():
    straight = _std(*_drive(False, 0))
    turning = _std(*_drive(True, 0))
    assert set(straight) == set(AXES)
    assert max(turning.values()) < 0.15, turning  # 300 turning frames pin every axis
    assert straight['roll'] > 20 * turning['roll'], (straight, turning)
    assert undetermined(_information(*_drive(False, 0))) == ['roll']
    assert not undetermined(_information(*_drive(True, 0)))


def test_true_error_of_the_gauss_newton_fit_lies_within_two_sigma():
    """One Gauss-Newton step from the truth on noisy data is the fit a perfect stage 2 would
    reach; its error should lie within 2 reported sigma in about 95 % of drives."""
    inside, total = 0, 0
    for seed in range(40):
        E, P = _drive(True, seed)
        R = E[:3, :3]
        t = eliminate_translation(torch.stack([torch.eye(3, dtype=torch.float64), R]), P, 0,
                                  torch.stack([torch.zeros(3, dtype=torch.float64), E[:3, 3]]))[1]
        r0, J = residual_jacobian(R, P[:, 1], P[:, 0], t)
        # the simulated noise, known here: two noisy motions enter each residual
        w = torch.tensor([1 / (2 * math.radians(0.03) ** 2)] * 3 + [1 / (2 * 0.003**2)] * 3, dtype=torch.float64)
        H, g = normal_equations(r0, J, w)
        delta = -torch.linalg.solve(H, g)                  # the fit's error in each axis [rad]
        std = _std(E, P)
        for a, err in zip(AXES, delta, strict=True):
            total += 1
            inside += abs(math.degrees(float(err))) <= 2 * std[a]
    assert inside / total >= 0.88, inside / total
