"""SESC conventions with ground truth: pose consistency, geodesic, rotation recovery from exact motion."""

import math

import numpy as np
import pytest
import torch
from conftest import dummy_sample

from sesc_ros.method.geometry import (
    axis_angle_to_matrix,
    euler_to_matrix,
    geodesic_angle,
    invert_transform,
    matrix_to_axis_angle,
    matrix_to_euler,
    source_visibility,
    warp_grid,
)
from sesc_ros.method.losses.pose_consistency import ego_motion_in_reference, pose_consistency_loss, yaw_gain
from sesc_ros.method.trainer import Trainer
from sesc_ros.sim.ground_truth_motion import camera_motion
from sesc_ros.sim.rigs import ddad6
from sesc_ros.sim.trajectory import make_trajectory


def test_euler_and_axis_angle_round_trip():
    g = torch.Generator().manual_seed(0)
    e = (torch.rand(64, 3, generator=g, dtype=torch.float64) - 0.5) * torch.tensor([6.0, 3.0, 6.0], dtype=torch.float64)
    R = euler_to_matrix(e)
    assert torch.allclose(euler_to_matrix(matrix_to_euler(R)), R, atol=1e-12)
    assert torch.allclose(R @ R.transpose(-1, -2), torch.eye(3, dtype=torch.float64).expand_as(R), atol=1e-12)
    v = torch.randn(64, 3, generator=g, dtype=torch.float64)
    v = v / v.norm(dim=-1, keepdim=True) * torch.rand(64, 1, generator=g, dtype=torch.float64) * 3.1
    assert torch.allclose(matrix_to_axis_angle(axis_angle_to_matrix(v)), v, atol=1e-9)
    near_pi = torch.tensor([[0.0, math.pi, 0.0]], dtype=torch.float64)
    assert torch.allclose(axis_angle_to_matrix(matrix_to_axis_angle(axis_angle_to_matrix(near_pi))),
                          axis_angle_to_matrix(near_pi), atol=1e-9)


def test_euler_convention_is_rx_ry_rz():
    e = torch.tensor([0.3, -0.2, 0.1], dtype=torch.float64)
    c, s = torch.cos, torch.sin
    Rx = torch.tensor([[1, 0, 0], [0, c(e[0]), -s(e[0])], [0, s(e[0]), c(e[0])]], dtype=torch.float64)
    Ry = torch.tensor([[c(e[1]), 0, s(e[1])], [0, 1, 0], [-s(e[1]), 0, c(e[1])]], dtype=torch.float64)
    Rz = torch.tensor([[c(e[2]), -s(e[2]), 0], [s(e[2]), c(e[2]), 0], [0, 0, 1]], dtype=torch.float64)
    assert torch.allclose(euler_to_matrix(e), Rx @ Ry @ Rz)
    # the backward init (pi, 0, pi) is a 180 deg turn about the camera's y axis
    assert torch.allclose(euler_to_matrix(torch.tensor([math.pi, 0.0, math.pi], dtype=torch.float64)),
                          torch.diag(torch.tensor([-1.0, 1.0, -1.0], dtype=torch.float64)), atol=1e-12)


@pytest.mark.parametrize('theta', [1e-4, 0.3, math.pi - 1e-4])
def test_geodesic_value_and_gradient(theta):
    a = torch.tensor(theta, dtype=torch.float64, requires_grad=True)
    R = euler_to_matrix(torch.stack([a * 0, a * 0, a]))
    ang = geodesic_angle(R, torch.eye(3, dtype=torch.float64))
    ang.backward()
    assert ang.item() == pytest.approx(theta, rel=1e-6, abs=1e-9)
    assert a.grad.item() == pytest.approx(1.0, abs=1e-3)


def test_geodesic_is_finite_at_zero_and_pi():
    for theta in (0.0, math.pi):
        a = torch.tensor(theta, dtype=torch.float64, requires_grad=True)
        ang = geodesic_angle(euler_to_matrix(torch.stack([a * 0, a, a * 0])), torch.eye(3, dtype=torch.float64))
        ang.backward()
        assert torch.isfinite(ang) and torch.isfinite(a.grad)


def _exact_motion(rig, seconds=12.0, n=24, seed=2, with_yaw=False):
    """(B, N, 2, 4, 4) true ego-motion; with_yaw: also (B, 2) the vehicle's yaw turned to t -/+ 0.1 s."""
    traj = make_trajectory('urban', seconds + 1, seed=seed)
    times = np.linspace(0.5, seconds, n)
    P = np.stack([camera_motion(rig, traj, t, 0.1) for t in times])
    if not with_yaw:
        return P

    def heading(t):
        T = traj.pose(t)
        return math.atan2(T[1, 0], T[0, 0])
    yaw = np.array([[heading(t - 0.1) - heading(t), heading(t + 0.1) - heading(t)] for t in times])
    return P, yaw


def test_true_extrinsics_make_all_ego_motions_agree():
    rig = ddad6()
    E = torch.from_numpy(np.stack([rig.extrinsics()[c.name] for c in rig.cameras]))
    P = torch.from_numpy(_exact_motion(rig, n=6))
    C = ego_motion_in_reference(E[None, :, None], P)
    assert torch.allclose(C, C[:, :1].expand_as(C), atol=1e-9)
    loss, parts = pose_consistency_loss(E, P, 0)
    assert parts['pc_trans'].item() < 1e-12
    # the geodesic's floor is acos(1 - eps) = 1.4e-6 rad per term (5 cameras x 2 contexts)
    assert parts['pc_rot'].item() < 10 * 1.5e-6
    # and a wrong extrinsic is penalised
    E_bad = E.clone()
    E_bad[2, :3, :3] = euler_to_matrix(torch.tensor([0.0, 0.05, 0.0], dtype=torch.float64)) @ E_bad[2, :3, :3]
    assert pose_consistency_loss(E_bad, P, 0)[0].item() > 1e-5


def test_stage2_recovers_rotations_from_exact_motion(tiny_config):
    """The trainer's stage 2 (pose consistency, SGD 0.1, from zero / (pi, 0, pi)) fed exact
    ego-motion recovers every rotation, the backward cameras included, to < 0.1 deg."""
    rig = ddad6()
    names = [c.name for c in rig.cameras]
    cfg = tiny_config([{'name': c.name, 'backward': c.facing_backward} for c in rig.cameras],
                      {'skip_stages': ['monodepth', 'extrinsics', 'end_to_end', 'polish']})
    trainer = Trainer(cfg, names, [dummy_sample(len(names))])
    trainer.stage2.motion = torch.from_numpy(_exact_motion(rig, seconds=16.0, n=48))
    start = trainer.rig.as_numpy()
    assert math.degrees(geodesic_angle(torch.from_numpy(start['back'][:3, :3]),
                                       torch.from_numpy(rig.extrinsics()['back'][:3, :3]))) < 10  # (pi, 0, pi) init
    trainer.run()
    gt, est = rig.extrinsics(), trainer.rig.as_numpy()
    for n in names[1:]:
        R_err = math.degrees(geodesic_angle(torch.from_numpy(est[n][:3, :3]), torch.from_numpy(gt[n][:3, :3])))
        assert R_err < 0.1, (n, R_err)
    # the guard accepts a fit that explains the ego-motion
    assert not any(v['kept_start'] for v in trainer.rotation_fit.values()), trainer.rotation_fit
    assert max(v['rotation_residual_ratio'] for v in trainer.rotation_fit.values()) < 0.01


def test_stage2_keeps_the_start_when_ego_motion_fits_no_rigid_rig(tiny_config):
    """Ego-motion that is noise: the fitted rotations would still lower the loss, but the directions
    of travel cannot be brought together by any rigid rig, so every camera keeps its start."""
    rig = ddad6()
    names = [c.name for c in rig.cameras]
    cfg = tiny_config([{'name': c.name, 'backward': c.facing_backward} for c in rig.cameras],
                      {'skip_stages': ['monodepth', 'extrinsics', 'end_to_end', 'polish'],
                       'stages': {'rotation': {'steps': 150}}})  # the verdict, not convergence
    trainer = Trainer(cfg, names, [dummy_sample(len(names))], prior=rig.extrinsics())
    P = _exact_motion(rig, seconds=16.0, n=48)
    gen = torch.Generator().manual_seed(0)
    noisy = torch.from_numpy(P.copy())
    for i in range(1, len(names)):  # every camera but the reference: random ego-motion of the same size
        axis = torch.randn(P.shape[0], P.shape[2], 3, generator=gen, dtype=torch.float64) * 0.05
        noisy[:, i, :, :3, :3] = euler_to_matrix(axis)
        noisy[:, i, :, :3, 3] = torch.randn(P.shape[0], P.shape[2], 3, generator=gen, dtype=torch.float64)
    trainer.stage2.motion = noisy
    start = trainer.rig.as_numpy()
    trainer.run()
    fit = trainer.rotation_fit
    assert all(fit[n]['kept_start'] for n in names[1:]), fit
    for n in names[1:]:
        assert np.allclose(trainer.rig.as_numpy()[n][:3, :3], start[n][:3, :3], atol=1e-12)
    # switched off, the same noise moves the rig away from the (true) start
    cfg.train.stage2_guard = False
    trainer = Trainer(cfg, names, [dummy_sample(len(names))], prior=rig.extrinsics())
    trainer.stage2.motion = noisy
    trainer.run()
    moved = [math.degrees(geodesic_angle(torch.from_numpy(trainer.rig.as_numpy()[n][:3, :3]),
                                         torch.from_numpy(start[n][:3, :3]))) for n in names[1:]]
    assert max(moved) > 1.0, moved


def test_stage2_keeps_the_start_when_the_pose_net_is_blind_to_turning(tiny_config):
    """An untrained pose net does not follow the turns the odometry reports (too little rotation, or,
    with its angle set from the odometry, a constant axis): roll about the direction of travel is
    then free, and stage 2 must not move the rig. Exact ego-motion with the true yaw is accepted."""
    rig = ddad6()
    names = [c.name for c in rig.cameras]
    cfg = tiny_config([{'name': c.name, 'backward': c.facing_backward} for c in rig.cameras],
                      {'skip_stages': ['monodepth', 'extrinsics', 'end_to_end', 'polish'],
                       'stages': {'rotation': {'steps': 150}}})  # the verdict, not convergence
    P, yaw = _exact_motion(rig, seconds=16.0, n=48, with_yaw=True)
    # a net that predicts one fixed rotation axis, its angle set to the odometry's (rotation_from_odometry)
    constant = P.copy()
    axis = np.array([0.3, -0.9, 0.1]) / np.linalg.norm([0.3, -0.9, 0.1])
    for i in range(len(names)):
        constant[:, i, :, :3, :3] = axis_angle_to_matrix(torch.from_numpy(np.abs(yaw)[..., None] * axis)).numpy()
    cases = (('exact', P, yaw, False), ('sees a quarter of the turning', P, 4 * yaw, True),
             ('constant axis, odometry angle', constant, yaw, True))
    for label, motion, odometry_yaw, kept in cases:
        trainer = Trainer(cfg, names, [dummy_sample(len(names))], prior=rig.extrinsics())
        trainer.stage2.motion = torch.from_numpy(motion.copy())
        trainer.stage2.odometry_yaw = torch.from_numpy(odometry_yaw)
        trainer.run()
        fit = trainer.rotation_fit
        assert all(fit[n]['kept_start'] == kept for n in names[1:]), (label, fit)
        assert ('not trained enough' in fit['back']['reason']) == kept, label
    assert abs(trainer.rotation_fit['back']['yaw_gain']) < 0.5


def test_yaw_gain_of_exact_motion_is_one():
    rig = ddad6()
    P, yaw = _exact_motion(rig, seconds=16.0, n=48, with_yaw=True)
    R = torch.from_numpy(P[:, :, :, :3, :3])
    for i in range(len(rig.cameras)):  # every camera turns with the vehicle, whatever its mounting
        assert yaw_gain(R[:, i], torch.from_numpy(yaw)) == pytest.approx(1.0, abs=0.02)
    assert yaw_gain(R[:, 0], torch.from_numpy(-yaw)) == pytest.approx(1.0, abs=0.02)  # sign is free
    assert yaw_gain(R[:, 0], torch.from_numpy(3 * yaw)) == pytest.approx(1 / 3, abs=0.01)


def test_inverse_transform():
    T = torch.eye(4, dtype=torch.float64)
    T[:3, :3] = euler_to_matrix(torch.tensor([0.1, 0.2, 0.3], dtype=torch.float64))
    T[:3, 3] = torch.tensor([1.0, -2.0, 0.5], dtype=torch.float64)
    assert torch.allclose(invert_transform(T) @ T, torch.eye(4, dtype=torch.float64), atol=1e-12)


def _textbook_grid(depth, K_t, K_s, T, hw, row0):
    """Per pixel: back-project with K_t^-1, move by T, project with K_s, normalise for grid_sample."""
    B, _, H, W = depth.shape
    v, u = torch.meshgrid(torch.arange(row0, row0 + H, dtype=depth.dtype), torch.arange(W, dtype=depth.dtype),
                          indexing='ij')
    pix = torch.stack([u, v, torch.ones_like(u)]).reshape(3, -1)
    pts = torch.linalg.inv(K_t) @ pix * depth.reshape(B, 1, -1)
    pts = T[:, :3, :3] @ pts + T[:, :3, 3:4]
    z = pts[:, 2]
    uv = (K_s[:, :2] @ pts)[:, :2] / z.clamp_min(1e-6)[:, None]
    g = torch.stack([2 * uv[:, 0] / (hw[1] - 1) - 1, 2 * uv[:, 1] / (hw[0] - 1) - 1], -1)
    valid = (z > 1e-6) & (g.abs() <= 1).all(-1)
    return g.reshape(B, H, W, 2), valid.reshape(B, 1, H, W), z.reshape(B, 1, H, W)


def test_the_composed_warp_grid_is_the_per_pixel_projection_and_its_gradient():
    """warp_grid composes back-projection, motion, projection and normalisation into one 3x3 per pair:
    the same grid, validity, source depth and gradients as the textbook chain (float64, exact up to
    rounding), on a band of rows, with points behind the source and outside it."""
    g = torch.Generator().manual_seed(3)
    B, H, W, row0 = 4, 6, 9, 2
    K_t = torch.tensor([[7.0, 0.0, 4.2], [0.0, 6.5, 5.1], [0.0, 0.0, 1.0]], dtype=torch.float64).repeat(B, 1, 1)
    K_s = K_t * torch.tensor([[1.1], [0.9], [1.0]], dtype=torch.float64)
    T = torch.eye(4, dtype=torch.float64).repeat(B, 1, 1)
    T[:, :3, :3] = euler_to_matrix((torch.rand(B, 3, generator=g, dtype=torch.float64) - 0.5) * 1.6)
    T[:, :3, 3] = torch.randn(B, 3, generator=g, dtype=torch.float64)
    depth = (0.5 + 4 * torch.rand(B, 1, H, W, generator=g, dtype=torch.float64)).requires_grad_()
    T.requires_grad_()
    hw = (H + 4, W + 2)
    grid, valid, z = warp_grid(depth, K_t, K_s, T, hw, row0, with_depth=True)
    ref_grid, ref_valid, ref_z = _textbook_grid(depth, K_t, K_s, T, hw, row0)
    assert 0 < int(ref_valid.sum()) < ref_valid.numel()  # some pixels land inside, some do not
    assert torch.equal(valid.bool(), ref_valid) and torch.equal(source_visibility(depth, K_t, K_s, T, hw, row0),
                                                                ref_valid)
    inside = ref_valid[:, 0, :, :, None].expand_as(grid)
    assert torch.allclose(grid[inside], ref_grid[inside], atol=1e-12)
    assert (grid[~inside] == 2.0).all()
    assert torch.allclose(z, ref_z, atol=1e-12)
    w = torch.randn(B, H, W, 2, generator=g, dtype=torch.float64) * inside
    got = torch.autograd.grad((grid * w).sum() + z.sum(), [depth, T])
    want = torch.autograd.grad((ref_grid * w).sum() + ref_z.sum(), [depth, T])
    for a, b in zip(got, want, strict=True):
        assert torch.allclose(a, b, atol=1e-10)
    # float32 images and intrinsics with float64 transforms (the rig's dtype) compose in the transforms' dtype
    grid32, valid32 = warp_grid(depth.detach().float(), K_t.float(), K_s.float(), T.detach(), hw, row0)
    assert grid32.dtype == torch.float32 and torch.equal(valid32.bool(), ref_valid)
    assert torch.allclose(grid32[inside], ref_grid.detach()[inside].float(), atol=1e-5)


def test_the_columns_a_source_sees_are_the_per_pixel_validity_over_the_rows():
    """seen_columns (the spatial term's overlap band; the compiled kernel in float32 on the CPU, the torch
    code with it off) against the textbook chain's validity reduced over the rows, on a band of rows, with
    neighbours turned far enough that some columns see nothing."""
    from sesc_ros.method import kernels
    from sesc_ros.method.losses.view_synthesis import seen_columns

    g = torch.Generator().manual_seed(4)
    B, H, W, row0 = 6, 7, 33, 3
    K_t = torch.tensor([[20.0, 0.0, 16.0], [0.0, 20.0, 6.5], [0.0, 0.0, 1.0]], dtype=torch.float64).repeat(B, 1, 1)
    K_s = K_t * torch.tensor([[1.2], [0.9], [1.0]], dtype=torch.float64)
    T = torch.eye(4, dtype=torch.float64).repeat(B, 1, 1)
    T[:, :3, :3] = euler_to_matrix((torch.rand(B, 3, generator=g, dtype=torch.float64) - 0.5) * 2.0)
    T[:, :3, 3] = torch.randn(B, 3, generator=g, dtype=torch.float64) * 0.5
    depth = 0.5 + 8 * torch.rand(B, 1, H, W, generator=g, dtype=torch.float64)
    hw = (H + 6, W)
    _, ref_valid, _ = _textbook_grid(depth, K_t, K_s, T, hw, row0)
    want = ref_valid.any(2)[:, 0]
    assert 0 < int(want.sum()) < want.numel() and not want.all(1).all()
    try:
        for enabled in (True, False):
            kernels.set_enabled(enabled)
            got = seen_columns(depth.float(), K_t.float(), K_s.float(), T, hw, row0)
            assert got.shape == (B, W) and torch.equal(got, want), enabled
    finally:
        kernels.set_enabled(True)
