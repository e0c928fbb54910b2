"""Errors against ground truth: the per-axis position error is in the reference camera's frame."""

from __future__ import annotations

import numpy as np
import pytest

from sesc_ros.outputs.evaluation import extrinsic_errors, format_table, mean_abs_axis_errors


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
