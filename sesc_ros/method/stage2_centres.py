"""Where stage 2's new rotations leave the start's camera centres (train.stage2_keep).

Stage 2 corrects each camera's rotation relative to the reference from the ego-motion and trains
nothing else. A start (a URDF, /tf_static) puts every camera's mounting, the reference's too, a
little off; in the reference frame a camera's centre is off by the reference's rotation error
(which swings every centre about the reference together) and by its own position error, but not
by its own rotation error. A correction of the relative rotation is the camera's rotation error
less the reference's, so:

- ``position``: each centre stays where the start put it (right when the reference's mounting is);
- ``translation``: t of T_cam<-ref stays, each centre turning by its whole correction (right when
  only the reference's mounting is off);
- ``common`` (default): every centre turns by the cameras' mean correction times (N - 1) / N, the
  posterior mean of the reference's error when every mounting is known equally well.

Measured after stage 2 on three 6-camera drives (scripts/stage2_centre_policy.py, mean centre
error): position 0.148 / 0.166 / 0.121 m, common 0.128 / 0.132 / 0.150 m, translation 0.146 /
0.127 / 0.206 m (ddad6 bench drives seeds 7 and 13, the sample bag): common is best on average
and never worst, as a rule that does not know whose mounting was off should be.
"""

from __future__ import annotations

from torch import Tensor

from ..config import STAGE2_KEEP_RULES
from .geometry import axis_angle_to_matrix, matrix_to_axis_angle


def translations_after_rotation(R_start: Tensor, R_new: Tensor, t: Tensor, rule: str,
                                fitted: list[int] | None = None) -> Tensor:
    """t (M, 3) of T_cam<-ref for new rotations R_new (M, 3, 3), from the start's R_start and t.
    ``fitted``: the rows whose correction speaks for the reference (default all; a camera stage 2
    kept at its start says nothing)."""
    if rule == 'translation':
        return t.clone()
    centre = -(R_start.transpose(-1, -2) @ t[..., None])
    if rule == 'common':
        rows = list(range(t.shape[0])) if fitted is None else fitted
        if rows:
            d = matrix_to_axis_angle(R_start.transpose(-1, -2) @ R_new)[rows]  # R_new = R_start exp([d])
            swing = axis_angle_to_matrix(d.mean(0) * t.shape[0] / (t.shape[0] + 1))
            centre = swing.transpose(-1, -2) @ centre
    elif rule != 'position':
        raise ValueError(f'train.stage2_keep: {rule!r} is not one of {STAGE2_KEEP_RULES}')
    return -(R_new @ centre)[..., 0]
