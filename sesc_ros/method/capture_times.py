"""Images of one rig frame captured at different instants: the motion between their stamps.

Ingest pairs each camera's image nearest the reference camera's stamp into one rig frame. Cameras
that are triggered one after another, or free-running, capture those images milliseconds apart
(KITTI's colour pair: image_03 about 0.5 ms before image_02, every frame). The spatial term treats a
pair as one rigid rig at one instant, so at 10 m/s every millisecond between two stamps reads as 1 cm
of baseline along the direction of travel, the axis where the translation error of every rig lies
(issue 13). Here a source camera's motion between the target's stamp and its own is the part of its
ego-motion over the neighbouring frame interval that those milliseconds cover, and the pair's
transform takes it in (model.SescModel._spatial). Stamps are the capture times by ROS convention
(sensor_msgs/Image: "Header timestamp should be acquisition time of image"); a driver that stamps
on arrival makes them wrong, and
``train.capture_times: false`` puts every image of a rig frame at the reference's instant again.
"""

from __future__ import annotations

import torch
from torch import Tensor

from .geometry import axis_angle_to_matrix, make_transform, matrix_to_axis_angle, skew


def _left_jacobian(w: Tensor) -> Tensor:
    """(..., 3, 3) ``V(w) = I + (1 - cos t) / t^2 [w]x + (t - sin t) / t^3 [w]x^2``: the translation a
    constant twist of rotation vector ``w`` (angle t) accumulates per unit of its linear velocity."""
    theta2 = (w * w).sum(-1, keepdim=True)[..., None]
    theta = theta2.clamp_min(1e-30).sqrt()
    small = theta2 < 1e-6
    b = torch.where(small, 0.5 - theta2 / 24.0, (1.0 - torch.cos(theta)) / theta2.clamp_min(1e-30))
    c = torch.where(small, 1.0 / 6.0 - theta2 / 120.0, (theta - torch.sin(theta)) / (theta2 * theta).clamp_min(1e-30))
    K = skew(w)
    eye = torch.eye(3, dtype=w.dtype, device=w.device).expand_as(K)
    return eye + b * K + c * (K @ K)


def fraction_of_motion(T: Tensor, a: Tensor) -> Tensor:
    """(..., 4, 4) the rigid motion over the fraction ``a`` (...) of the interval that ``T`` spans,
    ``exp(a log T)``: exact for a constant velocity and turn rate (an arc), where scaling the chord
    would miss the turn's bend (0.3 mm of 3 cm at 1 deg a frame)."""
    w = matrix_to_axis_angle(T[..., :3, :3])
    u = torch.linalg.solve(_left_jacobian(w), T[..., :3, 3:])         # the twist's linear part
    aw = w * a[..., None]
    return make_transform(axis_angle_to_matrix(aw), (_left_jacobian(aw) @ (u * a[..., None, None]))[..., 0])


@torch.no_grad()  # the stamps' gap is data: the networks learn nothing through it
def capture_motion(poses: Tensor, times: Tensor, targets: Tensor, sources: Tensor) -> Tensor:
    """(B, P, 4, 4) ``T_{n at its own stamp <- n at the target's stamp}`` for each same-time pair
    (target camera ``targets[p]``, source camera ``sources[p] = n``): a point in camera n's frame at
    the target's capture instant, carried to n's frame at its own.

    ``poses`` (B, N, 2, 4, 4) each camera's ``T_{t-1 <- t}`` and ``T_{t+1 <- t}``; ``times`` (B, N, 3)
    each camera's capture stamps at t-1, t, t+1 in seconds (any common origin). A source captured
    after its target moves on by a part of its motion towards t+1, one captured before by a part of
    its motion back towards t-1; identical stamps give the identity exactly."""
    gap = times[:, sources, 1] - times[:, targets, 1]                               # (B, P) s, > 0: source later
    later = gap >= 0
    ahead = (times[:, sources, 2] - times[:, sources, 1]).clamp_min(1e-6)
    behind = (times[:, sources, 1] - times[:, sources, 0]).clamp_min(1e-6)
    part = torch.where(later, gap / ahead, -gap / behind)
    motion = torch.where(later[..., None, None], poses[:, sources, 1], poses[:, sources, 0])
    return fraction_of_motion(motion.float(), part.float())
