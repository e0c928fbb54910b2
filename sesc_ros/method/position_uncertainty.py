"""How well stage 2's ego-motion determines each camera's position (its lever arm): a
Gauss-Newton standard deviation along x / y / z of the reference camera's frame, in metres.

Between two frames a rigid camera at centre ``c`` (reference frame) moves by the vehicle's motion
plus the turn applied to its lever arm: the pose-consistency translation residual
(rotation_uncertainty._residuals) is linear in ``c``, with Jacobian ``-(R_P - I) R`` for the
camera's own ego-rotation ``R_P``. So the motion shows a lever arm only through turning, and never
along the turning axis: nothing on straight driving, the two horizontal axes with yaw turns (the
height stays open). A camera that overlaps another gets its position from the spatial term far
more precisely; this is what the motion alone gives, which is all that places a camera without
overlap, or a translation started at zero. Like the rotation's, a floor from white-noise
statistics, not an error bar.
"""

from __future__ import annotations

import torch
from torch import Tensor

from .rotation_uncertainty import _clamp_psd, _eigh, _residuals, residual_weights

POSITION_AXES = ('x', 'y', 'z')  # of the reference camera: right, down, forward
UNDETERMINED_M = 0.10            # a standard deviation above this: the motion did not determine the axis
MAX_STD_M = 100.0                # reported for an axis without any information


def position_information(R: Tensor, t: Tensor, P: Tensor, ref_index: int) -> dict[int, Tensor]:
    """Per non-reference camera index: the (3, 3) information of its centre in the reference
    frame, from R (N, 3, 3), t (N, 3) and ego-motion P (M, N, K, 4, 4).

    Errors in variables, as for the rotation: the Jacobian holds the predicted ego-rotation, and
    its noise alone, of variance s^2 per axis, adds ``E[[e]x^T [e]x] = 2 s^2 I`` per residual
    triple, as if the vehicle had turned by the noise. The camera's own share of the rotation
    residual's variance (half: the residual holds two cameras' noise) is that s^2, and its
    expected information is subtracted (clamped positive semi-definite)."""
    P, R, t = P.double(), R.double(), t.double()
    eye = torch.eye(3, dtype=torch.float64, device=P.device)
    out: dict[int, Tensor] = {}
    with torch.no_grad():
        for i in range(R.shape[0]):
            if i == ref_index:
                continue
            r0 = _residuals(R[i], P[:, i], P[:, ref_index], t[i]).reshape(-1, 6)
            w = residual_weights(r0)
            J = -((P[:, i, :, :3, :3].reshape(-1, 3, 3) - eye) @ R[i])
            H = w[3] * (J.transpose(-1, -2) @ J).sum(0)
            own_rotation_var = 0.5 / w[0]
            out[i] = _clamp_psd(H - r0.shape[0] * 2.0 * own_rotation_var * w[3] * eye)
    return out


def position_std_m(information: Tensor, bound_m: float = UNDETERMINED_M) -> dict[str, float]:
    """Per-axis standard deviation [m] of an information matrix, ``MAX_STD_M`` for an axis that
    ``undetermined_position`` names. The others are read with the undetermined directions held
    (the covariance over the determined eigen-directions alone): a camera pitched 1 deg sees its
    free height direction 1 deg off y, and the plain marginal of z would inherit 1.7 % of it."""
    vals, vecs = _eigh(information)
    keep = vals > 1.0 / bound_m**2
    cov = (vecs[:, keep] / vals[keep]) @ vecs[:, keep].transpose(-1, -2)
    std = cov.diagonal().clamp_min(0.0).sqrt()
    free = undetermined_position(information, bound_m)
    return {a: MAX_STD_M if a in free else min(float(s), MAX_STD_M) for a, s in zip(POSITION_AXES, std, strict=True)}


def undetermined_position(information: Tensor, bound_m: float = UNDETERMINED_M) -> list[str]:
    """The axes nearest to the directions that the information leaves with a standard deviation
    above ``bound_m`` (its eigen-directions: with yaw turns the free one is the turning axis)."""
    vals, vecs = _eigh(information)
    free = {POSITION_AXES[int(vecs[:, j].abs().argmax())] for j in range(3) if not float(vals[j]) > 1.0 / bound_m**2}
    return [a for a in POSITION_AXES if a in free]
