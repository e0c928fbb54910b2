"""The learnable rig: per-camera extrinsics ``E_i = T_{cam_i <- ref}`` (float64 Euler + translation).
The reference camera has no parameters (identity). Learned intrinsics (SESC(I)) live in model.SescModel."""

from __future__ import annotations

import math

import numpy as np
import torch
from torch import Tensor, nn

from .geometry import euler_to_matrix, make_transform, matrix_to_euler

BACKWARD_EULER = (math.pi, 0.0, math.pi)  # a 180 deg turn about the camera's y axis


class LearnableRig(nn.Module):
    def __init__(self, names: list[str], reference: str, backward: dict[str, bool] | None = None,
                 prior: dict[str, np.ndarray] | None = None) -> None:
        super().__init__()
        if reference not in names:
            raise ValueError(f'reference: {reference!r} not among cameras {names}')
        self.names, self.reference = list(names), reference
        self.others = [n for n in names if n != reference]
        euler = torch.zeros(len(self.others), 3, dtype=torch.float64)
        trans = torch.zeros(len(self.others), 3, dtype=torch.float64)
        for i, n in enumerate(self.others):
            if prior is not None and n in prior:
                E = torch.from_numpy(np.asarray(prior[n], float))
                euler[i] = matrix_to_euler(E[:3, :3])
                trans[i] = E[:3, 3]
            elif backward and backward.get(n):
                euler[i] = torch.tensor(BACKWARD_EULER, dtype=torch.float64)
        self.euler = nn.Parameter(euler)
        self.translation = nn.Parameter(trans)

    def extrinsics(self) -> dict[str, Tensor]:
        """Name -> (4, 4) float64 ``T_{cam <- ref}`` (differentiable)."""
        T = make_transform(euler_to_matrix(self.euler), self.translation)
        out = {n: T[i] for i, n in enumerate(self.others)}
        out[self.reference] = torch.eye(4, dtype=torch.float64, device=self.euler.device)
        return out

    def stacked(self) -> Tensor:
        """(N, 4, 4) in the order of ``names``."""
        E = self.extrinsics()
        return torch.stack([E[n] for n in self.names])

    def _with_reference(self, values: Tensor, ref_value: Tensor) -> Tensor:
        rows = list(values.unbind(0))
        rows.insert(self.names.index(self.reference), ref_value)
        return torch.stack(rows)

    def rotations(self) -> Tensor:
        """(N, 3, 3) in the order of ``names`` (identity for the reference)."""
        eye = torch.eye(3, dtype=torch.float64, device=self.euler.device)
        return self._with_reference(euler_to_matrix(self.euler), eye)

    def translations(self) -> Tensor:
        """(N, 3) in the order of ``names`` (zero for the reference)."""
        return self._with_reference(self.translation, torch.zeros(3, dtype=torch.float64, device=self.euler.device))

    def as_numpy(self) -> dict[str, np.ndarray]:
        with torch.no_grad():
            return {n: E.detach().cpu().numpy().copy() for n, E in self.extrinsics().items()}
