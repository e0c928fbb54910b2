"""Extrinsic errors against ground truth (translation m, geodesic rotation deg, on T_{cam <- ref};
each camera centre's error and its orientation's error per axis of the reference camera's frame)
and depth metrics (Abs Rel, Sq Rel, RMSE, delta < 1.25; metric, no median scaling)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..transforms import rotation_angle_deg, rotation_vector

AXES = ('x', 'y', 'z')  # the reference camera's frame: x right, y down, z along its optical axis


@dataclass(frozen=True)
class CameraError:
    name: str
    translation_m: float
    rotation_deg: float
    # the camera centre's position in the reference frame, estimate minus truth (m): for a forward
    # reference camera z is the direction of travel, where the along-track bias shows
    position_error_m: tuple[float, float, float] = (0.0, 0.0, 0.0)
    # the camera's orientation error as a rotation vector about the reference frame's x / y / z (deg):
    # R_est = exp([r]) R_true for the camera's pose in the reference frame. For a forward reference
    # camera y (down) is the yaw about the vertical, x the pitch, z the roll about the direction of travel
    rotation_error_deg: tuple[float, float, float] = (0.0, 0.0, 0.0)


def _centre(E: np.ndarray) -> np.ndarray:
    """Camera centre in the reference frame from T_{cam <- ref}."""
    return -E[:3, :3].T @ E[:3, 3]


def extrinsic_errors(pred: dict[str, np.ndarray], gt: dict[str, np.ndarray], reference: str) -> list[CameraError]:
    """Per non-reference camera, in the order of ``gt``; cameras missing from ``pred`` raise KeyError."""
    out = []
    for name, E_gt in gt.items():
        if name == reference:
            continue
        if name not in pred:
            raise KeyError(f'camera {name!r} of the ground truth is not in the result')
        E = pred[name]
        d = _centre(E) - _centre(E_gt)
        r = np.degrees(rotation_vector(E[:3, :3].T @ E_gt[:3, :3]))  # pose_est @ pose_true^T
        out.append(CameraError(name, float(np.linalg.norm(E[:3, 3] - E_gt[:3, 3])),
                               rotation_angle_deg(E[:3, :3], E_gt[:3, :3]),
                               (float(d[0]), float(d[1]), float(d[2])), (float(r[0]), float(r[1]), float(r[2]))))
    return out


def mean_errors(errors: list[CameraError]) -> tuple[float, float]:
    if not errors:
        return 0.0, 0.0
    return float(np.mean([e.translation_m for e in errors])), float(np.mean([e.rotation_deg for e in errors]))


def mean_abs_axis_errors(errors: list[CameraError]) -> tuple[float, float, float]:
    """Mean absolute position error per reference-frame axis (m): which direction the error lies in."""
    return _mean_abs([e.position_error_m for e in errors])


def mean_abs_rotation_axis_errors(errors: list[CameraError]) -> tuple[float, float, float]:
    """Mean absolute orientation error per reference-frame axis (deg): which way the cameras are turned."""
    return _mean_abs([e.rotation_error_deg for e in errors])


def _mean_abs(rows: list[tuple[float, float, float]]) -> tuple[float, float, float]:
    if not rows:
        return 0.0, 0.0, 0.0
    m = np.abs(np.array(rows)).mean(0)
    return float(m[0]), float(m[1]), float(m[2])


def format_table(errors: list[CameraError], title: str = '') -> str:
    """Per camera: translation and rotation error, the centre's error along the reference frame's
    x / y / z in mm and the orientation's about them in degrees (the average row: mean absolute per
    axis)."""
    w = max([len(e.name) for e in errors] + [7])
    lines = [title] if title else []
    lines.append(f'{"camera":<{w}}  {"trans [m]":>10}  {"rot [deg]":>10}  {"x / y / z in ref frame [mm]":>30}'
                 f'  {"about x / y / z [deg]":>26}')

    def axes(v: tuple[float, float, float], sign: str = '+') -> str:
        return ' / '.join(f'{1000 * a:{sign}8.1f}' for a in v)

    def turns(v: tuple[float, float, float], sign: str = '+') -> str:
        return ' / '.join(f'{a:{sign}7.3f}' for a in v)

    lines += [f'{e.name:<{w}}  {e.translation_m:>10.4f}  {e.rotation_deg:>10.4f}  {axes(e.position_error_m)}'
              f'  {turns(e.rotation_error_deg)}' for e in errors]
    t, r = mean_errors(errors)
    lines.append(f'{"average":<{w}}  {t:>10.4f}  {r:>10.4f}  {axes(mean_abs_axis_errors(errors), "")}'
                 f'  {turns(mean_abs_rotation_axis_errors(errors), "")}')
    return '\n'.join(lines)


def depth_metrics(pred: np.ndarray, gt: np.ndarray, max_depth: float = 200.0, min_depth: float = 0.1) -> dict:
    valid = (gt > min_depth) & (gt < max_depth) & np.isfinite(pred)
    p, g = np.clip(pred[valid], min_depth, max_depth), gt[valid]
    if not len(g):
        return {'abs_rel': float('nan'), 'sq_rel': float('nan'), 'rmse': float('nan'), 'delta_1.25': float('nan')}
    ratio = np.maximum(p / g, g / p)
    return {'abs_rel': float(np.mean(np.abs(p - g) / g)), 'sq_rel': float(np.mean((p - g) ** 2 / g)),
            'rmse': float(np.sqrt(np.mean((p - g) ** 2))), 'delta_1.25': float(np.mean(ratio < 1.25))}
