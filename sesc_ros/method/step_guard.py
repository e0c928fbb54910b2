"""Keeps a diverging step from ruining a calibration: a non-finite loss or gradient, or an update
that leaves the model non-finite or flings a camera away, is undone (the last good state comes
back), the step is retried on other samples at half the rate, and it is counted; after
``train.max_bad_steps`` in a row the run stops with TrainingDivergedError."""

from __future__ import annotations

import copy
import math
from dataclasses import dataclass, field

import torch

from .errors import MethodError

GOOD_STATE_EVERY = 10     # steps between two copies of the last good state (a restore loses at most these)
MAX_TRANSLATION_M = 100.0  # a camera this far from the reference is an exploded estimate, not a rig


def _copied(state):
    """A copy of a (nested) state dict: tensors cloned, containers rebuilt. copy.deepcopy does the
    same at about 6x the cost (125 against 21 ms for the networks and their Adam state, session 23)."""
    if isinstance(state, torch.Tensor):
        return state.detach().clone()
    if isinstance(state, dict):
        out = type(state)((k, _copied(v)) for k, v in state.items())
        if hasattr(state, '_metadata'):  # a module state dict's versions, read by load_state_dict
            out._metadata = copy.deepcopy(state._metadata)  # type: ignore[attr-defined]
        return out
    if isinstance(state, list | tuple):
        return type(state)(_copied(v) for v in state)
    return copy.deepcopy(state)


class TrainingDivergedError(MethodError):
    """Training kept producing non-finite or exploding steps after every recovery."""


@dataclass
class StepFaults:
    """What the guard saw: counts per kind, recoveries, and the current run of bad steps."""

    counts: dict[str, int] = field(default_factory=dict)
    restored: int = 0
    in_a_row: int = 0   # also the trainer's retry number: each retry draws other samples
    last: str = ''

    def as_dict(self) -> dict:
        return {'counts': dict(self.counts), 'restored': self.restored, 'last': self.last}


class StepGuard:
    """Checks one step's loss, gradients and update, and undoes the bad ones."""

    def __init__(self, max_bad_steps: int) -> None:
        self.max_bad_steps = max_bad_steps
        self.faults = StepFaults()
        self._good: dict | None = None
        self._good_age = GOOD_STATE_EVERY

    @staticmethod
    def loss_fault(losses: dict[str, float]) -> str:
        bad = [k for k, v in losses.items() if not math.isfinite(v)]
        return f'non-finite loss ({", ".join(bad)})' if bad else ''

    @staticmethod
    def gradient_fault(params: list[torch.Tensor]) -> str:
        grads = [p.grad for p in params if p.grad is not None]
        if grads and not bool(torch.isfinite(torch.nn.utils.get_total_norm(grads, norm_type=1.0))):
            return 'non-finite gradient'
        return ''

    @staticmethod
    def update_fault(params: list[torch.Tensor], translations: torch.Tensor) -> str:
        """``params``: those the optimiser updates (the others cannot have changed)."""
        if not bool(torch.isfinite(torch.nn.utils.get_total_norm(params, norm_type=1.0))):
            return 'non-finite parameters after the update'
        if translations.numel() and float(translations.norm(dim=-1).max()) > MAX_TRANSLATION_M:
            return f'a camera translation beyond {MAX_TRANSLATION_M:.0f} m (exploding estimate)'
        return ''

    def good_step(self, model: torch.nn.Module, optimizer: torch.optim.Optimizer | None) -> None:
        """A step that checked out: ends a run of bad ones; now and then, keep a copy to return to."""
        self.faults.in_a_row = 0
        self._good_age += 1
        if self._good_age >= GOOD_STATE_EVERY or self._good is None:
            self._good = {'model': _copied(model.state_dict()),
                          'optimizer': _copied(optimizer.state_dict()) if optimizer is not None else None}
            self._good_age = 0

    def stage_started(self) -> None:
        """A new stage has another optimiser: its state cannot come back from the last one."""
        self._good = None

    def bad_step(self, kind: str, model: torch.nn.Module, optimizer: torch.optim.Optimizer | None,
                 stage: str) -> None:
        """Count it, restore the last good state, halve the rates; raise after too many in a row."""
        f = self.faults
        key = kind.split(' (')[0]  # the kind without its details
        f.counts[key] = f.counts.get(key, 0) + 1
        f.in_a_row += 1
        f.last = kind
        rates = [g['lr'] for g in optimizer.param_groups] if optimizer is not None else []
        if self._good is not None:
            model.load_state_dict(self._good['model'])
            if optimizer is not None and self._good['optimizer'] is not None:
                optimizer.load_state_dict(self._good['optimizer'])  # (this brings back the old rates too)
            f.restored += 1
        if optimizer is not None:  # half of the rates in use, for the rest of the stage
            for group, rate in zip(optimizer.param_groups, rates, strict=True):
                group['lr'] = rate * 0.5
        if f.in_a_row >= self.max_bad_steps:
            raise TrainingDivergedError(
                f'training diverged in stage {stage}: {f.in_a_row} bad steps in a row after restoring the last '
                f'good state and halving the rates each time (last: {kind}); the results hold the last good '
                f'state. Check the bag (sesc inspect) and the learning rates (train.stages.<stage>.lr_*)')
