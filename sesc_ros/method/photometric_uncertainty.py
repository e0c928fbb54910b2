"""How well the final estimate is known: each camera's rotation and position uncertainty from the
photometric objective the calibration ended on (issue 15).

Around the end, with the networks frozen, the spatial term over samples spread along the drive
gives per-sample gradients ``u_b`` and, by central differences of their mean, a curvature ``H``
with respect to a small change of every camera: a rotation ``R exp([w])`` about the reference
camera's x / y / z (pitch / yaw / roll) and a shift of its centre along x / y / z of the reference
frame. One more parameter, the log scale of every depth, brings in the temporal term: the spatial
term alone cannot tell a longer baseline from deeper depth, the velocity-scaled ego-motion can.
Four parts make the reported standard deviation:

- the sandwich (robust Laplace) covariance ``H^-1 S H^-1`` with ``S`` the covariance of the mean
  gradient: how far another drive like this one would move the objective's minimum;
- a bias of the depth's scale that the data cannot reveal (``DEPTH_SCALE_BIAS``), carried to each
  camera as the objective's minimum follows a scale change (a stereo baseline in proportion);
- a floor of ``FLOOR_PX`` of a pixel: the warp the method does not resolve, as an angle and, at the
  camera's median depth, a distance;
- the Newton step ``-H^-1 g``, shortened to the objective's lowest value along it: how far the
  estimate still is from the frozen objective's minimum (an optimiser that "did not arrive" along a
  weak direction, docs/benchmarks.md), taken as an error of that size.

Other biases the frozen networks share across the whole drive stay unseen; docs/benchmarks.md
measures how often the truth lies within 2 sigma.
"""

from __future__ import annotations

import math
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from dataclasses import dataclass

import numpy as np
import torch
from torch import Tensor

from ..sample import Batch, Sample, collate
from .geometry import axis_angle_to_matrix, matrix_to_axis_angle
from .model import Forward, SescModel
from .position_uncertainty import MAX_STD_M, POSITION_AXES
from .rotation_uncertainty import AXES as ROTATION_AXES
from .rotation_uncertainty import MAX_STD_DEG

ROT_STEP_RAD = math.radians(0.1)  # central differences: a secant over the scale of a final error,
POS_STEP_M = 0.01                 # large enough to average the bilinear warp's piecewise-linear grain
CHUNK = 4                         # samples per evaluation
SCALE_STEP = 0.01                 # of the log depth scale
# A bias of the depth's scale that no term of one drive reveals (the depth and pose nets agree on it):
# the stereo bench drives' baselines ended 0.2-2.2 % short (docs/benchmarks.md, issue 15's coverage)
DEPTH_SCALE_BIAS = 0.01
# What the method does not resolve at the training resolution: a warp of this many pixels (the stereo
# bench drives' rotation errors were 0.02-0.16 px at 192 x 64; docs/benchmarks.md, issue 15's coverage)
FLOOR_PX = 0.05
LINE_STEPS = (0.0, 0.125, 0.25, 0.375, 0.5, 0.75, 1.0)  # fractions of the Newton step tried


@dataclass
class PhotometricUncertainty:
    """Per camera (not the reference): 1-sigma per axis, and the parts that make it."""

    rotation_std_deg: dict[str, dict[str, float]]     # camera -> pitch / yaw / roll
    position_std_m: dict[str, dict[str, float]]       # camera -> x / y / z of the reference frame
    rotation_offset_deg: dict[str, dict[str, float]]  # Newton step to the frozen objective's minimum
    position_offset_m: dict[str, dict[str, float]]
    samples: int                                      # samples behind the gradient covariance
    depth_scale_std: float = 0.0     # of the depths' log scale against the velocity's (0: not estimated)
    depth_scale_offset: float = 0.0  # the log scale the temporal term's minimum asks for

    def as_dict(self) -> dict[str, dict]:
        """Camera -> the report's entry."""
        return {n: {'rotation_std_deg': self.rotation_std_deg[n], 'position_std_m': self.position_std_m[n],
                    'rotation_offset_deg': self.rotation_offset_deg[n],
                    'position_offset_m': self.position_offset_m[n]} for n in self.rotation_std_deg}


def _centres(E: Tensor) -> Tensor:
    """(N, 3) each camera's centre in the reference frame from ``T_{cam <- ref}`` (N, 4, 4)."""
    return -(E[:, :3, :3].transpose(-1, -2) @ E[:, :3, 3:])[..., 0]


def perturb(E: Tensor, delta: Tensor, ref_index: int) -> Tensor:
    """Extrinsics ``E`` (N, 4, 4) ``T_{cam <- ref}`` changed by ``delta`` (..., N-1, 6) for every camera
    but the reference: rotation ``R exp([w])`` (w about the reference axes, rad) and centre
    ``c + dc`` (reference frame, m). Returns (..., N, 4, 4)."""
    zero = delta.new_zeros(*delta.shape[:-2], 1, 6)
    d = torch.cat([delta[..., :ref_index, :], zero, delta[..., ref_index:, :]], -2)
    R = E[:, :3, :3]
    R_new = R @ axis_angle_to_matrix(d[..., :3].reshape(-1, 3)).reshape(*d.shape[:-1], 3, 3)
    c_new = _centres(E) + d[..., 3:]
    out = torch.eye(4, dtype=E.dtype, device=E.device).expand(*d.shape[:-1], 4, 4).clone()
    out[..., :3, :3] = R_new
    out[..., :3, 3] = -(R_new @ c_new[..., None])[..., 0]
    return out


def extrinsics_error(E_est: Tensor, E_true: Tensor) -> Tensor:
    """(N, 6) the ``delta`` of ``perturb`` that takes ``E_est`` to ``E_true``: rotation about the
    reference axes (rad) and centre shift (m)."""
    R_e, R_t = E_est[:, :3, :3], E_true[:, :3, :3]
    w = matrix_to_axis_angle(R_e.transpose(-1, -2) @ R_t)
    return torch.cat([w, _centres(E_true) - _centres(E_est)], -1)


def spread_samples(samples: Sequence[Sample], count: int, min_speed: float) -> list[Sample]:
    """``count`` moving samples evenly spread along the drive (neighbours share frames, so spread
    ones are nearer to independent)."""
    every = [samples[i] for i in range(len(samples))]  # by index: the live node's buffer wraps, never ends
    moving = [s for s in every if abs(s.speed) >= min_speed] or every
    idx = np.unique(np.linspace(0, len(moving) - 1, min(count, len(moving))).round().astype(int))
    return [moving[int(i)] for i in idx]


@contextmanager
def evaluating(model: SescModel) -> Iterator[None]:
    """Every module in eval mode (BatchNorm's running statistics), the trainer's per-module
    freezing restored after."""
    modes = [(m, m.training) for m in model.modules()]
    model.eval()
    try:
        yield
    finally:
        for m, training in modes:
            m.training = training


def frozen_outputs(model: SescModel, samples: list[Sample], device: torch.device, poses: bool,
                   resolution: int, identity: bool = False) -> list[tuple[Batch, Forward]]:
    """The networks' depth (and with ``poses`` ego-motion) for ``samples``, in chunks, without gradients;
    with ``identity`` also the temporal term's identity reprojection error, which depends on the images
    alone: every later evaluation of that term reuses it."""
    chunks = []
    with torch.no_grad():
        for a in range(0, len(samples), CHUNK):
            batch = collate(samples[a:a + CHUNK], device, with_hires=resolution > 1)
            out = model(batch, with_depth=True, grad_pose=False, grad_depth=False, with_poses=poses)
            if identity:
                out.identity = SescModel.identity_errors(batch.images)
            chunks.append((batch, out))
    return chunks


class FrozenObjective:
    """The extrinsics-dependent objective of some samples, their depth and ego-motion fixed, as a
    function of a flat change ``theta``: 6 per camera but the reference (``perturb``'s delta), then,
    with ``depth_scale``, one log scale of every depth, which the temporal term weighs against the
    velocity-scaled ego-motion: the spatial term alone cannot tell a baseline from a depth scale."""

    def __init__(self, model: SescModel, chunks: list[tuple[Batch, Forward]], spatial_frames: int,
                 resolution: int, depth_scale: bool, extrinsics: Tensor | None = None) -> None:
        """``extrinsics`` (N, 4, 4): the rig that ``theta`` = 0 stands for (default: the model's)."""
        self.model, self.chunks, self.frames, self.resolution = model, chunks, spatial_frames, max(resolution, 1)
        self.depth_scale = depth_scale
        with torch.no_grad():
            self.E = (model.rig.stacked() if extrinsics is None else extrinsics).detach()
        self.n = self.E.shape[0] - 1
        self.p = 6 * self.n + int(depth_scale)

    def _loss(self, batch: Batch, out: Forward, theta: Tensor, camera: int | None = None) -> Tensor:
        """The objective of one chunk at ``theta`` (p,) or one per sample (B, p); with ``camera``
        (an index of the rig's names) only the part that camera's extrinsics enter (the spatial
        shares of the target cameras it is in a pair with; the temporal term has no extrinsics)."""
        E = perturb(self.E, theta[..., :6 * self.n].reshape(*theta.shape[:-1], self.n, 6), self.model.ref_index)
        terms = frozenset({'spatial'})
        if self.depth_scale:
            B, N = batch.size
            factor = theta[..., 6 * self.n].exp().expand(B).repeat_interleave(N).float()  # rows sample-major
            out = Forward([out.depth[0] * factor[:, None, None, None]], out.poses, out.identity)
            terms = terms | ({'temporal'} if camera is None else set())
        targets = None
        if camera is not None:
            targets = frozenset({camera} | {c for c, ns in enumerate(self.model.neighbors) if camera in ns})
        t = self.model.losses(batch, out, terms, 1, self.frames, self.resolution, extrinsics=E,
                              spatial_targets=targets)
        return sum(t[k].double() for k in sorted(terms))

    def per_sample_gradients(self) -> Tensor:
        """(M, p): each sample's gradient, scaled so that their mean is the objective's gradient."""
        rows = []
        for batch, out in self.chunks:
            B = batch.size[0]
            theta = torch.zeros(B, self.p, dtype=torch.float64, device=self.E.device, requires_grad=True)
            (g,) = torch.autograd.grad(self._loss(batch, out, theta), theta)
            rows.append(B * g)
        return torch.cat(rows)

    def value(self, theta: Tensor) -> float:
        total, count = 0.0, 0
        with torch.no_grad():
            for batch, out in self.chunks:
                B = batch.size[0]
                total, count = total + B * float(self._loss(batch, out, theta)), count + B
        return total / count

    def gradient(self, theta: Tensor, camera: int | None = None) -> Tensor:
        """The mean gradient at ``theta``; with ``camera``, of the part that camera enters (``_loss``):
        the same change with any change of that camera's extrinsics alone, for less work."""
        total, count = torch.zeros_like(theta), 0
        for batch, out in self.chunks:
            at = theta.clone().requires_grad_(True)
            loss = self._loss(batch, out, at, camera)
            # a camera in no spatial pair enters nothing: its part is a constant zero
            (g,) = torch.autograd.grad(loss, at) if loss.requires_grad else (torch.zeros_like(at),)
            B = batch.size[0]
            total, count = total + B * g, count + B
        return total / count


def curvature(objective: FrozenObjective, rot_step: float = ROT_STEP_RAD, pos_step: float = POS_STEP_M,
              by_camera: bool = True) -> Tensor:
    """(p, p) symmetric central-difference Jacobian of the gradient. A camera's columns need only
    the part of the objective that camera enters (on a ring of six, half the spatial term and no
    temporal term): the gradient of the rest does not change with it. ``by_camera`` False takes
    every column from the whole objective (the definition, for the tests)."""
    steps = [rot_step] * 3 + [pos_step] * 3
    steps = steps * objective.n + ([SCALE_STEP] if objective.depth_scale else [])
    ref = objective.model.ref_index
    cols = []
    for k, h in enumerate(steps):
        d = torch.zeros(objective.p, dtype=torch.float64, device=objective.E.device)
        d[k] = h
        j = k // 6
        camera = (j if j < ref else j + 1) if by_camera and j < objective.n else None  # the scale enters all
        cols.append((objective.gradient(d, camera) - objective.gradient(-d, camera)) / (2 * h))
    H = torch.stack(cols, 1)
    return 0.5 * (H + H.T)


@torch.no_grad()  # learned intrinsics carry a gradient
def subpixel_floor(model: SescModel, chunks: list[tuple[Batch, Forward]]) -> Tensor:
    """(6 (N-1),) the error a warp of ``FLOOR_PX`` pixels stands for, per camera: ``FLOOR_PX / fx`` rad
    about every axis and ``FLOOR_PX`` median depth / fx m along every axis."""
    batch, out = chunks[0]
    B, N = batch.size
    fx = model.intrinsics(batch.K)[0, :, 0, 0].double()
    depth = torch.cat([o.depth[0].reshape(b.size[0], N, -1) for b, o in chunks]).transpose(0, 1).reshape(N, -1)
    z = depth.double().median(1).values
    rows = [torch.cat([(FLOOR_PX / fx[i]).expand(3), (FLOOR_PX * z[i] / fx[i]).expand(3)])
            for i in range(N) if i != model.ref_index]
    return torch.cat(rows)


def line_search(objective: FrozenObjective, newton: Tensor) -> Tensor:
    """The Newton step scaled to where the objective itself is lowest along it (``LINE_STEPS``): a
    photometric objective is sharper at its minimum than a quadratic, so the full step overshoots."""
    values = [objective.value(a * newton) for a in LINE_STEPS]
    return LINE_STEPS[int(np.argmin(values))] * newton


def _axis_dict(values: np.ndarray, axes: tuple[str, ...], cap: float) -> dict[str, float]:
    return {a: float(min(v, cap)) for a, v in zip(axes, values, strict=True)}


def photometric_uncertainty(model: SescModel, samples: Sequence[Sample], device: torch.device,
                            spatial_frames: int = 0, resolution: int = 1, count: int = 32,
                            curvature_count: int = 16, min_speed: float = 1.0, rot_step: float = ROT_STEP_RAD,
                            pos_step: float = POS_STEP_M, depth_scale: bool = True) -> PhotometricUncertainty | None:
    """The final estimate's per-camera, per-axis uncertainty (see the module's docstring) under the
    networks' frozen outputs; None for a rig without overlapping cameras (no spatial term) or
    without samples. ``count`` samples give the gradients, an even spread of ``curvature_count``
    the curvature (2 x (6 (N-1) + 1) evaluations of them: the cost)."""
    if len(model.rig.names) < 2 or not any(model.neighbors) or not samples:
        return None
    poses = spatial_frames != 1 or depth_scale
    with evaluating(model):
        grad = frozen_outputs(model, spread_samples(samples, count, min_speed), device, poses, resolution, depth_scale)
        curv = frozen_outputs(model, spread_samples(samples, curvature_count, min_speed), device, poses, resolution,
                              depth_scale)
        return uncertainty_from_outputs(model, grad, curv, spatial_frames, resolution, rot_step, pos_step, depth_scale)


def uncertainty_from_outputs(model: SescModel, grad_chunks: list[tuple[Batch, Forward]],
                             curvature_chunks: list[tuple[Batch, Forward]], spatial_frames: int = 0,
                             resolution: int = 1, rot_step: float = ROT_STEP_RAD, pos_step: float = POS_STEP_M,
                             depth_scale: bool = True) -> PhotometricUncertainty:
    """The uncertainty around the rig's current extrinsics for given depth and ego-motion (the
    networks', or the simulator's in a test)."""
    objective = FrozenObjective(model, grad_chunks, spatial_frames, resolution, depth_scale)
    grads = objective.per_sample_gradients()
    H = curvature(FrozenObjective(model, curvature_chunks, spatial_frames, resolution, depth_scale), rot_step, pos_step)
    M = grads.shape[0]
    g = grads.mean(0)
    S = torch.cov(grads.T) / M if M > 1 else torch.zeros_like(H)
    vals, vecs = torch.linalg.eigh(H)
    # a direction the objective does not curve upwards along is undetermined by it
    keep = vals > 1e-9 * vals.abs().max().clamp_min(1e-30)
    H_pinv = (vecs[:, keep] / vals[keep]) @ vecs[:, keep].T
    cov = H_pinv @ S @ H_pinv
    if depth_scale:  # the depth's shared scale bias: the rig follows a scale change as its minimum does
        follow = torch.ones(objective.p, dtype=H.dtype, device=H.device)
        follow[:-1] = -torch.linalg.lstsq(H[:-1, :-1], H[:-1, -1:]).solution[:, 0]
        cov = cov + DEPTH_SCALE_BIAS**2 * torch.outer(follow, follow)
    offset = line_search(objective, -(H_pinv @ g))
    free = vecs[:, ~keep].square().sum(1) > 0.5  # coordinates mostly along an undetermined direction
    floor = subpixel_floor(model, grad_chunks) ** 2
    if depth_scale:
        floor = torch.cat([floor, floor.new_zeros(1)])
    std = (cov.diagonal().clamp_min(0.0) + offset.square() + floor.to(cov)).sqrt().cpu().numpy()
    std[free.cpu().numpy()] = np.inf
    off = offset.cpu().numpy()
    others = [n for i, n in enumerate(model.rig.names) if i != model.ref_index]
    rot_std, pos_std, rot_off, pos_off = {}, {}, {}, {}
    for j, n in enumerate(others):
        s, o = std[6 * j:6 * j + 6], off[6 * j:6 * j + 6]
        rot_std[n] = _axis_dict(np.degrees(s[:3]), ROTATION_AXES, MAX_STD_DEG)
        pos_std[n] = _axis_dict(s[3:], POSITION_AXES, MAX_STD_M)
        rot_off[n] = {a: float(v) for a, v in zip(ROTATION_AXES, np.degrees(o[:3]), strict=True)}
        pos_off[n] = {a: float(v) for a, v in zip(POSITION_AXES, o[3:], strict=True)}
    scale = (float(std[-1]), float(off[-1])) if depth_scale else (0.0, 0.0)
    return PhotometricUncertainty(rot_std, pos_std, rot_off, pos_off, M, *scale)
