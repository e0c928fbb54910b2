"""Stage 2 moves only what its ego-motion determines (a MAP update against the start's
uncertainty) and says which axes the drive left undetermined."""

import math

import numpy as np
import torch
from conftest import dummy_sample

from sesc_ros.method.geometry import axis_angle_to_matrix, geodesic_angle, matrix_to_axis_angle
from sesc_ros.method.rotation_uncertainty import map_rotation
from sesc_ros.method.trainer import Trainer
from sesc_ros.sim.ground_truth_motion import camera_motion
from sesc_ros.sim.rigs import ddad6
from sesc_ros.sim.trajectory import Trajectory, make_trajectory


def _straight(seconds: float, speed: float = 25.0) -> Trajectory:
    t = np.arange(0.0, seconds, 0.01)
    zero = np.zeros_like(t)
    return Trajectory(t, speed * t, zero, zero, np.full_like(t, speed), zero)


def _noisy_motion(rig, traj: Trajectory, n: int, seed: int = 0) -> torch.Tensor:
    """(n, N, 2, 4, 4) ego-motion with a pose net's white noise (0.03 deg, 3 mm per frame)."""
    times = np.linspace(0.5, traj.duration - 0.5, n)
    P = torch.from_numpy(np.stack([camera_motion(rig, traj, t, 0.1) for t in times]))
    g = torch.Generator().manual_seed(seed)
    dR = axis_angle_to_matrix(torch.randn(*P.shape[:3], 3, generator=g, dtype=torch.float64) * math.radians(0.03))
    P[..., :3, :3] = dR @ P[..., :3, :3]
    P[..., :3, 3] += torch.randn(*P.shape[:3], 3, generator=g, dtype=torch.float64) * 0.003
    return P


def _stage2(tiny_config, rig, motion: torch.Tensor, guard: bool = True) -> Trainer:
    names = [c.name for c in rig.cameras]
    cfg = tiny_config([{'name': c.name, 'backward': c.facing_backward} for c in rig.cameras],
                      {'skip_stages': ['monodepth', 'extrinsics', 'end_to_end', 'polish'], 'stage2_guard': guard,
                       'stages': {'rotation': {'steps': 150}}})
    trainer = Trainer(cfg, names, [dummy_sample(len(names))], prior=rig.extrinsics())  # an exact start
    trainer.stage2.motion = motion
    trainer.run()
    return trainer


def _moved_deg(trainer: Trainer, rig) -> dict[str, float]:
    est, gt = trainer.rig.as_numpy(), rig.extrinsics()
    return {n: math.degrees(geodesic_angle(torch.from_numpy(est[n][:3, :3]), torch.from_numpy(gt[n][:3, :3])))
            for n in trainer.rig.others}


def test_straight_drive_keeps_an_exact_start_and_names_roll_undetermined(tiny_config):
    rig = ddad6()
    trainer = _stage2(tiny_config, rig, _noisy_motion(rig, _straight(12.0), 96))
    moved = _moved_deg(trainer, rig)
    assert max(moved.values()) < 0.05, moved
    for name, v in trainer.rotation_fit.items():
        assert 'roll' in v['undetermined'], (name, v)
        assert 'pitch' not in v['undetermined'] and 'yaw' not in v['undetermined'], (name, v)
        assert 'undetermined: roll' in v['reason'], v['reason']
        assert v['rotation_std_deg']['roll'] <= v['prior_sigma_deg'] + 1e-9  # the prior bounds it


def test_turning_drive_is_determined_and_fitted(tiny_config):
    rig = ddad6()
    trainer = _stage2(tiny_config, rig, _noisy_motion(rig, make_trajectory('urban', 13.0, seed=2), 96))
    moved = _moved_deg(trainer, rig)
    for name, v in trainer.rotation_fit.items():
        assert v['undetermined'] == [], (name, v)
        assert max(v['rotation_std_floor_deg'].values()) < 0.5, (name, v)
        # the fit follows the data (white noise here): its error lies within the reported uncertainty
        assert moved[name] < 3 * max(v['rotation_std_floor_deg'].values()), (name, moved[name], v)


def test_map_update_moves_determined_axes_and_keeps_the_rest():
    start = axis_angle_to_matrix(torch.tensor([0.1, -0.2, 0.3], dtype=torch.float64))
    delta = torch.tensor([0.02, -0.01, 0.03], dtype=torch.float64)
    fit = start @ axis_angle_to_matrix(delta)
    H = torch.diag(torch.tensor([1e8, 1e8, 1e-2], dtype=torch.float64))  # roll (z) barely informed
    R, cov = map_rotation(start, fit, H, prior_sigma_deg=2.0)
    kept = matrix_to_axis_angle(start.T @ R)
    assert torch.allclose(kept[:2], delta[:2], atol=1e-6)
    assert abs(float(kept[2])) < 1e-4
    assert math.sqrt(float(cov[2, 2])) <= math.radians(2.0) + 1e-12


def test_verdict_names_an_undetermined_camera_that_nothing_else_constrains():
    from sesc_ros.method.convergence import convergence_verdict
    from sesc_ros.method.snapshot import Quality

    q = Quality(rot_change_deg={'side': 0.001}, trans_change_m={'side': 0.0001}, mean_speed=8.0,
                turning_fraction=0.3, rotation_fit={'side': {'undetermined': ['roll']}})
    ok, reason = convergence_verdict(q, 1000, True, 'end_to_end', 1.0, overlapping=set())
    assert not ok and 'side roll' in reason and 'turns' in reason, reason
    ok, reason = convergence_verdict(q, 1000, True, 'end_to_end', 1.0, overlapping={'front', 'side'})
    assert ok, reason  # the spatial term pins a camera that overlaps another
    # a camera without overlap whose position the motion left open along the turning axis (height)
    q.rotation_fit = {'side': {'undetermined': [], 'position_undetermined': ['y']}}
    ok, reason = convergence_verdict(q, 1000, True, 'end_to_end', 1.0, overlapping=set())
    assert not ok and 'side position y' in reason and 'height' in reason, reason
    ok, reason = convergence_verdict(q, 1000, True, 'end_to_end', 1.0, overlapping={'front', 'side'})
    assert ok, reason
    # a curriculum cut to stages 1-2 (train.skip_stages) never trained a translation
    ok, reason = convergence_verdict(q, 1000, True, 'rotation', 1.0, overlapping={'front', 'side'}, refined=False)
    assert not ok and 'skip_stages' in reason, reason
    q.rotation_fit = {'side': {'undetermined': ['roll']}}
    q.turning_fraction = 0.0
    ok, reason = convergence_verdict(q, 1000, True, 'end_to_end', 1.0, overlapping={'front', 'side'})
    assert not ok and 'straight' in reason and 'side roll' in reason, reason


def test_the_motion_places_a_lever_arm_only_through_turning_and_never_along_the_turning_axis(tiny_config):
    """position_std_motion_m: on straight driving no axis of a camera's position is determined by
    the ego-motion; with yaw turns the horizontal ones are (x, z of the level front camera's
    frame) and the height (y, along the turning axis) is not."""
    rig = ddad6()
    straight = _stage2(tiny_config, rig, _noisy_motion(rig, _straight(12.0), 96))
    for name, v in straight.rotation_fit.items():
        assert v['position_undetermined'] == ['x', 'y', 'z'], (name, v['position_std_motion_m'])
    turning = _stage2(tiny_config, rig, _noisy_motion(rig, make_trajectory('urban', 13.0, seed=2), 96))
    for name, v in turning.rotation_fit.items():
        std = v['position_std_motion_m']
        assert v['position_undetermined'] == ['y'], (name, std)
        assert max(std['x'], std['z']) < 0.1 < std['y'], (name, std)


def test_the_start_centres_follow_the_share_of_stage_2s_correction_that_is_the_references(tiny_config):
    """Stage 2 corrects relative rotations; where the start's camera centres go depends on whose
    mounting was off (train.stage2_keep). A reference turned 3 deg swings every centre in its frame
    (t kept is right, but for the part of the correction that the MAP update leaves out); cameras
    turned 3 deg each leave the centres right (position kept is exact).
    common, the posterior mean with every mounting known equally well, lies between the two in
    both cases."""
    rig = ddad6()
    names = [c.name for c in rig.cameras]
    motion = _noisy_motion(rig, make_trajectory('urban', 13.0, seed=2), 96)
    rng = np.random.default_rng(5)

    def turned(T, deg):
        out = T.copy()
        out[:3, :3] = T[:3, :3] @ axis_angle_to_matrix(torch.from_numpy(rng.normal(size=3) * math.radians(deg))).numpy()
        return out

    def centre_error(prior, keep):
        cfg = tiny_config([{'name': c.name, 'backward': c.facing_backward} for c in rig.cameras],
                          {'skip_stages': ['monodepth', 'extrinsics', 'end_to_end', 'polish'], 'stage2_keep': keep,
                           'stages': {'rotation': {'steps': 150}}})
        trainer = Trainer(cfg, names, [dummy_sample(len(names))], prior=prior)
        trainer.stage2.motion = motion
        trainer.run()
        est, gt = trainer.rig.as_numpy(), rig.extrinsics()
        return np.mean([np.linalg.norm(est[n][:3, :3].T @ est[n][:3, 3] - gt[n][:3, :3].T @ gt[n][:3, 3])
                        for n in trainer.rig.others])

    mounts = {c.name: c.T_base_cam for c in rig.cameras}
    ref = rig.ref_camera.name
    for whose in ('reference', 'cameras'):
        m = {n: turned(T, 3.0) if (n == ref) == (whose == 'reference') else T for n, T in mounts.items()}
        prior = {n: np.linalg.inv(m[n]) @ m[ref] for n in names}
        err = {keep: centre_error(prior, keep) for keep in ('translation', 'common', 'position')}
        exact, wrong = ('translation', 'position') if whose == 'reference' else ('position', 'translation')
        assert err[exact] < err['common'] < err[wrong], (whose, err)
