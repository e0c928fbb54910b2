"""How well stage 2's ego-motion can determine each camera's rotation: a Gauss-Newton (Laplace)
standard deviation of the rotation about each axis of the reference camera's frame.

The pose-consistency residuals of one camera, per sample and context, are its ego-rotation seen
from the reference against the reference's own (3 angles) and the translation the rig leaves
unexplained (3 metres, with the camera's translation held at stage 2's least-squares value).
Their noise is estimated from the residuals themselves, per kind, and taken as independent.

It is a floor, not an error bar: it says what the data cannot determine better than this, so an
axis the driving does not excite (roll on straight driving) shows up as large, which is its use.
A pose net's errors are systematic, not white, so the real error can be far larger: on the sample
bag, yaw errors of 0.5-2 deg against a 0.04 deg floor (docs/benchmarks.md).
"""

from __future__ import annotations

import math

import torch
from torch import Tensor

from .geometry import axis_angle_to_matrix

AXES = ('pitch', 'yaw', 'roll')  # rotation about x (right), y (down), z (forward) of the reference camera
FD_STEP = 1e-6                   # rad: central differences for the Jacobian (float64)
UNDETERMINED_DEG = 1.0           # a standard deviation above this: the data did not determine the axis
MAX_STD_DEG = 180.0              # reported for an axis without any information


def _residuals(R_i: Tensor, P_i: Tensor, P_ref: Tensor, t_i: Tensor) -> Tensor:
    """(M, K, 6): rotation residual (small-angle vector of the discrepancy, rad) and translation
    residual (m) of camera i for rotation R_i = R_{cam_i <- ref}."""
    RP, tP = P_i[..., :3, :3], P_i[..., :3, 3]
    RR, tR = P_ref[..., :3, :3], P_ref[..., :3, 3]
    D = R_i.transpose(-1, -2) @ RP @ R_i @ RR.transpose(-1, -2)
    rot = 0.5 * torch.stack([D[..., 2, 1] - D[..., 1, 2], D[..., 0, 2] - D[..., 2, 0], D[..., 1, 0] - D[..., 0, 1]], -1)
    eye = torch.eye(3, dtype=RP.dtype, device=RP.device)
    trans = ((RP - eye) @ t_i[:, None])[..., 0] + tP - (R_i @ tR[..., None])[..., 0]
    return torch.cat([rot, trans], -1)


def residual_jacobian(R_i: Tensor, P_i: Tensor, P_ref: Tensor, t_i: Tensor) -> tuple[Tensor, Tensor]:
    """Camera i's residuals (M K, 6) at R_i and their Jacobian (M K, 6, 3) with respect to a
    rotation of R_i on the reference side, ``R_i exp([delta])`` (central differences)."""
    r0 = _residuals(R_i, P_i, P_ref, t_i).reshape(-1, 6)
    cols = []
    for axis in range(3):
        d = torch.zeros(3, dtype=R_i.dtype, device=R_i.device)
        d[axis] = FD_STEP
        plus = _residuals(R_i @ axis_angle_to_matrix(d), P_i, P_ref, t_i).reshape(-1, 6)
        minus = _residuals(R_i @ axis_angle_to_matrix(-d), P_i, P_ref, t_i).reshape(-1, 6)
        cols.append((plus - minus) / (2 * FD_STEP))
    return r0, torch.stack(cols, -1)


def residual_weights(r0: Tensor) -> Tensor:
    """(6,) inverse noise variances, estimated per kind (rotation, translation) from the residuals."""
    n = max(r0.shape[0] * 3 - 3, 1)
    var = torch.stack([r0[:, :3].square().sum() / n, r0[:, 3:].square().sum() / n]).clamp_min(1e-18)
    return torch.cat([var[0].expand(3), var[1].expand(3)]).reciprocal()


def normal_equations(r0: Tensor, J: Tensor, w: Tensor) -> tuple[Tensor, Tensor]:
    """Gauss-Newton's (H, g) = (sum J^T W J, sum J^T W r) for weights w (6,)."""
    JtW = J.transpose(-1, -2) * w
    return (JtW @ J).sum(0), (JtW @ r0[..., None]).sum(0)[:, 0]


def rotation_std_floor_deg(R: Tensor, t: Tensor, P: Tensor, ref_index: int) -> dict[int, dict[str, float]]:
    """Per non-reference camera index: the standard deviation [deg] of its rotation about each
    axis of the reference frame (``AXES``), from R (N, 3, 3), t (N, 3) and ego-motion P
    (M, N, K, 4, 4), capped at ``MAX_STD_DEG`` (no information at all)."""
    P = P.double()
    R, t = R.double(), t.double()
    out: dict[int, dict[str, float]] = {}
    with torch.no_grad():
        for i in range(R.shape[0]):
            if i == ref_index:
                continue
            r0, J = residual_jacobian(R[i], P[:, i], P[:, ref_index], t[i])
            H, _ = normal_equations(r0, J, residual_weights(r0))
            try:
                std = torch.linalg.inv(H).diagonal().clamp_min(0.0).sqrt()
            except RuntimeError:  # exactly singular (no motion at all): no information
                std = torch.full((3,), math.inf, dtype=H.dtype)
            out[i] = {a: min(math.degrees(float(s)), MAX_STD_DEG) if math.isfinite(float(s)) else MAX_STD_DEG
                      for a, s in zip(AXES, std, strict=True)}
    return out


def undetermined(std: dict[str, float], bound_deg: float = UNDETERMINED_DEG) -> list[str]:
    """The axes whose standard deviation exceeds ``bound_deg``."""
    return [a for a in AXES if not std[a] <= bound_deg]
