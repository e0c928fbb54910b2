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

from .geometry import axis_angle_to_matrix, matrix_to_axis_angle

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


def rotation_information(R: Tensor, t: Tensor, P: Tensor, ref_index: int) -> dict[int, Tensor]:
    """Per non-reference camera index: the (3, 3) Gauss-Newton information of its rotation about
    the axes of the reference frame (``AXES``), from R (N, 3, 3), t (N, 3) and ego-motion P
    (M, N, K, 4, 4). Zero where the motion says nothing about an axis.

    The Jacobian is evaluated on the predicted ego-motion, noise included (errors in variables):
    the rotation rows' Jacobian is linear in the predicted ego-rotation and the translation rows'
    in the predicted translation, so a net's noise alone adds about one unit of information per
    residual row about every axis, as if the vehicle had turned (or drifted sideways) by the noise.
    On straight driving that is all the "information" about roll there is, and a fit to it moved
    an exact start by 1.3 deg (test_stage2_observability). That expected share is subtracted from
    each kind's information (clamped to stay positive semi-definite)."""
    P, R, t = P.double(), R.double(), t.double()
    out: dict[int, Tensor] = {}
    with torch.no_grad():
        for i in range(R.shape[0]):
            if i != ref_index:
                r0, J = residual_jacobian(R[i], P[:, i], P[:, ref_index], t[i])
                w = residual_weights(r0)
                H_rot = normal_equations(r0[:, :3], J[:, :3], w[:3])[0]
                H_trans = normal_equations(r0[:, 3:], J[:, 3:], w[3:])[0]
                noise = r0.shape[0] * torch.eye(3, dtype=H_rot.dtype, device=H_rot.device)
                out[i] = _clamp_psd(H_rot - noise) + _clamp_psd(H_trans - noise)
    return out


def _eigh(H: Tensor) -> tuple[Tensor, Tensor]:
    """Eigenvalues (ascending) and eigenvectors (columns) of a matrix symmetrised, in float64."""
    return torch.linalg.eigh(0.5 * (H + H.transpose(-1, -2)).double())


def _from_eigen(vals: Tensor, vecs: Tensor) -> Tensor:
    return (vecs * vals) @ vecs.transpose(-1, -2)


def _clamp_psd(H: Tensor) -> Tensor:
    """The nearest positive semi-definite matrix of a symmetric one (negative eigenvalues to zero)."""
    vals, vecs = _eigh(H)
    return _from_eigen(vals.clamp_min(0.0), vecs)


def std_deg(cov_or_information: Tensor, information: bool = False) -> dict[str, float]:
    """Per-axis standard deviation [deg] of a (3, 3) covariance, or of an information matrix
    (inverted with the information of a ``MAX_STD_DEG`` prior added, so that an axis without any
    information reads that cap, not a numerical accident), capped at ``MAX_STD_DEG``."""
    cov = cov_or_information
    if information:
        H = cov_or_information.double()
        cov = torch.linalg.inv(H + torch.eye(3, dtype=H.dtype, device=H.device) / math.radians(MAX_STD_DEG) ** 2)
    std = cov.diagonal().clamp_min(0.0).sqrt()
    return {a: min(math.degrees(float(s)), MAX_STD_DEG) if math.isfinite(float(s)) else MAX_STD_DEG
            for a, s in zip(AXES, std, strict=True)}


def rotation_std_floor_deg(R: Tensor, t: Tensor, P: Tensor, ref_index: int) -> dict[int, dict[str, float]]:
    """Per non-reference camera index: the standard deviation [deg] of its rotation about each
    axis of the reference frame that the ego-motion alone determines (see the module's caveat)."""
    return {i: std_deg(H, information=True) for i, H in rotation_information(R, t, P, ref_index).items()}


def with_systematic_error(information: Tensor, sigma_deg: float) -> Tensor:
    """The information of the data once an error of ``sigma_deg`` per axis that no amount of data
    averages away (the pose net's bias) is added to its covariance: ``(H^-1 + s^2 I)^-1``, taken
    per eigen-direction so that a direction without information keeps none."""
    vals, vecs = _eigh(information)
    vals = vals.clamp_min(0.0)
    return _from_eigen(vals / (1.0 + math.radians(sigma_deg) ** 2 * vals), vecs)


def map_rotation(R_start: Tensor, R_fit: Tensor, information: Tensor, prior_sigma_deg: float) -> tuple[Tensor, Tensor]:
    """The rotation a MAP estimate keeps of a fit: the fit's change from the start, ``delta``
    (R_fit = R_start exp([delta]), delta in the reference frame's axes), weighed against a start
    known to ``prior_sigma_deg`` per axis: ``(H + Lambda)^-1 H delta``. An axis the data does not
    determine (small H) stays at the start; a well-determined one moves all the way. Returns
    (the rotation (3, 3), the posterior covariance (3, 3) in rad^2)."""
    H = information.double()
    prior = torch.eye(3, dtype=H.dtype, device=H.device) / math.radians(prior_sigma_deg) ** 2
    cov = torch.linalg.inv(H + prior)
    delta = matrix_to_axis_angle(R_start.double().transpose(-1, -2) @ R_fit.double())
    return R_start.double() @ axis_angle_to_matrix(cov @ H @ delta), cov


def undetermined(information: Tensor, bound_deg: float = UNDETERMINED_DEG) -> list[str]:
    """The axes nearest to the directions of rotation that the information leaves with a
    standard deviation above ``bound_deg`` (its eigen-directions: on straight driving the one
    free direction is the direction of travel, which a tilted camera sees a few degrees off its
    own z; the marginal of a neighbouring axis inherits some of it, but that axis is determined)."""
    vals, vecs = _eigh(information)
    free = {AXES[int(vecs[:, j].abs().argmax())] for j in range(3)
            if not float(vals[j]) > 1.0 / math.radians(bound_deg) ** 2}
    return [a for a in AXES if a in free]
