"""The simulator's geometry is right: projection, cross-camera warps, odometry integration."""

import numpy as np
import pytest
import torch

from sesc_ros.method.geometry import warp
from sesc_ros.sim.render import Renderer
from sesc_ros.sim.rigs import ddad6, mount_matrix, stereo
from sesc_ros.sim.trajectory import make_trajectory
from sesc_ros.sim.world import World, build_world
from sesc_ros.transforms import small_perturbation


def _one_box_world(centre, half) -> World:
    return World(np.array([centre], float), np.array([half], float), np.zeros(1), np.array([2]),
                 0, 1, np.array([[0.0, 0.0], [1.0, 0.0]]))


def test_known_point_projects_where_drawn():
    cam = stereo(96, 64).cameras[0]
    T_world_cam = mount_matrix(0.0, 0.0, 1.5, 0.0, 0.0, 0.0)
    world = _one_box_world((12.0, 1.0, 1.5), (0.5, 0.5, 0.5))  # front face at x = 11.5
    _, depth = Renderer(world).render(cam, T_world_cam)
    p_cam = np.linalg.inv(T_world_cam) @ np.array([11.5, 1.0, 1.5, 1.0])  # centre of the front face
    u, v, _ = cam.K @ (p_cam[:3] / p_cam[2])
    assert p_cam[2] == pytest.approx(11.5)
    assert depth[int(round(v)), int(round(u))] == pytest.approx(11.5, abs=1e-4)
    # one pixel outside the face's projected edge there is no box: ground below the horizon is farther
    u_edge = cam.fx * (1.0 + 0.5) / 11.5 * -1 + cam.cx  # left edge (y = +1.5 m is image left)
    assert depth[int(round(v)), int(np.floor(u_edge)) - 2] != pytest.approx(11.5, abs=0.5)


@pytest.fixture(scope='module')
def street():
    traj = make_trajectory('urban', 6.0, seed=3)
    return traj, Renderer(build_world(traj, seed=3))


def _warp_error(rig, renderer, T_world_base, E_t, E_s, t_name, s_name):
    cams = {c.name: c for c in rig.cameras}
    ct, cs = cams[t_name], cams[s_name]
    img_t, depth_t = renderer.render(ct, T_world_base @ ct.T_base_cam)
    img_s, _ = renderer.render(cs, T_world_base @ cs.T_base_cam)
    depth_t = np.where(depth_t > 0, depth_t, 1e5)  # sky at infinity
    T_s_t = torch.from_numpy(E_s @ np.linalg.inv(E_t))[None].float()
    to = lambda a: torch.from_numpy(np.ascontiguousarray(a)).float()  # noqa: E731
    warped, valid = warp(to(img_s).permute(2, 0, 1)[None], to(depth_t)[None, None],
                         to(ct.K)[None], to(cs.K)[None], T_s_t)
    err = (warped - to(img_t).permute(2, 0, 1)[None]).abs().mean(1, keepdim=True)
    assert valid.mean() > 0.05, 'cameras should overlap'
    return float((err * valid).sum() / valid.sum())


def test_overlapping_cameras_agree_with_true_extrinsics(street):
    traj, renderer = street
    rig = ddad6(160, 96)
    E = rig.extrinsics()
    T_wb = traj.pose(2.0)
    good = _warp_error(rig, renderer, T_wb, E['front'], E['front_left'], 'front', 'front_left')
    bad_E = small_perturbation(np.random.default_rng(0), 3.0, 0.0) @ E['front_left']
    bad = _warp_error(rig, renderer, T_wb, E['front'], bad_E, 'front', 'front_left')
    assert good < 0.03, good
    assert bad > 2.0 * good, (good, bad)


def test_stereo_pair_agrees_and_translation_matters(street):
    traj, renderer = street
    rig = stereo(192, 64)
    E = rig.extrinsics()
    assert np.linalg.norm(E['right'][:3, 3]) == pytest.approx(0.54)
    T_wb = traj.pose(1.0)
    good = _warp_error(rig, renderer, T_wb, E['left'], E['right'], 'left', 'right')
    shifted = E['right'].copy()
    shifted[0, 3] += 0.3
    bad = _warp_error(rig, renderer, T_wb, E['left'], shifted, 'left', 'right')
    assert good < 0.03 and bad > 1.5 * good, (good, bad)


def test_trajectory_is_consistent_with_its_twist():
    traj = make_trajectory('urban', 10.0, seed=1)
    t = np.linspace(0, 10, 2001)
    v, w = traj.twist(t)
    yaw = np.concatenate([[0], np.cumsum(0.5 * (w[1:] + w[:-1]) * np.diff(t))])
    x = np.concatenate([[0], np.cumsum(0.5 * (v[1:] * np.cos(yaw[1:]) + v[:-1] * np.cos(yaw[:-1])) * np.diff(t))])
    y = np.concatenate([[0], np.cumsum(0.5 * (v[1:] * np.sin(yaw[1:]) + v[:-1] * np.sin(yaw[:-1])) * np.diff(t))])
    T_end = traj.pose(10.0)
    assert np.hypot(x[-1] - T_end[0, 3], y[-1] - T_end[1, 3]) < 0.05
    assert abs(yaw[-1] - np.arctan2(T_end[1, 0], T_end[0, 0])) < 1e-3
    assert np.ptp(yaw) > 0.5, 'urban drive should turn'


def _shift_texels(a: np.ndarray, b: np.ndarray) -> float:
    """Where ``b`` lies along a periodic row relative to ``a``, in samples (circular cross-correlation)."""
    c = np.real(np.fft.ifft(np.fft.fft(b - b.mean()) * np.conj(np.fft.fft(a - a.mean()))))
    k = int(np.argmax(c))
    return float(k if k < len(a) // 2 else k - len(a))


def test_every_mip_level_shows_the_texture_where_level_0_does():
    """A coarser mip level must show a surface's texture in the same place as the finest, only
    blurrier: cameras at different distances or focal lengths see one surface at different levels,
    and a level that sits (2^L - 1) / 2 texels off moved the texture between them by 1-8 cm, which
    put the spatial term's minimum 4-9 cm off the true extrinsics even with true depth and motion
    (docs/benchmarks.md, session 20)."""
    from sesc_ros.sim.render import _sample
    from sesc_ros.sim.textures import texture_bank

    tex = texture_bank()[0]
    n = 2048
    per_texel = n / tex.levels[0].shape[1]
    u = np.arange(n) / n
    for level in range(1, 4):
        shifts = []
        for v in np.linspace(0.05, 0.95, 9):
            fine = _sample(tex, np.zeros(n, np.int64), u, np.full(n, v))[:, 1].astype(np.float64)
            coarse = _sample(tex, np.full(n, level, np.int64), u, np.full(n, v))[:, 1].astype(np.float64)
            sigma = 0.8 * 2**level * per_texel  # blur the finest level about as much (periodic)
            fine = np.real(np.fft.ifft(np.fft.fft(fine) * np.exp(-0.5 * (2 * np.pi * np.fft.fftfreq(n) * sigma) ** 2)))
            shifts.append(_shift_texels(fine, coarse) / per_texel)
        assert abs(np.median(shifts)) < 0.3, (level, shifts)  # the old sampler: 0.5 / 1.5 / 3.5 texels
