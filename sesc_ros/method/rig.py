"""The learnable rig: per-camera extrinsics ``E_i = T_{cam_i <- ref}`` (float64 Euler + translation).
The reference camera has no parameters (identity). Optional per-sequence residuals (the paper's
variant for fleets and drifting drives): sequence s sees ``D_i^s E_i`` with a small learned ``D_i^s``.
Learned intrinsics (SESC(I)) live in model.SescModel.

The ``translation`` parameter holds either ``t`` of ``T_{cam <- ref}`` or, once ``use_centres`` is on,
the camera's centre ``c`` in the reference frame (``t = -R c``). With ``t`` a camera turned by its
Euler angles swings its centre about the reference by ``|t|`` per radian (5 cm per degree at 2.8 m),
so an optimiser that turns a far camera on the spot has to move four coupled parameters together;
with ``c`` a turn is one parameter's change and a shift another's."""

from __future__ import annotations

import math

import numpy as np
import torch
from torch import Tensor, nn

from .errors import MethodError
from .geometry import euler_to_matrix, make_transform, matrix_to_euler

BACKWARD_EULER = (math.pi, 0.0, math.pi)  # a 180 deg turn about the camera's y axis


def _centre_of(R: Tensor, t: Tensor) -> Tensor:
    """Camera centres ``c = -R^T t`` (..., 3) of ``T_{cam <- ref}`` with rotations ``R`` (..., 3, 3)."""
    return -(R.transpose(-1, -2) @ t[..., None])[..., 0]


def _translation_of(R: Tensor, c: Tensor) -> Tensor:
    """Translations ``t = -R c`` of ``T_{cam <- ref}`` for camera centres ``c``: the inverse of _centre_of."""
    return -(R @ c[..., None])[..., 0]


class LearnableRig(nn.Module):
    def __init__(self, names: list[str], reference: str, backward: dict[str, bool] | None = None,
                 prior: dict[str, np.ndarray] | None = None, sequences: int = 1) -> None:
        super().__init__()
        if reference not in names:
            raise MethodError(f'reference: {reference!r} not among cameras {names}')
        self.names, self.reference = list(names), reference
        self.others = [n for n in names if n != reference]
        euler = torch.zeros(len(self.others), 3, dtype=torch.float64)
        for i, n in enumerate(self.others):
            if backward and backward.get(n) and not (prior is not None and n in prior):
                euler[i] = torch.tensor(BACKWARD_EULER, dtype=torch.float64)
        self.euler = nn.Parameter(euler)
        self.translation = nn.Parameter(torch.zeros(len(self.others), 3, dtype=torch.float64))
        # 1: ``translation`` holds the camera centres (use_centres); in the state dict so that a
        # checkpoint's parameters read back as they were written
        self.register_buffer('centred', torch.zeros((), dtype=torch.float64))
        self._centred = False  # the buffer as a Python bool (no device sync per transform)
        if prior is not None:
            self.set_extrinsics(prior)
        # per-sequence residuals, only with more than one sequence (zero: every sequence sees the shared rig)
        self.sequences = max(int(sequences), 1)
        n_res = self.sequences if self.sequences > 1 else 0
        self.seq_euler = nn.Parameter(torch.zeros(n_res, len(self.others), 3, dtype=torch.float64))
        self.seq_translation = nn.Parameter(torch.zeros(n_res, len(self.others), 3, dtype=torch.float64))

    @property
    def is_centred(self) -> bool:
        return self._centred

    def _load_from_state_dict(self, state_dict, prefix, *args, **kwargs) -> None:
        # checkpoints written before the centre parametrization hold translations
        state_dict.setdefault(prefix + 'centred', torch.zeros((), dtype=torch.float64))
        super()._load_from_state_dict(state_dict, prefix, *args, **kwargs)
        self._centred = bool(self.centred)

    @torch.no_grad()
    def use_centres(self, on: bool) -> None:
        """Hold the cameras' positions as centres (on) or as translations of ``T_{cam <- ref}`` (off);
        the transforms stay the same (float64 rounding). The optimiser's state of ``translation`` is
        in the other parametrization's units: switch between stages, not within one."""
        if on == self.is_centred:
            return
        R = euler_to_matrix(self.euler)
        self.translation.copy_(_centre_of(R, self.translation) if on else _translation_of(R, self.translation))
        self.centred.fill_(1.0 if on else 0.0)
        self._centred = on

    @torch.no_grad()
    def set_translations(self, rows: list[int], t: Tensor) -> None:
        """Cameras ``rows`` (indices into ``others``) at ``t`` (len(rows), 3) of their ``T_{cam <- ref}``,
        their rotations kept, in the parametrization in use."""
        t = t.to(self.translation)
        self.translation[rows] = _centre_of(euler_to_matrix(self.euler[rows]), t) if self.is_centred else t

    def _transforms(self, euler: Tensor, position: Tensor) -> Tensor:
        """(N-1, 4, 4) ``T_{cam <- ref}`` from Euler angles and ``translation``-style positions."""
        R = euler_to_matrix(euler)
        return make_transform(R, _translation_of(R, position) if self.is_centred else position)

    def extrinsics(self) -> dict[str, Tensor]:
        """Name -> (4, 4) float64 ``T_{cam <- ref}`` (differentiable)."""
        T = self._transforms(self.euler, self.translation)
        out = {n: T[i] for i, n in enumerate(self.others)}
        out[self.reference] = torch.eye(4, dtype=torch.float64, device=self.euler.device)
        return out

    @torch.no_grad()
    def set_extrinsics(self, E: dict[str, np.ndarray]) -> None:
        """Set the shared rig's cameras in ``E`` (name -> 4x4 ``T_{cam <- ref}``; residuals untouched)."""
        for i, n in enumerate(self.others):
            if n in E:
                M = torch.from_numpy(np.asarray(E[n], float)).to(self.euler)
                R, t = M[:3, :3], M[:3, 3]
                self.euler[i] = matrix_to_euler(R)
                self.translation[i] = _centre_of(R, t) if self.is_centred else t

    def size(self) -> float:
        """The rig's scale: the RMS distance of the cameras from the reference (m; ``|t| = |c|``)."""
        if not self.others:
            return 0.0
        return float(self.translation.detach().square().sum(-1).mean().sqrt())

    @torch.no_grad()
    def set_size(self, size: float) -> None:
        """Scale every camera's position about the reference to the rig size ``size`` (rotations and
        directions kept)."""
        now = self.size()
        if now > 0.0 and size > 0.0:
            self.translation.mul_(size / now)

    def stacked(self, sequence: Tensor | None = None) -> Tensor:
        """(N, 4, 4) in the order of ``names``; with ``sequence`` (B,) and residuals, (B, N, 4, 4)
        holding each sample's sequence-specific rig."""
        E = self.extrinsics()
        E = torch.stack([E[n] for n in self.names])
        if sequence is None or self.sequences <= 1:
            return E
        D = make_transform(euler_to_matrix(self.seq_euler[sequence]), self.seq_translation[sequence])  # (B, N-1)
        eye = torch.eye(4, dtype=D.dtype, device=D.device).expand(D.shape[0], 1, 4, 4)
        ref = self.names.index(self.reference)
        D = torch.cat([D[:, :ref], eye, D[:, ref:]], 1)
        return D @ E[None]

    def residual_penalty(self) -> Tensor:
        """Sum of squared residuals (rad^2 + m^2): keeps the sequences close to the shared rig."""
        return self.seq_euler.pow(2).sum() + self.seq_translation.pow(2).sum()

    def sequence_extrinsics(self) -> list[dict[str, np.ndarray]]:
        """Per sequence: name -> T_cam_from_ref with its residual (empty without residuals)."""
        if self.sequences <= 1:
            return []
        with torch.no_grad():
            E = self.stacked(torch.arange(self.sequences, device=self.euler.device)).cpu().numpy()
        return [{n: E[s, i].copy() for i, n in enumerate(self.names)} for s in range(self.sequences)]

    def _with_reference(self, values: Tensor, ref_value: Tensor) -> Tensor:
        rows = list(values.unbind(0))
        rows.insert(self.names.index(self.reference), ref_value)
        return torch.stack(rows)

    def stacked_at(self, euler: Tensor, translation: Tensor) -> Tensor:
        """(N, 4, 4) in the order of ``names`` for other values (N-1, 3) of the shared rig's parameters
        (``translation`` in the parametrization in use)."""
        T = self._transforms(euler, translation)
        return self._with_reference(T, torch.eye(4, dtype=T.dtype, device=T.device))

    def rotations(self) -> Tensor:
        """(N, 3, 3) in the order of ``names`` (identity for the reference)."""
        eye = torch.eye(3, dtype=torch.float64, device=self.euler.device)
        return self._with_reference(euler_to_matrix(self.euler), eye)

    def translations(self) -> Tensor:
        """(N, 3) ``t`` of each ``T_{cam <- ref}`` in the order of ``names`` (zero for the reference),
        whichever parametrization is in use."""
        t = _translation_of(euler_to_matrix(self.euler), self.translation) if self.is_centred else self.translation
        return self._with_reference(t, torch.zeros(3, dtype=torch.float64, device=self.euler.device))

    def as_numpy(self) -> dict[str, np.ndarray]:
        with torch.no_grad():
            return {n: E.detach().cpu().numpy().copy() for n, E in self.extrinsics().items()}
