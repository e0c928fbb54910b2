"""How well the final estimate is known: each camera's rotation and position uncertainty from the
photometric objective the calibration ended on (issue 15).

Around the end, with the networks frozen, the spatial term over samples spread along the drive
gives per-sample gradients ``u_b`` and, by central differences of their mean, a curvature ``H``
with respect to a small change of every camera: a rotation ``R exp([w])`` about the reference
camera's x / y / z (pitch / yaw / roll) and a shift of its centre along x / y / z of the reference
frame. Two parts make the reported standard deviation:

- the sandwich (robust Laplace) covariance ``H^-1 S H^-1`` with ``S`` the covariance of the mean
  gradient: how far another drive like this one would move the objective's minimum;
- the Newton step ``-H^-1 g``: how far the estimate still is from the frozen objective's minimum
  (an optimiser that "did not arrive" along a weak direction, docs/benchmarks.md), taken as an
  error of that size.

Neither sees a bias the frozen networks share across the whole drive (a depth scale a few per cent
short); docs/benchmarks.md measures how often the truth lies within 2 sigma.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import torch
from torch import Tensor

from ..sample import Sample, collate
from .geometry import axis_angle_to_matrix, matrix_to_axis_angle
from .model import Forward, SescModel
from .position_uncertainty import MAX_STD_M, POSITION_AXES
from .rotation_uncertainty import AXES as ROTATION_AXES
from .rotation_uncertainty import MAX_STD_DEG

ROT_STEP_RAD = math.radians(0.1)  # central differences: a secant over the scale of a final error,
POS_STEP_M = 0.01                 # large enough to average the bilinear warp's piecewise-linear grain
CHUNK = 4                         # samples per evaluation


@dataclass
class PhotometricUncertainty:
    """Per camera (not the reference): 1-sigma per axis, and the parts that make it."""

    rotation_std_deg: dict[str, dict[str, float]]     # camera -> pitch / yaw / roll
    position_std_m: dict[str, dict[str, float]]       # camera -> x / y / z of the reference frame
    rotation_offset_deg: dict[str, dict[str, float]]  # Newton step to the frozen objective's minimum
    position_offset_m: dict[str, dict[str, float]]
    samples: int                                      # samples behind the gradient covariance

    def as_dict(self) -> dict[str, dict]:
        """Camera -> the report's entry."""
        return {n: {'rotation_std_deg': self.rotation_std_deg[n], 'position_std_m': self.position_std_m[n],
                    'rotation_offset_deg': self.rotation_offset_deg[n],
                    'position_offset_m': self.position_offset_m[n]} for n in self.rotation_std_deg}


def perturb(E: Tensor, delta: Tensor, ref_index: int) -> Tensor:
    """Extrinsics ``E`` (N, 4, 4) ``T_{cam <- ref}`` changed by ``delta`` (..., N-1, 6) for every camera
    but the reference: rotation ``R exp([w])`` (w about the reference axes, rad) and centre
    ``c + dc`` (reference frame, m). Returns (..., N, 4, 4)."""
    zero = delta.new_zeros(*delta.shape[:-2], 1, 6)
    d = torch.cat([delta[..., :ref_index, :], zero, delta[..., ref_index:, :]], -2)
    R, t = E[:, :3, :3], E[:, :3, 3:]
    centre = -(R.transpose(-1, -2) @ t)[..., 0]
    R_new = R @ axis_angle_to_matrix(d[..., :3].reshape(-1, 3)).reshape(*d.shape[:-1], 3, 3)
    c_new = centre + d[..., 3:]
    out = torch.eye(4, dtype=E.dtype, device=E.device).expand(*d.shape[:-1], 4, 4).clone()
    out[..., :3, :3] = R_new
    out[..., :3, 3] = -(R_new @ c_new[..., None])[..., 0]
    return out


def extrinsics_error(E_est: Tensor, E_true: Tensor) -> Tensor:
    """(N, 6) the ``delta`` of ``perturb`` that takes ``E_est`` to ``E_true``: rotation about the
    reference axes (rad) and centre shift (m)."""
    R_e, R_t = E_est[:, :3, :3], E_true[:, :3, :3]
    w = matrix_to_axis_angle(R_e.transpose(-1, -2) @ R_t)
    c_e = -(R_e.transpose(-1, -2) @ E_est[:, :3, 3:])[..., 0]
    c_t = -(R_t.transpose(-1, -2) @ E_true[:, :3, 3:])[..., 0]
    return torch.cat([w, c_t - c_e], -1)


def spread_samples(samples: Sequence[Sample], count: int, min_speed: float) -> list[Sample]:
    """``count`` moving samples evenly spread along the drive (neighbours share frames, so spread
    ones are nearer to independent)."""
    moving = [s for s in samples if abs(s.speed) >= min_speed] or list(samples)
    idx = np.unique(np.linspace(0, len(moving) - 1, min(count, len(moving))).round().astype(int))
    return [moving[int(i)] for i in idx]


class _Objective:
    """The spatial term of a few samples against a changed rig, with the networks' outputs frozen."""

    def __init__(self, model: SescModel, samples: list[Sample], device: torch.device,
                 spatial_frames: int, resolution: int) -> None:
        self.model, self.frames, self.resolution = model, spatial_frames, max(resolution, 1)
        self.chunks: list[tuple] = []
        with torch.no_grad():
            for a in range(0, len(samples), CHUNK):
                batch = collate(samples[a:a + CHUNK], device, with_hires=self.resolution > 1)
                out = model(batch, with_depth=True, grad_pose=False, grad_depth=False,
                            with_poses=spatial_frames != 1)
                self.chunks.append((batch, out))
        with torch.no_grad():
            self.E = model.rig.stacked().detach()

    def _loss(self, batch, out: Forward, E: Tensor) -> Tensor:
        terms = self.model.losses(batch, out, frozenset({'spatial'}), 0, self.frames, self.resolution, extrinsics=E)
        return terms['spatial'].double()

    def per_sample_gradients(self) -> Tensor:
        """(M, p): each sample's gradient, scaled so that their mean is the objective's gradient."""
        ref, n = self.model.ref_index, self.E.shape[0] - 1
        rows = []
        for batch, out in self.chunks:
            B = batch.size[0]
            delta = torch.zeros(B, n, 6, dtype=torch.float64, device=self.E.device, requires_grad=True)
            (g,) = torch.autograd.grad(self._loss(batch, out, perturb(self.E, delta, ref)), delta)
            rows.append(B * g.reshape(B, -1))
        return torch.cat(rows)

    def gradient(self, at: Tensor) -> Tensor:
        """(p,) the objective's gradient with every camera changed by ``at`` (N-1, 6)."""
        ref = self.model.ref_index
        total, count = torch.zeros_like(at).reshape(-1), 0
        for batch, out in self.chunks:
            delta = at.clone().requires_grad_(True)
            (g,) = torch.autograd.grad(self._loss(batch, out, perturb(self.E, delta, ref)), delta)
            B = batch.size[0]
            total, count = total + B * g.reshape(-1), count + B
        return total / count


def curvature(objective: _Objective, rot_step: float = ROT_STEP_RAD, pos_step: float = POS_STEP_M) -> Tensor:
    """(p, p) symmetric central-difference Jacobian of the gradient."""
    n = objective.E.shape[0] - 1
    steps = torch.tensor([rot_step] * 3 + [pos_step] * 3, dtype=torch.float64).repeat(n)
    cols = []
    for k in range(6 * n):
        d = torch.zeros(6 * n, dtype=torch.float64, device=objective.E.device)
        d[k] = float(steps[k])
        plus, minus = objective.gradient(d.reshape(n, 6)), objective.gradient(-d.reshape(n, 6))
        cols.append((plus - minus) / (2 * steps[k]))
    H = torch.stack(cols, 1)
    return 0.5 * (H + H.T)


def _axis_dict(values: np.ndarray, axes: tuple[str, ...], cap: float) -> dict[str, float]:
    return {a: float(min(v, cap)) for a, v in zip(axes, values, strict=True)}


def photometric_uncertainty(model: SescModel, samples: Sequence[Sample], device: torch.device,
                            spatial_frames: int = 0, resolution: int = 1, count: int = 32,
                            curvature_count: int = 8, min_speed: float = 1.0, rot_step: float = ROT_STEP_RAD,
                            pos_step: float = POS_STEP_M) -> PhotometricUncertainty | None:
    """The final estimate's per-camera, per-axis uncertainty (see the module's docstring); None for a
    rig without overlapping cameras (no spatial term) or without samples. ``count`` samples give the
    gradients, the first ``curvature_count`` of an even spread the curvature (2 x 6 (N-1)
    evaluations: the cost)."""
    names = model.rig.names
    if len(names) < 2 or not any(model.neighbors) or not samples:
        return None
    was_training = model.training
    model.eval()
    try:
        grads = _Objective(model, spread_samples(samples, count, min_speed), device,
                           spatial_frames, resolution).per_sample_gradients()
        H = curvature(_Objective(model, spread_samples(samples, curvature_count, min_speed), device,
                                 spatial_frames, resolution), rot_step, pos_step)
    finally:
        model.train(was_training)
    M = grads.shape[0]
    g = grads.mean(0)
    S = torch.cov(grads.T) / M if M > 1 else torch.zeros_like(H)
    vals, vecs = torch.linalg.eigh(H)
    # a direction the objective does not curve upwards along is undetermined by it
    keep = vals > 1e-9 * vals.abs().max().clamp_min(1e-30)
    H_pinv = (vecs[:, keep] / vals[keep]) @ vecs[:, keep].T
    cov = H_pinv @ S @ H_pinv
    offset = -(H_pinv @ g)
    free = vecs[:, ~keep].square().sum(1) > 0.5  # coordinates mostly along an undetermined direction
    var = (cov.diagonal().clamp_min(0.0) + offset.square()).cpu().numpy()
    std = np.sqrt(var)
    std[free.cpu().numpy()] = np.inf
    off = offset.cpu().numpy()
    others = [n for i, n in enumerate(names) if i != model.ref_index]
    rot_std, pos_std, rot_off, pos_off = {}, {}, {}, {}
    for j, n in enumerate(others):
        s, o = std[6 * j:6 * j + 6], off[6 * j:6 * j + 6]
        rot_std[n] = _axis_dict(np.degrees(s[:3]), ROTATION_AXES, MAX_STD_DEG)
        pos_std[n] = _axis_dict(s[3:], POSITION_AXES, MAX_STD_M)
        rot_off[n] = {a: float(v) for a, v in zip(ROTATION_AXES, np.degrees(o[:3]), strict=True)}
        pos_off[n] = {a: float(v) for a, v in zip(POSITION_AXES, o[3:], strict=True)}
    return PhotometricUncertainty(rot_std, pos_std, rot_off, pos_off, M)
