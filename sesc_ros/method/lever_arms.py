"""Velocity scaling at lever arms the calibration estimates: each camera's distance from the vehicle's
motion and the camera's current position, for rigs whose positions nothing gave (no prior).

In a turn a camera beside the vehicle's axis travels more or less than the vehicle: ``theta x lever``
to first order (``VelocityBuffer.travel``). With no mounting known, ingest scales every camera to
the vehicle's distance, which is right only at zero offset, and the pose-consistency translation
term then pulls the offsets to zero. Once the calibration has positions, the distances follow them:
the sideways offset is what changes the length (the offset along the vehicle's axis changes it to
second order only), so the reference camera, whose own position in the vehicle frame stays unknown,
is taken on the vehicle's centre line.
"""

from __future__ import annotations

import torch
from torch import Tensor


def lever_distances(motion: Tensor, levers: Tensor) -> Tensor:
    """(B, N, 2) metres each camera travels over its two intervals: ``|(d, 0, 0) + theta x lever|``.

    ``motion`` (B, N, 2, 4) the vehicle's signed distance along its x and turn vector per interval
    (``Sample.motion``), ``levers`` (N, 3) each camera's position in the odometry's frame."""
    theta = motion[..., 1:]
    disp = torch.linalg.cross(theta, levers[None, :, None].to(theta).expand_as(theta))
    disp = disp + torch.nn.functional.pad(motion[..., :1], (0, 2))
    return disp.norm(dim=-1)


def levers_from_rig(R: Tensor, t: Tensor, R_ref_base: Tensor) -> Tensor:
    """(N, 3) each camera's centre in the odometry's frame, the reference camera at its origin.

    ``R`` (N, 3, 3), ``t`` (N, 3) of ``T_{cam <- ref}``; ``R_ref_base`` ``R_{ref <- base}`` (stage 2's
    measurement, ``rig_layout.reference_orientation``)."""
    centres = -(R.transpose(-1, -2) @ t[..., None])[..., 0]   # in the reference camera's frame
    return centres @ R_ref_base.to(centres)                   # R_{base <- ref} c, row by row
