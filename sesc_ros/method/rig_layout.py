"""Camera positions a user knows (``cameras.<name>.position``, metres in the odometry's frame,
e.g. base_link from the URDF or a tape measure) as the translation start of cameras without a
prior, and the reference camera's orientation in that frame that turns them into the rig's
``T_{cam <- ref}``.

Positions are what a user of a new rig knows best; the rotations come from the facing direction
and stage 2. The reference camera's orientation is assumed to be a forward camera's
(``OPTICAL_IN_BASE``) until stage 2's ego-motion measures it: the turn axis gives up, the
direction of travel forward.
"""

from __future__ import annotations

import numpy as np
import torch
from torch import Tensor

from ..config import Config
from .losses.pose_consistency import turn_axis

# R_{ref <- base} of a camera looking along the base's x axis (REP-103 base, REP-103 optical frame):
# optical x = -base y, optical y = -base z, optical z = base x
OPTICAL_IN_BASE = np.array([[0.0, -1.0, 0.0], [0.0, 0.0, -1.0], [1.0, 0.0, 0.0]])
MIN_TURN_RAD = 0.02   # RMS yaw per frame x sqrt(frames): below this the turn axis is not measured
MIN_TRAVEL_M = 1.0    # summed distance of the reference camera: below this no direction of travel


def configured_positions(cfg: Config) -> dict[str, np.ndarray]:
    """``cameras.<name>.position`` of every camera, when every camera (the reference too) gives one."""
    if not cfg.cameras or not all(c.position for c in cfg.cameras):
        return {}
    return {c.name: np.asarray(c.position, float) for c in cfg.cameras}


def translations_from_positions(R: Tensor, positions: dict[str, np.ndarray], names: list[str], reference: str,
                                R_ref_base: np.ndarray) -> Tensor:
    """Translations (N, 3) of ``T_{cam <- ref}`` for rotations R (N, 3, 3) that put each camera's
    centre at its position: ``t = -R_{cam <- ref} R_{ref <- base} (p_cam - p_ref)``."""
    p_ref = positions[reference]
    p = torch.tensor(np.stack([R_ref_base @ (positions[n] - p_ref) for n in names]), dtype=R.dtype, device=R.device)
    return -(R @ p[..., None])[..., 0]


def reference_orientation(P: Tensor, yaw: Tensor, sign: Tensor, ref: int) -> np.ndarray | None:
    """``R_{ref <- base}`` measured from the reference camera's ego-motion, or None when the drive
    does not turn or move enough to say.

    ``P`` (M, N, 2, 4, 4) ``T_{cam@k <- cam@t}`` for k = t-1, t+1; ``yaw`` (M, 2) the odometry's
    signed yaw turned to those frames; ``sign`` (M,) the direction of driving (+1 forward).
    A left turn (positive yaw about base z) turns the camera's ``T_{k <- t}`` about the camera's
    down axis, and driving forward moves the scene points backward (``t ~ -d x``).
    """
    P = P.double()
    if float(yaw.double().square().sum().sqrt()) < MIN_TURN_RAD:
        return None
    down = turn_axis(P[:, ref, :, :3, :3], yaw)
    t = P[:, ref, :, :3, 3]                                          # (M, 2, 3)
    forward = ((t[:, 0] - t[:, 1]) * sign.double().to(t.device)[:, None]).sum(0)
    if float(forward.norm()) < MIN_TRAVEL_M:
        return None
    z = -down / down.norm()
    x = forward - (forward @ z) * z
    x = x / x.norm()
    R = torch.stack([x, torch.linalg.cross(z, x), z], 1)             # columns: base axes in the camera
    return R.cpu().numpy()
