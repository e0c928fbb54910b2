"""Exact per-camera ego-motion and rig frames from a simulated drive (for tests and benchmarks)."""

from __future__ import annotations

import numpy as np

from .rigs import SimRig
from .trajectory import Trajectory


def camera_motion(rig: SimRig, traj: Trajectory, t0: float, dt: float) -> np.ndarray:
    """(N, 2, 4, 4) ``P_c[k] = T_{cam_c@k <- cam_c@0}`` for k = -1, +1 at frame time ``t0``."""
    out = np.zeros((len(rig.cameras), 2, 4, 4))
    T0 = traj.pose(t0)
    for j, k in enumerate((-1, 1)):
        Tk = traj.pose(t0 + k * dt)
        for i, cam in enumerate(rig.cameras):
            out[i, j] = np.linalg.inv(Tk @ cam.T_base_cam) @ (T0 @ cam.T_base_cam)
    return out
