"""The networks' weights averaged over a stage's last steps (tail averaging, as in SWA).

At a constant rate and one rig sample a step, the weights a stage ends on are one noisy iterate: in
stage 4 the frozen depth's scale against the simulator moves by about 1 % from one evaluation to
the next ten steps later (scripts/depth_scale_over_steps.py, docs/benchmarks.md "Session 30"), and
the polish then sets the baselines at that depth's scale. The mean of the iterates sits nearer the
minimum than any one of them. BatchNorm's running statistics are averaged with the weights, so the
frozen networks normalise by statistics of the same span of samples.
"""

from __future__ import annotations

import torch
from torch import Tensor, nn


def _averaged_tensors(modules: list[nn.Module]) -> list[Tensor]:
    """Every parameter and floating-point buffer (BatchNorm's running mean and variance) of ``modules``."""
    return [t for m in modules for t in (*m.parameters(), *m.buffers()) if t.is_floating_point()]


class TailAverage:
    """The running mean of ``modules``' weights over the steps it is given; ``apply`` writes it back."""

    def __init__(self, modules: list[nn.Module]) -> None:
        self.modules = modules
        self.count = 0
        self.mean: list[Tensor] = []

    def add(self) -> None:
        """Take the weights of the step just made into the mean."""
        with torch.no_grad():
            tensors = _averaged_tensors(self.modules)
            self.count += 1
            if self.count == 1:
                self.mean = [t.detach().clone() for t in tensors]
            else:
                for m, t in zip(self.mean, tensors, strict=True):
                    m.lerp_(t, 1.0 / self.count)

    def apply(self) -> None:
        """Replace the modules' weights by the mean (nothing when no step was added)."""
        if not self.count:
            return
        with torch.no_grad():
            for t, m in zip(_averaged_tensors(self.modules), self.mean, strict=True):
                t.copy_(m)

    def state_dict(self) -> dict:
        return {'count': self.count, 'mean': list(self.mean)}

    def load_state_dict(self, state: dict) -> None:
        self.count = int(state['count'])
        self.mean = [t.clone() for t in state['mean']]
