"""Errors against ground truth: the per-axis position error is in the reference camera's frame."""

from __future__ import annotations

import numpy as np
import pytest

from sesc_ros.outputs.evaluation import (
    extrinsic_errors,
    format_table,
    mean_abs_axis_errors,
    mean_abs_rotation_axis_errors,
)
from sesc_ros.transforms import rotation_vector


def _T_cam_from_ref(yaw_deg: float, centre_in_ref: np.ndarray) -> np.ndarray:
    """T_{cam <- ref} of a camera yawed about the reference's y (down) axis, centred at ``centre_in_ref``."""
    a = np.radians(yaw_deg)
    R_ref_cam = np.array([[np.cos(a), 0, np.sin(a)], [0, 1, 0], [-np.sin(a), 0, np.cos(a)]])
    T = np.eye(4)
    T[:3, :3] = R_ref_cam.T
    T[:3, 3] = -R_ref_cam.T @ centre_in_ref
    return T


def test_a_camera_3cm_too_far_forward_reads_as_z_in_the_reference_frame_whatever_it_faces():
    gt = {'front': np.eye(4), 'side': _T_cam_from_ref(90.0, np.array([1.0, 0.0, -0.5])),
          'back': _T_cam_from_ref(180.0, np.array([0.0, 0.1, -2.5]))}
    pred = {'front': np.eye(4), 'side': _T_cam_from_ref(90.0, np.array([1.0, 0.0, -0.47])),
            'back': _T_cam_from_ref(180.0, np.array([-0.01, 0.1, -2.5]))}
    side, back = extrinsic_errors(pred, gt, 'front')
    assert side.translation_m == pytest.approx(0.03) and side.rotation_deg == pytest.approx(0.0, abs=1e-6)
    # the side camera's own frame has the error along its x; the reference frame says "forward"
    assert np.allclose(side.position_error_m, (0.0, 0.0, 0.03))
    assert np.allclose(back.position_error_m, (-0.01, 0.0, 0.0))
    assert np.allclose(mean_abs_axis_errors([side, back]), (0.005, 0.0, 0.015))
    table = format_table([side, back])
    assert 'x / y / z in ref frame [mm]' in table and '+30.0' in table and '-10.0' in table


def test_a_camera_turned_about_the_vertical_reads_as_yaw_about_the_reference_y_whatever_it_faces():
    # the back camera is turned 0.5 deg further about the reference camera's y (down) axis, the side
    # camera rolled 0.2 deg about the reference's z (the direction of travel), which is its own x
    gt = {'front': np.eye(4), 'side': _T_cam_from_ref(90.0, np.array([1.0, 0.0, -0.5])),
          'back': _T_cam_from_ref(180.0, np.array([0.0, 0.1, -2.5]))}
    pred = dict(gt)
    pred['back'] = _T_cam_from_ref(180.5, np.array([0.0, 0.1, -2.5]))
    a = np.radians(0.2)
    roll = np.array([[np.cos(a), -np.sin(a), 0], [np.sin(a), np.cos(a), 0], [0, 0, 1]])  # about ref z
    side = gt['side'].copy()
    side[:3, :3] = gt['side'][:3, :3] @ roll.T  # pose_in_ref = roll @ pose_true; the centre stays
    side[:3, 3] = -side[:3, :3] @ np.array([1.0, 0.0, -0.5])
    pred['side'] = side
    e_side, e_back = extrinsic_errors(pred, gt, 'front')
    assert np.allclose(e_back.rotation_error_deg, (0.0, 0.5, 0.0), atol=1e-9)
    assert np.allclose(e_side.rotation_error_deg, (0.0, 0.0, 0.2), atol=1e-9)
    assert e_side.rotation_deg == pytest.approx(0.2) and np.allclose(e_side.position_error_m, 0.0, atol=1e-12)
    assert np.allclose(mean_abs_rotation_axis_errors([e_side, e_back]), (0.0, 0.25, 0.1))
    table = format_table([e_side, e_back])
    assert 'about x / y / z [deg]' in table and '+0.500' in table and '+0.200' in table


def test_rotation_vector_is_the_inverse_of_the_exponential():
    rng = np.random.default_rng(3)
    for _ in range(20):
        r = rng.normal(size=3)
        r *= rng.uniform(0.0, 3.0) / np.linalg.norm(r)
        K = np.array([[0, -r[2], r[1]], [r[2], 0, -r[0]], [-r[1], r[0], 0]])
        a = np.linalg.norm(r)
        R = np.eye(3) + np.sin(a) / a * K + (1 - np.cos(a)) / a**2 * K @ K
        assert np.allclose(rotation_vector(R), r, atol=1e-9)
    assert np.allclose(rotation_vector(np.eye(3)), 0.0)
