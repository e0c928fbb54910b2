"""The final estimate's uncertainty (method/photometric_uncertainty.py) on a small simulated stereo
drive with the simulator's depth and ego-motion: the changed-rig parameterisation round-trips, the
Newton step from a rig moved off the truth points back to it, the truth lies within the reported
2 sigma, and the verdict names a camera axis whose sigma is above the bound."""

import math

import numpy as np
import pytest
import torch
from conftest import dummy_sample, true_chunks

from sesc_ros.method.convergence import convergence_verdict
from sesc_ros.method.model import Forward, SescModel
from sesc_ros.method.photometric_uncertainty import (
    CHUNK,
    FrozenObjective,
    curvature,
    extrinsics_error,
    perturb,
    uncertainty_from_outputs,
)
from sesc_ros.method.rig import LearnableRig
from sesc_ros.method.snapshot import Quality
from sesc_ros.sample import collate


def test_perturb_and_extrinsics_error_are_inverse():
    rng = np.random.default_rng(0)
    E = torch.eye(4, dtype=torch.float64).repeat(3, 1, 1)
    E[1:, :3, 3] = torch.from_numpy(rng.normal(size=(2, 3)))
    delta = torch.from_numpy(rng.normal(scale=0.05, size=(2, 6)))
    moved = perturb(E, delta, ref_index=0)
    assert torch.allclose(moved[0], E[0])  # the reference never moves
    err = extrinsics_error(E, moved)
    assert torch.allclose(err[1:], delta, atol=1e-9) and err[0].abs().max() < 1e-12
    # a centre shift moves the camera centre by exactly that, in the reference frame
    shift = torch.zeros(2, 6, dtype=torch.float64)
    shift[0, 5] = 0.03
    c = lambda T: -(T[:3, :3].T @ T[:3, 3])  # noqa: E731
    assert torch.allclose(c(perturb(E, shift, 0)[1]) - c(E[1]), torch.tensor([0, 0, 0.03], dtype=torch.float64))


def test_newton_step_points_back_to_the_truth_which_lies_within_two_sigma(stereo_truth):
    truth = stereo_truth
    model, names = truth.trainer.model, truth.names
    E_true = torch.from_numpy(np.stack([truth.ground_truth.camera(n).T_cam_from_ref for n in names]))
    right = names.index('right')
    chunks = true_chunks(stereo_truth, CHUNK)

    def at(moved: list[float]):
        """The uncertainty with the right camera moved off the truth by pitch / yaw / roll (deg) and
        x / y / z (m), and the error (the change that takes the estimate back to the truth)."""
        d = torch.tensor([[*map(math.radians, moved[:3]), *moved[3:]]], dtype=torch.float64)
        E = perturb(E_true, d, model.ref_index)
        model.rig.set_extrinsics({n: E[i].numpy() for i, n in enumerate(names)})
        u = uncertainty_from_outputs(model, chunks, chunks[:2])
        err = extrinsics_error(model.rig.stacked().detach(), E_true)[right].numpy()
        return u, dict(zip(('pitch', 'yaw', 'roll'), np.degrees(err[:3]), strict=True)), dict(
            zip(('x', 'y', 'z'), err[3:], strict=True))

    exact, _, _ = at([0.0] * 6)
    # a 2 s drive at 192 x 64: the images place the pair to about 0.1 deg / 2 cm (yaw and baseline
    # are nearly one direction for the spatial term: both shift the other view sideways)
    assert max(exact.rotation_std_deg['right'].values()) < 0.25, exact.rotation_std_deg
    assert max(exact.position_std_m['right'].values()) < 0.04, exact.position_std_m
    u, rot_err, pos_err = at([0.1, 0.0, 0.1, 0.0, 0.01, 0.03])
    for a in ('pitch', 'roll'):  # the step to the minimum goes back towards the truth
        assert u.rotation_offset_deg['right'][a] * rot_err[a] > 0, (a, u.rotation_offset_deg, rot_err)
    assert u.position_offset_m['right']['z'] == pytest.approx(pos_err['z'], abs=0.01)
    for a, e in rot_err.items():
        assert abs(e) <= 2 * u.rotation_std_deg['right'][a], (a, e, u.rotation_std_deg)
    for a, e in pos_err.items():
        assert abs(e) <= 2 * u.position_std_m['right'][a], (a, e, u.position_std_m)
    # an estimate that has not arrived at the minimum is reported less certain than one that has
    assert u.position_std_m['right']['z'] > 2 * exact.position_std_m['right']['z']


def test_converged_only_when_every_final_sigma_is_within_its_bound():
    q = Quality(mean_speed=10.0, turning_fraction=0.5, rot_change_deg={'right': 0.0}, trans_change_m={'right': 0.0})
    q.final_uncertainty = {'right': {'rotation_std_deg': {'pitch': 0.01, 'yaw': 0.02, 'roll': 0.03},
                                     'position_std_m': {'x': 0.002, 'y': 0.003, 'z': 0.004}}}
    ok, reason = convergence_verdict(q, 100, True, 'polish', 1.0, {'left', 'right'}, (1.0, 0.1))
    assert ok, reason
    q.final_uncertainty['right']['position_std_m']['z'] = 0.25
    ok, reason = convergence_verdict(q, 100, True, 'polish', 1.0, {'left', 'right'}, (1.0, 0.1))
    assert not ok and reason.startswith('uncertain:') and 'right z (z 0.25 m)' in reason, reason


def test_curvature_from_each_cameras_own_part_equals_the_whole_objectives(tiny_config):
    # a chain of four cameras, so that a camera's columns leave out the shares it does not enter
    names = ['a', 'b', 'c', 'd']
    chain = {'a': ['b'], 'b': ['a', 'c'], 'c': ['b', 'd'], 'd': ['c']}
    cfg = tiny_config([{'name': n, 'neighbors': chain[n]} for n in names])
    prior = {n: np.eye(4) for n in names}
    for i, n in enumerate(names):
        prior[n][0, 3] = -0.3 * i  # cameras 0.3 m apart along x
    rig = LearnableRig(names, 'a', prior=prior)
    model = SescModel(cfg, rig).eval()
    batch = collate([dummy_sample(4, seed=s) for s in range(2)], torch.device('cpu'))
    g = torch.Generator().manual_seed(0)
    depth = 5.0 + 5.0 * torch.rand(8, 1, 64, 64, generator=g)
    poses = torch.eye(4).repeat(2, 4, 2, 1, 1)
    poses[..., 2, 3] = torch.tensor([0.5, -0.5])  # t-1 / t+1, half a metre along the optical axis
    objective = FrozenObjective(model, [(batch, Forward([depth], poses))], 0, 1, True)
    H = curvature(objective)
    full = curvature(objective, by_camera=False)
    assert H.abs().max() > 0
    # float32 rounding over a 0.1-deg secant: about 1e-4 of the largest entry
    assert torch.allclose(H, full, rtol=1e-3, atol=1e-3 * float(full.abs().max())), (H - full).abs().max()

    # the temporal term's identity reprojection, computed once with the chunk (as frozen_outputs does),
    # is the one every evaluation uses, and gives the same objective as computing it in the term
    def value(identity):
        torch.manual_seed(0)  # the term's tie-breaking noise
        theta = torch.full((objective.p,), 1e-3, dtype=torch.float64)
        return FrozenObjective(model, [(batch, Forward([depth], poses, identity))], 0, 1, True).value(theta)

    identity = SescModel.identity_errors(batch.images)
    assert value(identity) == pytest.approx(value(None), rel=1e-6)
    assert value(torch.zeros_like(identity)) < 0.9 * value(None)  # carried, not recomputed
