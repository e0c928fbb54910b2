"""Calibration from no prior: positions a user gives start the translations, the reference camera's
orientation in the vehicle frame is measured from its ego-motion, and a rig whose translations
are unknown lets them travel in stage 3."""

import math

import numpy as np
import torch
from conftest import dummy_sample

from sesc_ros.method.geometry import invert_transform, make_transform
from sesc_ros.method.rig_layout import OPTICAL_IN_BASE, reference_orientation
from sesc_ros.method.trainer import Trainer
from sesc_ros.transforms import small_perturbation


def _rz(a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def _ego_motion(R_ref_base: np.ndarray, yaws: np.ndarray, d: float = 1.0, reverse: bool = False):
    """T_{cam@k <- cam@t} of a camera mounted at (1.5, 0.2, 1.4) with R_{cam <- base}, for a vehicle
    that turns ``yaws[m]`` per frame while driving ``d`` per frame."""
    T_bc = np.eye(4)
    T_bc[:3, :3], T_bc[:3, 3] = R_ref_base.T, [1.5, 0.2, 1.4]
    step = -d if reverse else d
    P = []
    for y in yaws:
        rows = []
        for k in (-1, 1):  # the base at frame k in the base frame at t
            pose = np.eye(4)
            pose[:3, :3] = _rz(k * y)
            pose[:3, 3] = [k * step * math.cos(k * y / 2), k * step * math.sin(k * y / 2), 0.0]
            rows.append(np.linalg.inv(T_bc) @ np.linalg.inv(pose) @ T_bc)
        P.append(rows)
    P = torch.tensor(np.array(P))[:, None]                              # (M, 1, 2, 4, 4)
    yaw = torch.tensor(np.stack([-yaws, yaws], 1))                       # signed yaw to t-1, t+1
    sign = torch.full((len(yaws),), -1.0 if reverse else 1.0, dtype=torch.float64)
    return P, yaw, sign


def _angle_deg(A: np.ndarray, B: np.ndarray) -> float:
    return math.degrees(math.acos(np.clip((np.trace(A @ B.T) - 1) / 2, -1, 1)))


def test_reference_orientation_is_measured_from_turns_and_travel():
    rng = np.random.default_rng(3)
    yaws = np.radians(rng.uniform(-2, 2, 60))
    for reverse in (False, True):
        R_true = small_perturbation(rng, 4.0, 0.0)[:3, :3] @ OPTICAL_IN_BASE  # a camera pitched / rolled 4 deg
        R = reference_orientation(*_ego_motion(R_true, yaws, reverse=reverse), ref=0)
        assert R is not None and _angle_deg(R, R_true) < 0.05, (reverse, _angle_deg(R, R_true))
    # straight driving says nothing about up: no estimate rather than a wrong one
    assert reference_orientation(*_ego_motion(R_true, np.zeros(60)), ref=0) is None


def _stereo(positions: bool):
    cams = [{'name': 'left', 'neighbors': ['right']}, {'name': 'right', 'neighbors': ['left']}]
    if positions:  # base_link: x forward, y left, z up; the right camera 0.54 m to the right
        cams[0]['position'], cams[1]['position'] = [1.5, 0.27, 1.6], [1.5, -0.27, 1.6]
    return cams


def test_positions_start_the_translations_and_keep_the_centres_when_stage2_turns(tiny_config):
    cfg = tiny_config(_stereo(positions=True))
    tr = Trainer(cfg, ['left', 'right'], [dummy_sample(2)])
    assert tr.from_positions == ['right'] and tr.unplaced == []
    assert tr.model.pose_trans_weight == cfg.train.pose_trans_weight
    t = tr.rig.translations()[1].detach().numpy()
    np.testing.assert_allclose(t, [-0.54, 0.0, 0.0], atol=1e-9)  # T_{right <- left}: left is 0.54 m to its -x
    with torch.no_grad():  # stage 2 turns the camera; its centre stays at the given position
        tr.rig.euler[0] = torch.tensor([0.02, -0.05, 0.01], dtype=torch.float64)
    R_ref_base = small_perturbation(np.random.default_rng(0), 2.0, 0.0)[:3, :3] @ OPTICAL_IN_BASE
    tr._place_from_positions(R_ref_base)
    E = tr.rig.stacked().detach()
    centre = invert_transform(E[1])[:3, 3].numpy()
    np.testing.assert_allclose(centre, R_ref_base @ np.array([0.0, -0.54, 0.0]), atol=1e-9)


def test_a_rig_without_translations_lets_them_travel_in_stage_3(tiny_config):
    cfg = tiny_config(_stereo(positions=False), train={'skip_stages': ['monodepth', 'rotation']})
    tr = Trainer(cfg, ['left', 'right'], [dummy_sample(2)])
    assert tr.unplaced == ['right'] and tr.model.pose_trans_weight == 0.0
    tr.configure_stage()
    lrs = {id(p): g['lr'] for g in tr.optimizer.param_groups for p in g['params']}
    stage = tr.stage.settings
    assert lrs[id(tr.rig.translation)] == stage.lr_extrinsics * cfg.train.travel_lr_factor
    assert lrs[id(tr.rig.euler)] == stage.lr_extrinsics
    # with a prior, today's single extrinsics rate and the pose-consistency translation term stay
    prior = {'left': np.eye(4), 'right': make_transform(torch.eye(3), torch.tensor([-0.5, 0, 0])).numpy()}
    tr = Trainer(cfg, ['left', 'right'], [dummy_sample(2)], prior=prior)
    tr.configure_stage()
    assert tr.unplaced == [] and tr.model.pose_trans_weight == cfg.train.pose_trans_weight
    assert {g['lr'] for g in tr.optimizer.param_groups if any(p is tr.rig.translation for p in g['params'])} == \
        {stage.lr_extrinsics}


def test_no_prior_reads_no_tf_static_at_all():
    """--no-prior drops the tree's lever arms and facing too, not just its start."""
    import argparse

    from conftest import ROOT

    from sesc_ros.cli import _load_cfg

    args = argparse.Namespace(config=str(ROOT / 'config' / 'stereo.yaml'), set=[], no_prior=True)
    assert _load_cfg(args).ingest.use_prior is False
    args.no_prior = False
    assert _load_cfg(args).ingest.use_prior is True


def test_the_start_says_where_the_translations_come_from(tiny_config):
    tr = Trainer(tiny_config(_stereo(positions=False)), ['left', 'right'], [dummy_sample(2)])
    assert 'right' in tr.start_note() and 'cameras.<name>.position' in tr.start_note()
    tr = Trainer(tiny_config(_stereo(positions=True)), ['left', 'right'], [dummy_sample(2)])
    assert tr.start_note().startswith('translations of right from cameras.<name>.position')
    prior = {'left': np.eye(4), 'right': np.eye(4)}
    tr = Trainer(tiny_config(_stereo(positions=False)), ['left', 'right'], [dummy_sample(2)], prior=prior)
    assert tr.start_note() == ''
